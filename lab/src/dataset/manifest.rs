//! The manifest: what a dataset's folder holds, read and written atomically.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::spec::Run;
use super::{Shard, MAGSIM_VERSION};
use crate::error::{Error, Result};

/// `manifest.json`, or `manifest-shard-I-of-N.json`: the finished runs in run-list
/// order. Nothing in it depends on the machine, the clock or the output folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub spec: SpecInfo,
    pub magsim_version: String,
    /// Runs in the whole spec (all shards).
    pub runs_total: usize,
    pub shard: Option<Shard>,
    pub runs: Vec<RunEntry>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpecInfo {
    pub name: String,
    /// Of the spec file's bytes.
    pub sha256: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunEntry {
    /// Position in the spec's run list.
    pub index: usize,
    pub id: String,
    /// Relative to the manifest's folder.
    pub file: String,
    pub world: WorldInfo,
    pub route: String,
    pub seed: u64,
    /// The spec's entry: default, random, identity, or a file relative to the spec.
    pub distortion: String,
    pub distortion_sha256: Option<String>,
    pub noise_ut: f64,
    /// The spec's duration; `null`: the route once.
    pub requested_duration_s: Option<f64>,
    /// Simulated seconds logged.
    pub duration_s: f64,
    pub sha256: String,
    pub size_bytes: u64,
    pub summary: sim::run::RunSummary,
    /// The spec's realism profile (`profile = "…"`, relative to the spec) and the
    /// sha256 of its bytes; absent without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile_sha256: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldInfo {
    /// The world file's `name`.
    pub name: String,
    /// The spec's entry, relative to the spec; `null` for the embedded warehouse.
    pub file: Option<String>,
    /// Of the world's TOML text.
    pub sha256: String,
}

impl RunEntry {
    /// Everything that decides a run's bytes, but not its place in the list.
    #[allow(clippy::type_complexity)]
    pub fn settings(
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
        (&Option<String>, &Option<String>),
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
            (&self.profile, &self.profile_sha256),
        )
    }
}

impl Run<'_> {
    /// The manifest entry of this run once its file is written.
    pub fn entry(
        &self,
        sha256: String,
        size_bytes: u64,
        summary: sim::run::RunSummary,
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
            duration_s: summary.duration_s,
            sha256,
            size_bytes,
            summary,
            profile: self.profile.map(|p| p.entry.clone()),
            profile_sha256: self.profile.map(|p| p.sha256.clone()),
        }
    }

    /// An entry with this run's settings, for comparing with one found on disk.
    pub fn settings_probe(&self) -> RunEntry {
        self.entry(String::new(), 0, sim::run::RunSummary::default())
    }
}

pub fn manifest_name(shard: Option<Shard>) -> String {
    match shard {
        Some(s) => format!("manifest-shard-{}-of-{}.json", s.index, s.count),
        None => "manifest.json".into(),
    }
}

pub fn read_manifest(path: &Path) -> Result<Manifest> {
    let text = std::fs::read_to_string(path).map_err(Error::file("read manifest", path))?;
    serde_json::from_str(&text).map_err(|e| Error::Input {
        path: path.into(),
        line: Some(e.line()),
        message: format!("not a dataset manifest: {e}"),
    })
}

/// Pretty JSON, synced temporary file + rename: a reader never sees half a manifest.
pub fn write_manifest(path: &Path, manifest: &Manifest) -> Result<()> {
    let mut text = serde_json::to_string_pretty(manifest)
        .map_err(|e| Error::invalid(format!("manifest serializes: {e}")))?;
    text.push('\n');
    magsim_msgs::atomic::write_atomic(path, text.as_bytes()).map_err(|e| match e {
        magsim_msgs::Error::Io { path, source } => Error::File {
            what: "write manifest",
            path,
            source,
        },
        other => Error::Files(other),
    })
}

/// sha256 (hex) and size of a file.
pub fn hash_file(path: &Path) -> std::io::Result<(String, u64)> {
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    let size = std::io::copy(&mut file, &mut hasher)?;
    Ok((format!("{:x}", hasher.finalize()), size))
}

/// Entries of every manifest in `dir` (the full one and any shard's) written by this
/// magsim version, by run id: the runs that may already be done. A manifest that
/// cannot be read is skipped with a warning line.
pub fn entries_on_disk(dir: &Path, warn: &dyn Fn(&str)) -> BTreeMap<String, RunEntry> {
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
            Ok(m) if m.magsim_version == MAGSIM_VERSION => {
                for e in m.runs {
                    found.entry(e.id.clone()).or_insert(e);
                }
            }
            Ok(_) => {} // another version's runs may differ: redo them
            Err(e) => warn(&format!("magsim: warning: ignoring {name}: {e}")),
        }
    }
    found
}

/// Remove temporary files that a killed earlier invocation left for these names
/// (this process's own are removed by the log writer and the interrupt handler).
pub fn remove_stale_partials(dir: &Path, names: &BTreeSet<String>) {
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
