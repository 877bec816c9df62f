//! `magsim dataset --spec FILE --out DIR`: one log per run of a spec, and a manifest;
//! `magsim dataset merge`: shards' manifests into one (`lab::dataset`).

use anyhow::{Context, Result};
use lab::dataset::{DatasetSettings, MergeSettings, Shard};

use crate::args::{DatasetArgs, DatasetCommand, GenerateDatasetArgs, MergeArgs};

pub fn parse_jobs(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!(
            "expected a whole number of runs at once, at least 1, got '{s}'"
        )),
    }
}

pub fn parse_shard(s: &str) -> std::result::Result<Shard, String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("expected I/N, e.g. 1/4, got '{s}'"))?;
    let (index, count) = match (i.trim().parse::<usize>(), n.trim().parse::<usize>()) {
        (Ok(i), Ok(n)) => (i, n),
        _ => {
            return Err(format!(
                "expected I/N with whole numbers, e.g. 1/4, got '{s}'"
            ))
        }
    };
    if !(count >= 1 && (1..=count).contains(&index)) {
        return Err(format!(
            "shard {s}: need 1 ≤ I ≤ N (I is 1-based; Kubernetes' JOB_COMPLETION_INDEX needs + 1)"
        ));
    }
    Ok(Shard { index, count })
}

pub fn run(args: DatasetArgs) -> Result<()> {
    match args.command {
        Some(DatasetCommand::Merge(merge_args)) => merge(merge_args),
        None => generate(args.generate),
    }
}

fn generate(args: GenerateDatasetArgs) -> Result<()> {
    let spec = args.spec.context("--spec is required")?;
    if args.list {
        for id in lab::dataset::run_ids(&spec, args.shard)? {
            outln!("{id}");
        }
        return Ok(());
    }
    let settings = DatasetSettings {
        spec,
        out: args.out.context("--out is required")?,
        jobs: args.jobs,
        shard: args.shard,
        quiet: args.quiet,
    };
    let generated = lab::dataset::generate(&settings, &|line| eprintln!("{line}"))?;
    eprintln!("{generated}");
    Ok(())
}

fn merge(args: MergeArgs) -> Result<()> {
    let merged = lab::dataset::merge(&MergeSettings {
        manifests: args.manifests,
        out: args.out,
        check: args.check,
    })?;
    eprintln!("{merged}");
    Ok(())
}
