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

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, ensure, Context, Result};
use clap::{Args, Subcommand};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use toml::Spanned;

use sim::sensors::DistortionSpec;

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
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub jobs: Option<u64>,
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
// The spec

/// The spec file as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    name: Spanned<String>,
    worlds: Spanned<Vec<Spanned<String>>>,
    routes: Option<Spanned<Vec<Spanned<String>>>>,
    seeds: Spanned<Seeds>,
    distortions: Option<Spanned<Vec<Spanned<String>>>>,
    noise_ut: Option<Spanned<Vec<Spanned<f64>>>>,
    duration_s: Option<Spanned<Vec<Spanned<f64>>>>,
}

#[derive(Deserialize)]
#[serde(
    untagged,
    expecting = "a list of seeds, e.g. [0, 1, 2], or a range, e.g. { first = 0, count = 100 }"
)]
enum Seeds {
    List(Vec<u64>),
    Range(SeedRange),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SeedRange {
    first: u64,
    count: u64,
}

/// A run list's size past which a spec is surely a typo.
const MAX_RUNS: usize = 1_000_000;

/// A validated spec: every world loaded, every file found.
struct Spec {
    name: String,
    sha256: String,
    worlds: Vec<SpecWorld>,
    /// `None`: each world's default route.
    routes: Option<Vec<String>>,
    seeds: Vec<u64>,
    distortions: Vec<SpecDistortion>,
    noise_ut: Vec<f64>,
    /// `None`: the route once.
    durations_s: Vec<Option<f64>>,
}

struct SpecWorld {
    /// In run ids: `warehouse`, or the file's stem.
    label: String,
    /// The entry as the spec writes it, `None` for the embedded warehouse.
    file: Option<String>,
    world: sim::world::World,
    text: String,
    sha256: String,
}

struct SpecDistortion {
    /// In run ids: `default`, `random`, `identity`, or the file's stem.
    label: String,
    /// The entry as the spec writes it.
    entry: String,
    spec: DistortionSpec,
    /// Of a distortion file's bytes.
    sha256: Option<String>,
}

/// One run of the list.
struct Run<'a> {
    index: usize,
    id: String,
    world: &'a SpecWorld,
    route: String,
    seed: u64,
    distortion: &'a SpecDistortion,
    noise_ut: f64,
    duration_s: Option<f64>,
}

impl Run<'_> {
    fn file(&self) -> String {
        format!("{}.mcap", self.id)
    }

    /// The settings `magsim generate` would build from the same options.
    fn config(&self) -> sim::run::RunConfig {
        sim::run::RunConfig {
            route: Some(self.route.clone()),
            seed: self.seed,
            duration_s: self.duration_s,
            distortion: self.distortion.spec.clone(),
            noise_ut: self.noise_ut,
            ..Default::default()
        }
    }
}

/// `path:line: message`, the way sim reports file errors.
fn spec_error(path: &Path, text: &str, span: Option<Range<usize>>, message: &str) -> anyhow::Error {
    match span {
        Some(span) => {
            let line = text.as_bytes()[..span.start.min(text.len())]
                .iter()
                .filter(|&&c| c == b'\n')
                .count()
                + 1;
            anyhow::anyhow!("{}:{line}: {message}", path.display())
        }
        None => anyhow::anyhow!("{}: {message}", path.display()),
    }
}

fn sha256_hex(bytes: &[u8]) -> String {
    format!("{:x}", Sha256::digest(bytes))
}

/// The first entry of `items` whose key repeats an earlier one.
fn first_duplicate<T, K: Ord>(items: &[T], key: impl Fn(&T) -> K) -> Option<&T> {
    let mut seen = BTreeSet::new();
    items.iter().find(|item| !seen.insert(key(item)))
}

/// Letters, digits, `.`, `_` and `-` as they are; anything else `_`; never a leading dot.
fn file_safe(s: &str) -> String {
    let mut out: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if out.starts_with('.') || out.is_empty() {
        out.insert(0, '_');
    }
    out
}

