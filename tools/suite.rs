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
    anyhow::ensure!(
        (1..=100).contains(&args.map_draws),
        "--map-draws must be between 1 and 100, got {}",
        args.map_draws
    );
    anyhow::ensure!(
        args.map_draws == 1 || args.map_model != lab::recipe::MapSource::Truth,
        "--map-draws draws the survey's pose noise; a truth map (--map-model truth) has none"
    );
    let suite = lab::suite::Suite::from_file(suite)?;
    let dir = args.work_dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("magsim-suite-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let plan = lab::suite::SuitePlan {
        seeds: args.seeds,
        map_draws: args.map_draws,
        duration_s: args.duration,
        shard: args.shard,
        map_source: args.map_model,
    };
    let result = lab::suite::compare_suite(&suite, &plan, &dir, &|l| eprintln!("{l}"));
    if args.work_dir.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let rows = result?;
    out!("{}", args.map_model.tables_note().unwrap_or_default());
    out!("{}", lab::suite::tables(&rows));
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&rows)?;
        magsim_msgs::atomic::write_atomic(path, json.as_bytes())?;
    }
    Ok(())
}
