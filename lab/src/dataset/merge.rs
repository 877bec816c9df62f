//! `magsim dataset merge --out DIR/manifest.json SHARD_MANIFEST…`: the shards'
//! manifests joined into the one an unsharded run writes, byte for byte, once every
//! shard of one dataset is there and complete.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::manifest::{hash_file, read_manifest, write_manifest, Manifest, RunEntry};
use super::{runs_text, Shard};
use crate::error::{Error, Result};

/// What `magsim dataset merge` joins.
#[derive(Clone, Debug)]
pub struct MergeSettings {
    /// The shard manifests (manifest-shard-I-of-N.json), one per shard.
    pub manifests: Vec<PathBuf>,
    /// The merged manifest to write, e.g. DIR/manifest.json.
    pub out: PathBuf,
    /// Re-hash every run's file (beside `out`, or else beside its shard manifest).
    pub check: bool,
}

/// A merged manifest; its `Display` is the program's closing line.
#[derive(Clone, Debug)]
pub struct Merged {
    pub name: String,
    pub shards: usize,
    pub runs: usize,
    pub out: PathBuf,
    pub checked: bool,
}

impl std::fmt::Display for Merged {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "merged {} shards of '{}' ({}) into {}{}",
            self.shards,
            self.name,
            runs_text(self.runs),
            self.out.display(),
            if self.checked {
                "; every file checked"
            } else {
                ""
            },
        )
    }
}

/// A shard manifest as read: its file, its contents, its shard.
type ShardFile = (PathBuf, Manifest, Shard);

/// Join the shard manifests of `settings` into `settings.out`.
pub fn merge(settings: &MergeSettings) -> Result<Merged> {
    let shards = read_shards(&settings.manifests)?;
    let (_, first, first_shard) = shards
        .first()
        .ok_or_else(|| Error::invalid("no shard manifests given"))?;
    let (n, total) = (first_shard.count, first.runs_total);
    let missing: Vec<String> = (1..=n)
        .filter(|i| !shards.iter().any(|(_, _, s)| s.index == *i))
        .map(|i| i.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(Error::invalid(format!(
            "missing shards {} of {n}: run `magsim dataset --shard I/{n}` for each, then merge all {n}",
            missing.join(", ")
        )));
    }
    let runs = join_runs(&shards, n, total)?;
    if settings.check {
        check_files(&runs, &magsim_msgs::atomic::folder_of(&settings.out))?;
    }
    magsim_msgs::atomic::check_writable(&settings.out)?;
    let merged = Manifest {
        shard: None,
        runs: runs.into_values().map(|(e, _)| e).collect(),
        ..first.clone()
    };
    write_manifest(&settings.out, &merged)?;
    Ok(Merged {
        name: merged.spec.name,
        shards: n,
        runs: total,
        out: settings.out.clone(),
        checked: settings.check,
    })
}

/// Read the shard manifests, refusing a full manifest, shards of different datasets
/// or splittings, and a shard given twice.
fn read_shards(paths: &[PathBuf]) -> Result<Vec<ShardFile>> {
    let mut shards: Vec<ShardFile> = Vec::new();
    for path in paths {
        let m = read_manifest(path)?;
        let shard = m
            .shard
            .ok_or_else(|| Error::invalid(format!("{} is not a shard manifest", path.display())))?;
        // A hand-edited manifest may name any shard: N = 0 once divided by zero.
        if shard.count == 0 || shard.index == 0 || shard.index > shard.count {
            return Err(Error::invalid(format!(
                "{}: shard {}/{} is not a shard (1 ≤ I ≤ N)",
                path.display(),
                shard.index,
                shard.count
            )));
        }
        if let Some((first_path, first, _)) = shards.first() {
            let same = |what: &str, ok: bool| {
                if ok {
                    return Ok(());
                }
                Err(Error::invalid(format!(
                    "{} and {} differ in their {what}: not shards of one dataset",
                    first_path.display(),
                    path.display()
                )))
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
            return Err(Error::invalid(format!(
                "shard {}/{} given twice: {} and {}",
                shard.index,
                shard.count,
                other.display(),
                path.display()
            )));
        }
        shards.push((path.clone(), m, shard));
    }
    Ok(shards)
}

/// Every shard's runs by index, with the manifest each came from; a run in the wrong
/// shard, a run in two, or a shard with runs missing (interrupted) is an error.
fn join_runs(
    shards: &[ShardFile],
    n: usize,
    total: usize,
) -> Result<BTreeMap<usize, (RunEntry, &Path)>> {
    let mut runs: BTreeMap<usize, (RunEntry, &Path)> = BTreeMap::new();
    let mut incomplete = Vec::new();
    for (path, m, shard) in shards {
        for e in &m.runs {
            if !(e.index < total && shard.takes(e.index)) {
                return Err(Error::invalid(format!(
                    "{}: run {} (index {}) does not belong to shard {}/{n}",
                    path.display(),
                    e.id,
                    e.index,
                    shard.index
                )));
            }
            if let Some((_, other)) = runs.insert(e.index, (e.clone(), path.as_path())) {
                return Err(Error::invalid(format!(
                    "run {} is in both {} and {}",
                    e.id,
                    other.display(),
                    path.display()
                )));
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
    if !incomplete.is_empty() {
        return Err(Error::invalid(format!(
            "incomplete shards (run them again; finished runs are kept): {}",
            incomplete.join("; ")
        )));
    }
    Ok(runs)
}

/// Re-hash every run's file: the one in `out_dir`, or else the one beside its shard
/// manifest.
fn check_files(runs: &BTreeMap<usize, (RunEntry, &Path)>, out_dir: &Path) -> Result<()> {
    for (e, shard_path) in runs.values() {
        let beside_out = out_dir.join(&e.file);
        let path = if beside_out.exists() {
            beside_out
        } else {
            shard_path.parent().unwrap_or(Path::new("")).join(&e.file)
        };
        let (sha256, size) = hash_file(&path).map_err(Error::file("read", &path))?;
        if !(sha256 == e.sha256 && size == e.size_bytes) {
            return Err(Error::invalid(format!(
                "{} does not match its manifest entry (sha256 {sha256}, expected {}): regenerate it with its shard",
                path.display(),
                e.sha256
            )));
        }
    }
    Ok(())
}