impl Spec {
    fn from_file(path: &Path, sensors: usize) -> Result<Self> {
        let bytes =
            std::fs::read(path).with_context(|| format!("cannot read spec {}", path.display()))?;
        let text = String::from_utf8(bytes)
            .map_err(|_| anyhow::anyhow!("{}: not UTF-8 text", path.display()))?;
        let parsed: SpecFile = toml::from_str(&text)
            .map_err(|e| spec_error(path, &text, e.span(), e.message().trim()))?;
        let dir = path.parent().unwrap_or(Path::new(""));
        let err =
            |span: Range<usize>, message: String| spec_error(path, &text, Some(span), &message);

        /// A list that must not be empty or repeat an entry.
        fn checked<'a, T, K: Ord + std::fmt::Display>(
            list: &'a Spanned<Vec<Spanned<T>>>,
            what: &str,
            key: impl Fn(&T) -> K,
            err: &dyn Fn(Range<usize>, String) -> anyhow::Error,
        ) -> Result<&'a [Spanned<T>]> {
            ensure!(
                !list.get_ref().is_empty(),
                err(list.span(), format!("{what}: empty list"))
            );
            if let Some(dup) = first_duplicate(list.get_ref(), |v| key(v.get_ref())) {
                bail!(err(
                    dup.span(),
                    format!("{what}: '{}' appears twice", key(dup.get_ref()))
                ));
            }
            Ok(list.get_ref())
        }

        let name = parsed.name.get_ref().trim().to_string();
        ensure!(
            !name.is_empty(),
            err(parsed.name.span(), "name: empty".into())
        );

        let mut worlds = Vec::new();
        for entry in checked(&parsed.worlds, "worlds", |s: &String| s.clone(), &err)? {
            let world = if entry.get_ref() == "warehouse" {
                SpecWorld {
                    label: "warehouse".into(),
                    file: None,
                    world: sim::world::World::warehouse(),
                    text: sim::world::WAREHOUSE_TOML.into(),
                    sha256: sha256_hex(sim::world::WAREHOUSE_TOML.as_bytes()),
                }
            } else {
                let file = dir.join(entry.get_ref());
                let text = std::fs::read_to_string(&file).map_err(|e| {
                    err(
                        entry.span(),
                        format!("cannot read world file {}: {e}", file.display()),
                    )
                })?;
                let world = sim::world::World::from_str(&text)
                    .map_err(|e| err(entry.span(), e.in_file(&file).to_string()))?;
                let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned());
                SpecWorld {
                    label: file_safe(&stem.unwrap_or_default()),
                    file: Some(entry.get_ref().clone()),
                    sha256: sha256_hex(text.as_bytes()),
                    world,
                    text,
                }
            };
            if let Some(other) = worlds.iter().find(|w: &&SpecWorld| w.label == world.label) {
                bail!(err(
                    entry.span(),
                    format!(
                        "worlds: '{}' and '{}' would both be called '{}' in run ids",
                        other.file.as_deref().unwrap_or("warehouse"),
                        entry.get_ref(),
                        world.label
                    )
                ));
            }
            worlds.push(world);
        }

        let routes = match &parsed.routes {
            None => {
                for w in &worlds {
                    w.world
                        .default_route()
                        .map_err(|e| err(parsed.worlds.span(), format!("{}: {e}", w.label)))?;
                }
                None
            }
            Some(list) => {
                let routes = checked(list, "routes", |s: &String| s.clone(), &err)?;
                for route in routes {
                    for w in &worlds {
                        w.world
                            .route(route.get_ref())
                            .map_err(|e| err(route.span(), format!("world '{}': {e}", w.label)))?;
                    }
                }
                Some(routes.iter().map(|r| r.get_ref().clone()).collect())
            }
        };

        let seeds: Vec<u64> = match parsed.seeds.get_ref() {
            Seeds::List(list) => {
                ensure!(
                    !list.is_empty(),
                    err(parsed.seeds.span(), "seeds: empty list".into())
                );
                if let Some(dup) = first_duplicate(list, |&s| s) {
                    bail!(err(
                        parsed.seeds.span(),
                        format!("seeds: {dup} appears twice")
                    ));
                }
                list.clone()
            }
            Seeds::Range(SeedRange { first, count }) => {
                let span = parsed.seeds.span();
                ensure!(
                    *count >= 1,
                    err(span, "seeds: count must be at least 1".into())
                );
                ensure!(
                    *count as u128 <= MAX_RUNS as u128,
                    err(
                        span.clone(),
                        format!("seeds: count {count} is more than {MAX_RUNS} runs")
                    )
                );
                let last = first.checked_add(count - 1).ok_or_else(|| {
                    err(
                        span,
                        format!("seeds: {first} + {count} passes the largest seed"),
                    )
                })?;
                (*first..=last).collect()
            }
        };

        let default_distortions = Spanned::new(0..0, vec![Spanned::new(0..0, "default".into())]);
        let mut distortions: Vec<SpecDistortion> = Vec::new();
        for entry in checked(
            parsed.distortions.as_ref().unwrap_or(&default_distortions),
            "distortions",
            |s: &String| s.clone(),
            &err,
        )? {
            let d = match entry.get_ref().as_str() {
                builtin @ ("default" | "random" | "identity") => SpecDistortion {
                    label: builtin.into(),
                    entry: builtin.into(),
                    spec: builtin.parse().unwrap_or(DistortionSpec::Default),
                    sha256: None,
                },
                file_entry => {
                    let file = dir.join(file_entry);
                    let bytes = std::fs::read(&file).map_err(|e| {
                        err(
                            entry.span(),
                            format!("cannot read distortion file {}: {e}", file.display()),
                        )
                    })?;
                    sim::sensors::read_distortion_file(&file, sensors)
                        .map_err(|e| err(entry.span(), e.to_string()))?;
                    let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned());
                    SpecDistortion {
                        label: file_safe(&stem.unwrap_or_default()),
                        entry: file_entry.into(),
                        spec: DistortionSpec::File(file),
                        sha256: Some(sha256_hex(&bytes)),
                    }
                }
            };
            if let Some(other) = distortions.iter().find(|o| o.label == d.label) {
                bail!(err(
                    entry.span(),
                    format!(
                        "distortions: '{}' and '{}' would both be called '{}' in run ids",
                        other.entry, d.entry, d.label
                    )
                ));
            }
            distortions.push(d);
        }

        let default_noise = Spanned::new(0..0, vec![Spanned::new(0..0, 0.2)]);
        let noise_list = parsed.noise_ut.as_ref().unwrap_or(&default_noise);
        let noise_ut = checked(noise_list, "noise_ut", |v: &f64| OrdF64::of(*v), &err)?;
        for v in noise_ut {
            ensure!(
                v.get_ref().is_finite() && *v.get_ref() >= 0.0,
                err(
                    v.span(),
                    format!("noise_ut: σ must be finite and ≥ 0 µT, got {}", v.get_ref())
                )
            );
        }
        let durations_s = match &parsed.duration_s {
            None => vec![None],
            Some(list) => {
                let list = checked(list, "duration_s", |v: &f64| OrdF64::of(*v), &err)?;
                for v in list {
                    ensure!(
                        v.get_ref().is_finite() && *v.get_ref() > 0.0,
                        err(
                            v.span(),
                            format!(
                                "duration_s: must be a positive number of seconds, got {}",
                                v.get_ref()
                            )
                        )
                    );
                }
                list.iter().map(|v| Some(*v.get_ref())).collect()
            }
        };

        let spec = Spec {
            name,
            sha256: sha256_hex(text.as_bytes()),
            routes,
            seeds,
            distortions,
            noise_ut: noise_ut.iter().map(|v| *v.get_ref() + 0.0).collect(),
            durations_s,
            worlds,
        };
        let routes_per_world = spec.routes.as_ref().map_or(1, Vec::len);
        let count = [
            spec.worlds.len(),
            routes_per_world,
            spec.seeds.len(),
            spec.distortions.len(),
            spec.noise_ut.len(),
            spec.durations_s.len(),
        ]
        .iter()
        .try_fold(1usize, |acc, &n| acc.checked_mul(n))
        .filter(|&n| n <= MAX_RUNS);
        ensure!(
            count.is_some(),
            "{}: more than {MAX_RUNS} runs; is a list or count mistyped?",
            path.display()
        );
        let runs = spec.runs();
        if let Some(dup) = first_duplicate(&runs, |r| r.id.clone()) {
            bail!("{}: two runs would be called '{}'", path.display(), dup.id);
        }
        Ok(spec)
    }

    /// The run list: worlds × routes × seeds × distortions × noise × durations, nested
    /// in that order.
    fn runs(&self) -> Vec<Run<'_>> {
        let mut runs = Vec::new();
        for world in &self.worlds {
            let routes = match &self.routes {
                Some(routes) => routes.clone(),
                None => world
                    .world
                    .default_route()
                    .map(|r| vec![r.name.clone()])
                    .unwrap_or_default(),
            };
            for route in &routes {
                for &seed in &self.seeds {
                    for distortion in &self.distortions {
                        for &noise_ut in &self.noise_ut {
                            for &duration_s in &self.durations_s {
                                let duration = match duration_s {
                                    Some(d) => format!("d{d}"),
                                    None => "once".into(),
                                };
                                let id = format!(
                                    "{}-{}-s{seed}-{}-n{noise_ut}-{duration}",
                                    world.label,
                                    file_safe(route),
                                    distortion.label
                                );
                                runs.push(Run {
                                    index: runs.len(),
                                    id,
                                    world,
                                    route: route.clone(),
                                    seed,
                                    distortion,
                                    noise_ut,
                                    duration_s,
                                });
                            }
                        }
                    }
                }
            }
        }
        runs
    }
}

