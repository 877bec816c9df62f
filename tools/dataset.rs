//! `magsim dataset`: one log per run of a spec, and a manifest; `magsim dataset merge`.
//!
//! A spec (TOML) is a cartesian product, worlds × routes × seeds × distortions ×
//! noise levels × durations, expanded in that nesting order into a run list whose
//! order and ids never depend on the machine. Each run is a `magsim generate` with
//! the same settings (same bytes), written as `DIR/<id>.mcap`; the manifest lists
//! every finished run with its file's sha256 and the run's summary, and is rewritten
//! (temporary file + rename) after each run, so an interrupted dataset keeps what it
//! finished and a second invocation redoes only what is missing or damaged. A shard
//! `I/N` takes the runs with index % N == I − 1; `merge` joins the shards' manifests
//! into the one an unsharded run writes, byte for byte. docs/datasets.md has it all.

mod manifest;
mod spec;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, ensure, Context, Result};
use clap::{Args, Subcommand};
use serde::{Deserialize, Serialize};

use manifest::{
    entries_on_disk, hash_file, manifest_name, read_manifest, remove_stale_partials,
    write_manifest, Manifest, RunEntry, SpecInfo,
};
use spec::{Run, Spec};

// ---------------------------------------------------------------------------------
// Arguments

/// `magsim dataset --spec FILE --out DIR …`, or `magsim dataset merge …`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct DatasetArgs {
    #[command(subcommand)]
    pub command: Option<DatasetCommand>,
    #[command(flatten)]
    pub generate: GenerateDatasetArgs,
}

#[derive(Subcommand, Debug)]
pub enum DatasetCommand {
    /// Join shard manifests into the full manifest (the bytes an unsharded run writes).
    Merge(MergeArgs),
}

#[derive(Args, Debug)]
pub struct GenerateDatasetArgs {
    /// Dataset spec (TOML); see docs/datasets.md.
    #[arg(long, required = true)]
    pub spec: Option<PathBuf>,
    /// Output folder (created if missing): one .mcap per run and the manifest.
    #[arg(long, required_unless_present = "list")]
    pub out: Option<PathBuf>,
    /// Runs generated at once. Default: the available parallelism.
    #[arg(long, value_parser = parse_jobs)]
    pub jobs: Option<usize>,
    /// Only the runs with index % N == I − 1 (I is 1-based, 1 ≤ I ≤ N); the manifest
    /// is then manifest-shard-I-of-N.json.
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// Print the ids of the (shard's) runs, one a line, and write nothing.
    #[arg(long)]
    pub list: bool,
    /// No line per finished run.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The merged manifest to write, e.g. DIR/manifest.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Re-hash every run's file (beside --out, or else beside its shard manifest).
    #[arg(long)]
    pub check: bool,
    /// The shard manifests (manifest-shard-I-of-N.json), one per shard.
    #[arg(required = true, value_name = "SHARD_MANIFEST")]
    pub manifests: Vec<PathBuf>,
}

/// Shard `index` (1-based) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    fn takes(&self, run_index: usize) -> bool {
        run_index % self.count == self.index - 1
    }

    /// How many of `runs` runs this shard takes.
    fn size(&self, runs: usize) -> usize {
        (runs + self.count - self.index) / self.count
    }
}

/// "1 run", "4 runs".
fn runs_text(n: usize) -> String {
    format!("{n} run{}", if n == 1 { "" } else { "s" })
}

fn parse_jobs(s: &str) -> std::result::Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!(
            "expected a whole number of runs at once, at least 1, got '{s}'"
        )),
    }
}

