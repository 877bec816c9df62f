//! `magsim dataset --spec FILE --out DIR`: keep the runs already done, generate the
//! others in parallel (in list order; a failure stops new runs from starting), and
//! rewrite the manifest after each one.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use super::manifest::{
    entries_on_disk, hash_file, manifest_name, remove_stale_partials, write_manifest, Manifest,
    RunEntry, SpecInfo,
};
use super::spec::{Run, Spec};
use super::{runs_text, Progress, Shard, MAGSIM_VERSION};
use crate::error::{Error, Result};

/// What `magsim dataset --spec FILE --out DIR` generates.
#[derive(Clone, Debug)]
pub struct DatasetSettings {
    /// The spec (TOML); see docs/datasets.md.
    pub spec: PathBuf,
    /// Output folder (created if missing): one .mcap per run and the manifest.
    pub out: PathBuf,
    /// Runs generated at once. `None`: the available parallelism.
    pub jobs: Option<usize>,
    /// Only this shard's runs; the manifest is then manifest-shard-I-of-N.json.
    pub shard: Option<Shard>,
    /// No progress line per finished run.
    pub quiet: bool,
}

/// A finished dataset (or shard); its `Display` is the program's closing line.
#[derive(Clone, Debug)]
pub struct Generated {
    pub name: String,
    /// Runs of the dataset (or shard), all now in the manifest.
    pub runs: usize,
    pub generated: usize,
    /// Runs found done and kept.
    pub skipped: usize,
    pub jobs: usize,
    pub wall_s: f64,
    pub out: PathBuf,
    pub manifest: PathBuf,
}

impl std::fmt::Display for Generated {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "dataset '{}': {} in {} ({} generated in {:.1} s, {} at a time; {} already done); manifest {}",
            self.name,
            runs_text(self.runs),
            self.out.display(),
            self.generated,
            self.wall_s,
            self.jobs,
            self.skipped,
            self.manifest.display()
        )
    }
}