/// An f64 ordered by its bits, to find duplicates (the values are finite or rejected).
#[derive(PartialEq, Eq, PartialOrd, Ord)]
struct OrdF64(u64);

impl OrdF64 {
    fn of(v: f64) -> Self {
        Self((v + 0.0).to_bits())
    }
}

impl std::fmt::Display for OrdF64 {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}", f64::from_bits(self.0))
    }
}

// ---------------------------------------------------------------------------------
// The manifest

/// `manifest.json`, or `manifest-shard-I-of-N.json`: the finished runs in run-list
/// order. Nothing in it depends on the machine, the clock or the output folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Manifest {
    spec: SpecInfo,
    magsim_version: String,
    /// Runs in the whole spec (all shards).
    runs_total: usize,
    shard: Option<Shard>,
    runs: Vec<RunEntry>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct SpecInfo {
    name: String,
    /// Of the spec file's bytes.
    sha256: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RunEntry {
    /// Position in the spec's run list.
    index: usize,
    id: String,
    /// Relative to the manifest's folder.
    file: String,
    world: WorldInfo,
    route: String,
    seed: u64,
    /// The spec's entry: default, random, identity, or a file relative to the spec.
    distortion: String,
    distortion_sha256: Option<String>,
    noise_ut: f64,
    /// The spec's duration; `null`: the route once.
    requested_duration_s: Option<f64>,
    /// Simulated seconds logged.
    duration_s: f64,
    sha256: String,
    size_bytes: u64,
    summary: RunStats,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct WorldInfo {
    /// The world file's `name`.
    name: String,
    /// The spec's entry, relative to the spec; `null` for the embedded warehouse.
    file: Option<String>,
    /// Of the world's TOML text.
    sha256: String,
}

/// [`sim::run::RunSummary`]'s figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RunStats {
    distance_m: f64,
    frames: u64,
    messages: u64,
    dipoles: usize,
    contact_steps: u64,
    max_height_error_m: f64,
    route_finished: bool,
    odom_final_error_m: f64,
    odom_error_per_100m: f64,
    odom_final_yaw_error_rad: f64,
}

impl From<&sim::run::RunSummary> for RunStats {
    fn from(s: &sim::run::RunSummary) -> Self {
        Self {
            distance_m: s.distance_m,
            frames: s.frames,
            messages: s.messages,
            dipoles: s.dipoles,
            contact_steps: s.contact_steps,
            max_height_error_m: s.max_height_error_m,
            route_finished: s.route_finished,
            odom_final_error_m: s.odom_final_error_m,
            odom_error_per_100m: s.odom_error_per_100m,
            odom_final_yaw_error_rad: s.odom_final_yaw_error_rad,
        }
    }
}

impl RunEntry {
    /// Everything that decides a run's bytes, but not its place in the list.
    #[allow(clippy::type_complexity)]
    fn settings(
        &self,
    ) -> (
        &str,
        &str,
        &WorldInfo,
        &str,
        u64,
        &str,
        &Option<String>,
        u64,
        Option<u64>,
    ) {
        (
            &self.id,
            &self.file,
            &self.world,
            &self.route,
            self.seed,
            &self.distortion,
            &self.distortion_sha256,
            self.noise_ut.to_bits(),
            self.requested_duration_s.map(f64::to_bits),
        )
    }
}

impl Run<'_> {
    /// The manifest entry of this run once its file is written.
    fn entry(
        &self,
        duration_s: f64,
        sha256: String,
        size_bytes: u64,
        summary: RunStats,
    ) -> RunEntry {
        RunEntry {
            index: self.index,
            id: self.id.clone(),
            file: self.file(),
            world: WorldInfo {
                name: self.world.world.name.clone(),
                file: self.world.file.clone(),
                sha256: self.world.sha256.clone(),
            },
            route: self.route.clone(),
            seed: self.seed,
            distortion: self.distortion.entry.clone(),
            distortion_sha256: self.distortion.sha256.clone(),
            noise_ut: self.noise_ut,
            requested_duration_s: self.duration_s,
            duration_s,
            sha256,
            size_bytes,
            summary,
        }
    }

    /// An entry with this run's settings, for comparing with one found on disk.
    fn settings_probe(&self) -> RunEntry {
        self.entry(
            0.0,
            String::new(),
            0,
            RunStats::from(&sim::run::RunSummary::default()),
        )
    }
}

