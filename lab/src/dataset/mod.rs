//! Datasets: one log per run of a spec, and a manifest; shards and their merge.
//!
//! A spec (TOML, [`spec`]) is a cartesian product, worlds × routes × seeds ×
//! distortions × noise levels × durations, expanded in that nesting order into a run
//! list whose order and ids never depend on the machine. Each run is a `magsim
//! generate` with the same settings (same bytes), written as `DIR/<id>.mcap`; the
//! manifest ([`manifest`]) lists every finished run with its file's sha256 and the
//! run's summary, and is rewritten (temporary file + rename) after each run, so an
//! interrupted dataset keeps what it finished and a second invocation redoes only
//! what is missing or damaged ([`generate()`]). A shard `I/N` takes the runs with
//! index % N == I − 1; [`merge()`] joins the shards' manifests into the one an
//! unsharded run writes, byte for byte. docs/datasets.md has it all.

mod generate;
pub mod manifest;
mod merge;
mod profile;
pub mod spec;

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::Result;

pub use generate::{generate, DatasetSettings, Generated};
pub use merge::{merge, MergeSettings, Merged};

/// The version written into (and expected from) a manifest: the workspace's, which
/// this crate shares with the `magsim` program.
pub const MAGSIM_VERSION: &str = env!("CARGO_PKG_VERSION");

pub use crate::Progress;

/// Shard `index` (1-based) of `count`; the program checks 1 ≤ index ≤ count.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub(crate) fn takes(&self, run_index: usize) -> bool {
        run_index % self.count == self.index - 1
    }

    /// How many of `runs` runs this shard takes.
    fn size(&self, runs: usize) -> usize {
        // `runs` may come from a hand-edited manifest: no overflow on a huge one.
        runs.saturating_add(self.count - self.index) / self.count
    }
}

/// "1 run", "4 runs".
pub fn runs_text(n: usize) -> String {
    format!("{n} run{}", if n == 1 { "" } else { "s" })
}

/// The ids of a spec's runs (or of one shard's), in run-list order.
pub fn run_ids(spec: &Path, shard: Option<Shard>) -> Result<Vec<String>> {
    let robot = sim::robot::Robot::scout_mini();
    let spec = spec::Spec::from_file(spec, robot.sensors.len())?;
    Ok(spec
        .runs()
        .into_iter()
        .filter(|r| shard.is_none_or(|s| s.takes(r.index)))
        .map(|r| r.id)
        .collect())
}