fn parse_shard(s: &str) -> std::result::Result<Shard, String> {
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

// ---------------------------------------------------------------------------------
// magsim dataset --spec FILE --out DIR

fn generate(args: GenerateDatasetArgs) -> Result<()> {
    let spec_path = args.spec.context("--spec is required")?;
    let robot = sim::robot::Robot::scout_mini();
    let spec = Spec::from_file(&spec_path, robot.sensors.len())?;
    let runs = spec.runs();
    let selected: Vec<&Run> = runs
        .iter()
        .filter(|r| args.shard.is_none_or(|s| s.takes(r.index)))
        .collect();
    if args.list {
        for r in &selected {
            println!("{}", r.id);
        }
        return Ok(());
    }
    let out = args.out.context("--out is required")?;
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output folder {}", out.display()))?;
    let manifest_path = out.join(manifest_name(args.shard));
    magsim_msgs::atomic::check_writable(&manifest_path)?;

    // Resume: a run whose file is there with its manifest's checksum is done.
    let on_disk = entries_on_disk(&out);
    let mut done = BTreeMap::new();
    let mut todo = Vec::new();
    for &r in &selected {
        let previous = on_disk
            .get(&r.id)
            .filter(|e| e.settings() == r.settings_probe().settings())
            .filter(|e| {
                hash_file(&out.join(&e.file)).is_ok_and(|h| h == (e.sha256.clone(), e.size_bytes))
            });
        match previous {
            Some(e) => {
                done.insert(
                    r.index,
                    RunEntry {
                        index: r.index,
                        ..e.clone()
                    },
                );
            }
            None => todo.push(r),
        }
    }
    let mut names: BTreeSet<String> = todo.iter().map(|r| r.file()).collect();
    names.insert(manifest_name(args.shard));
    remove_stale_partials(&out, &names);

    let skipped = done.len();
    let where_ = match args.shard {
        Some(s) => format!(
            "shard {}/{}, {} of {}",
            s.index,
            s.count,
            selected.len(),
            runs_text(runs.len())
        ),
        None => runs_text(runs.len()),
    };
    eprintln!(
        "dataset '{}' ({where_}): skipped {} already done, {} to generate",
        spec.name,
        runs_text(skipped),
        todo.len()
    );
    let state = Mutex::new(done);
    let manifest = |entries: &BTreeMap<usize, RunEntry>| Manifest {
        spec: SpecInfo {
            name: spec.name.clone(),
            sha256: spec.sha256.clone(),
        },
        magsim_version: env!("CARGO_PKG_VERSION").into(),
        runs_total: runs.len(),
        shard: args.shard,
        runs: entries.values().cloned().collect(),
    };
    write_manifest(
        &manifest_path,
        &manifest(&state.lock().expect("not poisoned")),
    )?;

    // Runs in parallel, taken in list order; a failure stops new runs from starting.
    let jobs = match args.jobs {
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    }
    .min(todo.len().max(1));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(|i| format!("dataset-{i}"))
        .build()
        .context("cannot start the worker threads")?;
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let finished = AtomicUsize::new(0);
    let started = Instant::now();
    let one_run = |r: &Run| -> Result<()> {
        let t0 = Instant::now();
        let path = out.join(r.file());
        let summary = sim::run::generate(
            &r.world.world,
            &r.world.text,
            &robot,
            &r.config(),
            &path,
            &mut |_, _| {},
        )
        .with_context(|| format!("run {}", r.id))?;
        let (sha256, size) =
            hash_file(&path).with_context(|| format!("cannot read back {}", path.display()))?;
        let simulated_s = summary.duration_s;
        let entry = r.entry(sha256, size, summary);
        let mut entries = state.lock().expect("not poisoned");
        entries.insert(r.index, entry);
        write_manifest(&manifest_path, &manifest(&entries))?;
        let k = finished.fetch_add(1, Ordering::SeqCst) + 1;
        if !args.quiet {
            eprintln!(
                "[{k}/{}] {}: {:.1} s simulated in {:.1} s",
                todo.len(),
                r.id,
                simulated_s,
                t0.elapsed().as_secs_f64()
            );
        }
        Ok(())
    };
    pool.scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|_| {
                while !failed.load(Ordering::SeqCst) {
                    let Some(r) = todo.get(next.fetch_add(1, Ordering::SeqCst)) else {
                        break;
                    };
                    if let Err(e) = one_run(r) {
                        failed.store(true, Ordering::SeqCst);
                        first_error.lock().expect("not poisoned").get_or_insert(e);
                    }
                }
            });
        }
    });
    let generated = finished.load(Ordering::SeqCst);
    if let Some(e) = first_error.into_inner().expect("not poisoned") {
        // The failure first, then what is kept: one line, as `main` prints it.
        bail!(
            "{} ({} finished and kept in {})",
            crate::one_line(&e),
            runs_text(generated),
            manifest_path.display()
        );
    }
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "dataset '{}': {} in {} ({generated} generated in {wall:.1} s, {jobs} at a time; {skipped} already done); manifest {}",
        spec.name,
        runs_text(selected.len()),
        out.display(),
        manifest_path.display()
    );
    Ok(())
}