fn manifest_name(shard: Option<Shard>) -> String {
    match shard {
        Some(s) => format!("manifest-shard-{}-of-{}.json", s.index, s.count),
        None => "manifest.json".into(),
    }
}

fn read_manifest(path: &Path) -> Result<Manifest> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read manifest {}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}:{}: not a dataset manifest: {e}",
            path.display(),
            e.line()
        )
    })
}

/// Pretty JSON, temporary file + rename: a reader never sees half a manifest.
fn write_manifest(path: &Path, manifest: &Manifest) -> Result<()> {
    let mut text = serde_json::to_string_pretty(manifest).context("manifest serializes")?;
    text.push('\n');
    let tmp = sim::log::temporary_path(path);
    let write = || -> std::io::Result<()> {
        use std::io::Write;
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(text.as_bytes())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        anyhow::anyhow!("cannot write manifest {}: {e}", path.display())
    })
}

/// sha256 (hex) and size of a file.
fn hash_file(path: &Path) -> std::io::Result<(String, u64)> {
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    let size = std::io::copy(&mut file, &mut hasher)?;
    Ok((format!("{:x}", hasher.finalize()), size))
}

/// Entries of every manifest in `dir` (the full one and any shard's) written by this
/// magsim version, by run id: the runs that may already be done.
fn entries_on_disk(dir: &Path) -> BTreeMap<String, RunEntry> {
    let mut found = BTreeMap::new();
    let Ok(listing) = std::fs::read_dir(dir) else {
        return found;
    };
    let mut names: Vec<String> = listing
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            n == "manifest.json" || (n.starts_with("manifest-shard-") && n.ends_with(".json"))
        })
        .collect();
    names.sort();
    for name in names {
        match read_manifest(&dir.join(&name)) {
            Ok(m) if m.magsim_version == env!("CARGO_PKG_VERSION") => {
                for e in m.runs {
                    found.entry(e.id.clone()).or_insert(e);
                }
            }
            Ok(_) => {} // another version's runs may differ: redo them
            Err(e) => eprintln!("magsim: warning: ignoring {name}: {e:#}"),
        }
    }
    found
}