/// Generate the runs of `settings.spec` (or of its shard) that `settings.out` does
/// not hold yet; the progress lines say what was skipped and each run finished.
pub fn generate(settings: &DatasetSettings, progress: Progress) -> Result<Generated> {
    let robot = sim::robot::Robot::scout_mini();
    let spec = Spec::from_file(&settings.spec, robot.sensors.len())?;
    let runs = spec.runs();
    let selected: Vec<&Run> = runs
        .iter()
        .filter(|r| settings.shard.is_none_or(|s| s.takes(r.index)))
        .collect();
    let out = &settings.out;
    std::fs::create_dir_all(out).map_err(Error::file("create the output folder", out))?;
    let manifest_path = out.join(manifest_name(settings.shard));
    magsim_msgs::atomic::check_writable(&manifest_path)?;

    let (done, todo) = resume(out, &selected, progress);
    let mut names: BTreeSet<String> = todo.iter().map(|r| r.file()).collect();
    names.insert(manifest_name(settings.shard));
    remove_stale_partials(out, &names);
    let skipped = done.len();
    let scope = match settings.shard {
        Some(s) => format!(
            "shard {}/{}, {} of {}",
            s.index,
            s.count,
            selected.len(),
            runs_text(runs.len())
        ),
        None => runs_text(runs.len()),
    };
    progress(&format!(
        "dataset '{}' ({scope}): skipped {} already done, {} to generate",
        spec.name,
        runs_text(skipped),
        todo.len()
    ));
    let book = Book {
        path: manifest_path.clone(),
        spec: SpecInfo {
            name: spec.name.clone(),
            sha256: spec.sha256.clone(),
        },
        runs_total: runs.len(),
        shard: settings.shard,
        entries: Mutex::new(done),
    };
    book.write()?;

    let jobs = match settings.jobs {
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    }
    .min(todo.len().max(1));
    let runner = Runner {
        robot: &robot,
        out,
        book: &book,
        todo: todo.len(),
        finished: AtomicUsize::new(0),
        progress: (!settings.quiet).then_some(progress),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(|i| format!("dataset-{i}"))
        .build()
        .map_err(|source| Error::Threads { source })?;
    let started = Instant::now();
    let result = in_parallel(&pool, &todo, |r| runner.run(r));
    let generated = runner.finished.load(Ordering::SeqCst);
    result.map_err(|first| Error::Stopped {
        first: Box::new(first),
        finished: generated,
        manifest: manifest_path.clone(),
    })?;
    Ok(Generated {
        name: spec.name.clone(),
        runs: selected.len(),
        generated,
        skipped,
        jobs,
        wall_s: started.elapsed().as_secs_f64(),
        out: out.clone(),
        manifest: manifest_path,
    })
}

/// Split `selected` into the runs already done (their file is in `out` with the
/// checksum and settings a manifest there gives it) and those to generate.
fn resume<'r, 's>(
    out: &Path,
    selected: &[&'r Run<'s>],
    progress: Progress,
) -> (BTreeMap<usize, RunEntry>, Vec<&'r Run<'s>>) {
    let on_disk = entries_on_disk(out, progress);
    let mut done = BTreeMap::new();
    let mut todo = Vec::new();
    for &r in selected {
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
    (done, todo)
}

/// The manifest being written: its fixed part and the runs finished so far.
struct Book {
    path: PathBuf,
    spec: SpecInfo,
    runs_total: usize,
    shard: Option<Shard>,
    entries: Mutex<BTreeMap<usize, RunEntry>>,
}

impl Book {
    fn manifest(&self, entries: &BTreeMap<usize, RunEntry>) -> Manifest {
        Manifest {
            spec: self.spec.clone(),
            magsim_version: MAGSIM_VERSION.into(),
            runs_total: self.runs_total,
            shard: self.shard,
            runs: entries.values().cloned().collect(),
        }
    }

    fn write(&self) -> Result<()> {
        let entries = self.entries.lock().expect("not poisoned");
        write_manifest(&self.path, &self.manifest(&entries))
    }

    /// Add a finished run and rewrite the manifest (one writer at a time).
    fn insert(&self, entry: RunEntry) -> Result<()> {
        let mut entries = self.entries.lock().expect("not poisoned");
        entries.insert(entry.index, entry);
        write_manifest(&self.path, &self.manifest(&entries))
    }
}

/// Generates one run at a time, on any worker thread.
struct Runner<'a> {
    robot: &'a sim::robot::Robot,
    out: &'a Path,
    book: &'a Book,
    /// Runs to generate, for "[k/n]".
    todo: usize,
    finished: AtomicUsize,
    /// `None`: quiet.
    progress: Option<Progress<'a>>,
}

impl Runner<'_> {
    fn run(&self, r: &Run) -> Result<()> {
        let t0 = Instant::now();
        let path = self.out.join(r.file());
        let summary = r
            .config(self.robot)
            .and_then(|config| {
                sim::run::generate(
                    &r.world.world,
                    &r.world.text,
                    self.robot,
                    &config,
                    &path,
                    &mut |_, _| {},
                )
            })
            .map_err(|e| Error::Run {
                id: r.id.clone(),
                source: Box::new(e.into()),
            })?;
        let (sha256, size) = hash_file(&path).map_err(Error::file("read back", &path))?;
        let simulated_s = summary.duration_s;
        self.book.insert(r.entry(sha256, size, summary))?;
        let k = self.finished.fetch_add(1, Ordering::SeqCst) + 1;
        if let Some(progress) = self.progress {
            progress(&format!(
                "[{k}/{}] {}: {:.1} s simulated in {:.1} s",
                self.todo,
                r.id,
                simulated_s,
                t0.elapsed().as_secs_f64()
            ));
        }
        Ok(())
    }
}

/// `f` on every item, one per thread of `pool` at a time, taken in order; after the
/// first failure no new item starts, and that failure is returned once the running
/// ones end.
fn in_parallel<T: Sync>(
    pool: &rayon::ThreadPool,
    items: &[T],
    f: impl Fn(&T) -> Result<()> + Sync,
) -> Result<()> {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<Error>> = Mutex::new(None);
    pool.scope(|scope| {
        for _ in 0..pool.current_num_threads() {
            scope.spawn(|_| {
                while !failed.load(Ordering::SeqCst) {
                    let Some(item) = items.get(next.fetch_add(1, Ordering::SeqCst)) else {
                        break;
                    };
                    if let Err(e) = f(item) {
                        failed.store(true, Ordering::SeqCst);
                        first_error.lock().expect("not poisoned").get_or_insert(e);
                    }
                }
            });
        }
    });
    match first_error.into_inner().expect("not poisoned") {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