// ---------------------------------------------------------------------------------
// magsim dataset merge --out DIR/manifest.json SHARD_MANIFEST…

fn merge(args: MergeArgs) -> Result<()> {
    let mut shards: Vec<(PathBuf, Manifest, Shard)> = Vec::new();
    for path in &args.manifests {
        let m = read_manifest(path)?;
        let shard = m
            .shard
            .with_context(|| format!("{} is not a shard manifest", path.display()))?;
        if let Some((first_path, first, _)) = shards.first() {
            let same = |what: &str, ok: bool| {
                ensure!(
                    ok,
                    "{} and {} differ in their {what}: not shards of one dataset",
                    first_path.display(),
                    path.display()
                );
                Ok(())
            };
            same("spec (sha256)", m.spec == first.spec)?;
            same("magsim version", m.magsim_version == first.magsim_version)?;
            same("run count", m.runs_total == first.runs_total)?;
            same(
                "shard count N",
                first.shard.is_some_and(|s| s.count == shard.count),
            )?;
        }
        if let Some((other, _, _)) = shards.iter().find(|(_, _, s)| *s == shard) {
            bail!(
                "shard {}/{} given twice: {} and {}",
                shard.index,
                shard.count,
                other.display(),
                path.display()
            );
        }
        shards.push((path.clone(), m, shard));
    }
    let (_, first, first_shard) = shards.first().context("no shard manifests given")?;
    let (n, total) = (first_shard.count, first.runs_total);
    let missing: Vec<String> = (1..=n)
        .filter(|i| !shards.iter().any(|(_, _, s)| s.index == *i))
        .map(|i| i.to_string())
        .collect();
    ensure!(
        missing.is_empty(),
        "missing shards {} of {n}: run `magsim dataset --shard I/{n}` for each, then merge all {n}",
        missing.join(", ")
    );

    let mut runs: BTreeMap<usize, (RunEntry, &Path)> = BTreeMap::new();
    let mut incomplete = Vec::new();
    for (path, m, shard) in &shards {
        for e in &m.runs {
            ensure!(
                e.index < total && shard.takes(e.index),
                "{}: run {} (index {}) does not belong to shard {}/{n}",
                path.display(),
                e.id,
                e.index,
                shard.index
            );
            if let Some((_, other)) = runs.insert(e.index, (e.clone(), path.as_path())) {
                bail!(
                    "run {} is in both {} and {}",
                    e.id,
                    other.display(),
                    path.display()
                );
            }
        }
        if m.runs.len() < shard.size(total) {
            incomplete.push(format!(
                "shard {}/{n} ({}) has {} of {} runs",
                shard.index,
                path.display(),
                m.runs.len(),
                shard.size(total)
            ));
        }
    }
    ensure!(
        incomplete.is_empty(),
        "incomplete shards (run them again; finished runs are kept): {}",
        incomplete.join("; ")
    );

    let out_dir = match args.out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if args.check {
        for (e, shard_path) in runs.values() {
            let beside_out = out_dir.join(&e.file);
            let path = if beside_out.exists() {
                beside_out
            } else {
                shard_path.parent().unwrap_or(Path::new("")).join(&e.file)
            };
            let (sha256, size) =
                hash_file(&path).with_context(|| format!("cannot read {}", path.display()))?;
            ensure!(
                sha256 == e.sha256 && size == e.size_bytes,
                "{} does not match its manifest entry (sha256 {sha256}, expected {}): regenerate it with its shard",
                path.display(),
                e.sha256
            );
        }
    }
    magsim_msgs::atomic::check_writable(&args.out)?;
    let merged = Manifest {
        shard: None,
        runs: runs.into_values().map(|(e, _)| e).collect(),
        ..first.clone()
    };
    write_manifest(&args.out, &merged)?;
    eprintln!(
        "merged {n} shards of '{}' ({}) into {}{}",
        merged.spec.name,
        runs_text(total),
        args.out.display(),
        if args.check {
            "; every file checked"
        } else {
            ""
        },
    );
    Ok(())
}