/// Remove temporary files that a killed earlier invocation left for these names
/// (this process's own are removed by the log writer and the interrupt handler).
fn remove_stale_partials(dir: &Path, names: &BTreeSet<String>) {
    let Ok(listing) = std::fs::read_dir(dir) else {
        return;
    };
    let own = format!(".partial-{}", std::process::id());
    for e in listing.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some((base, _pid)) = name
            .strip_prefix('.')
            .and_then(|n| n.rsplit_once(".partial-"))
        else {
            continue;
        };
        if names.contains(base) && !name.ends_with(&own) {
            let _ = std::fs::remove_file(e.path());
        }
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
    crate::generate::check_output(&manifest_path)?;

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
            "shard {}/{}, {} of {} runs",
            s.index,
            s.count,
            selected.len(),
            runs.len()
        ),
        None => format!("{} runs", runs.len()),
    };
    eprintln!(
        "dataset '{}' ({where_}): skipped {skipped} runs already done, {} to generate",
        spec.name,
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
        Some(n) => usize::try_from(n).unwrap_or(usize::MAX),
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
        let entry = r.entry(summary.duration_s, sha256, size, RunStats::from(&summary));
        let mut entries = state.lock().expect("not poisoned");
        entries.insert(r.index, entry);
        write_manifest(&manifest_path, &manifest(&entries))?;
        let k = finished.fetch_add(1, Ordering::SeqCst) + 1;
        if !args.quiet {
            eprintln!(
                "[{k}/{}] {}: {:.1} s simulated in {:.1} s",
                todo.len(),
                r.id,
                summary.duration_s,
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
        return Err(e.context(format!(
            "{generated} runs finished and kept in {}",
            manifest_path.display()
        )));
    }
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "dataset '{}': {} runs in {} ({generated} generated in {wall:.1} s with {jobs} jobs, {skipped} already done); manifest {}",
        spec.name,
        selected.len(),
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
    crate::generate::check_output(&args.out)?;
    let merged = Manifest {
        shard: None,
        runs: runs.into_values().map(|(e, _)| e).collect(),
        ..first.clone()
    };
    write_manifest(&args.out, &merged)?;
    eprintln!(
        "merged {n} shards: {total} runs of '{}'{} into {}",
        merged.spec.name,
        if args.check {
            ", every file checked"
        } else {
            ""
        },
        args.out.display()
    );
    Ok(())
}
