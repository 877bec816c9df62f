//! `magsim compare --suite FILE`: every method on every world of a suite
//! (`lab::suite`), the per-row table and the summary.

use std::path::Path;

use anyhow::{Context, Result};

use crate::args::CompareArgs;

pub fn run(suite: &Path, args: &CompareArgs) -> Result<()> {
    anyhow::ensure!(
        args.csv.is_none(),
        "--csv is for a single world; use --json with --suite"
    );
    let suite = lab::suite::Suite::from_file(suite)?;
    let dir = args.work_dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("magsim-suite-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let result = lab::suite::compare_suite(
        &suite,
        args.seeds,
        args.duration,
        args.shard,
        args.map_model,
        &dir,
        &|l| eprintln!("{l}"),
    );
    if args.work_dir.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let rows = result?;
    print!("{}", lab::suite::tables(&rows));
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&rows)?;
        magsim_msgs::atomic::write_atomic(path, json.as_bytes())?;
    }
    Ok(())
}
