//! A dataset spec (TOML) validated into worlds, routes, seeds, distortions, noise
//! levels and durations, and expanded into the run list.

use std::collections::BTreeSet;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use sha2::{Digest, Sha256};
use toml::Spanned;

use sim::sensors::DistortionSpec;

use crate::error::{Error, Result};

mod worlds;
use worlds::{profile_world, routes, worlds};

/// The spec file as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    name: Spanned<String>,
    /// Optional when the profile names a world (the runs are then in it).
    worlds: Option<Spanned<Vec<Spanned<String>>>>,
    routes: Option<Spanned<Vec<Spanned<String>>>>,
    seeds: Spanned<Seeds>,
    distortions: Option<Spanned<Vec<Spanned<String>>>>,
    noise_ut: Option<Spanned<Vec<Spanned<f64>>>>,
    duration_s: Option<Spanned<Vec<Spanned<f64>>>>,
    profile: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(
    untagged,
    expecting = "seeds: a list of whole numbers ≥ 0, e.g. [0, 1, 2], or a range, e.g. { first = 0, count = 100 }"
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
pub struct Spec {
    pub name: String,
    pub sha256: String,
    pub worlds: Vec<SpecWorld>,
    /// `None`: each world's default route.
    pub routes: Option<Vec<String>>,
    pub seeds: Vec<u64>,
    pub distortions: Vec<SpecDistortion>,
    pub noise_ut: Vec<f64>,
    /// `None`: the route once.
    pub durations_s: Vec<Option<f64>>,
    /// A realism profile for every run ([`super::profile`]).
    pub profile: Option<super::profile::SpecProfile>,
}

pub struct SpecWorld {
    /// In run ids: `warehouse`, or the file's stem.
    pub label: String,
    /// The entry as the spec writes it, `None` for the embedded warehouse.
    pub file: Option<String>,
    pub world: sim::world::World,
    pub text: String,
    pub sha256: String,
}

pub struct SpecDistortion {
    /// In run ids: `default`, `random`, `identity`, or the file's stem.
    pub label: String,
    /// The entry as the spec writes it.
    pub entry: String,
    pub spec: DistortionSpec,
    /// Of a distortion file's bytes.
    pub sha256: Option<String>,
}

/// One run of the list.
pub struct Run<'a> {
    pub index: usize,
    pub id: String,
    pub world: &'a SpecWorld,
    pub route: String,
    pub seed: u64,
    pub distortion: &'a SpecDistortion,
    pub noise_ut: f64,
    pub duration_s: Option<f64>,
    pub profile: Option<&'a super::profile::SpecProfile>,
}

impl Run<'_> {
    pub fn file(&self) -> String {
        format!("{}.mcap", self.id)
    }

    /// The settings `magsim generate` would build from the same options (the
    /// profile's robot field placed on `robot`).
    pub fn config(&self, robot: &sim::robot::Robot) -> sim::Result<sim::run::RunConfig> {
        let mut config = sim::run::RunConfig {
            route: Some(self.route.clone()),
            seed: self.seed,
            duration_s: self.duration_s,
            distortion: self.distortion.spec.clone(),
            noise_ut: self.noise_ut,
            ..Default::default()
        };
        if let Some(p) = self.profile {
            p.realism().apply(&mut config, robot)?;
        }
        Ok(config)
    }
}

/// The spec file being read: where its errors point, where its files are.
pub(super) struct Source<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Source<'_> {
    /// `path:line: message`, the way sim reports file errors; `span: None` for the
    /// spec as a whole (`path: message`).
    fn error(&self, span: Option<Range<usize>>, message: impl Into<String>) -> Error {
        Error::Input {
            path: self.path.into(),
            line: span.map(|span| magsim_msgs::error::line_of(self.text, span.start)),
            message: message.into(),
        }
    }

    pub(super) fn error_at(&self, span: Range<usize>, message: impl Into<String>) -> Error {
        self.error(Some(span), message)
    }

    /// A file the spec names: relative to the spec's folder.
    pub(super) fn beside(&self, entry: &str) -> PathBuf {
        self.path.parent().unwrap_or(Path::new("")).join(entry)
    }

    /// A list that must not be empty or repeat an entry.
    fn checked<'l, T, K: Ord + std::fmt::Display>(
        &self,
        list: &'l Spanned<Vec<Spanned<T>>>,
        what: &str,
        key: impl Fn(&T) -> K,
    ) -> Result<&'l [Spanned<T>]> {
        if list.get_ref().is_empty() {
            return Err(self.error_at(list.span(), format!("{what}: empty list")));
        }
        if let Some(dup) = first_duplicate(list.get_ref(), |v| key(v.get_ref())) {
            return Err(self.error_at(
                dup.span(),
                format!("{what}: '{}' appears twice", key(dup.get_ref())),
            ));
        }
        Ok(list.get_ref())
    }
}

pub fn sha256_hex(bytes: &[u8]) -> String {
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

/// In run ids: a file's stem, made file-safe.
fn stem_label(file: &Path) -> String {
    let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned());
    file_safe(&stem.unwrap_or_default())
}

impl Spec {
    /// Read and validate a spec; `sensors` is the robot's magnetometer count (a
    /// distortion file must calibrate each).
    pub fn from_file(path: &Path, sensors: usize) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(Error::file("read spec", path))?;
        let text = String::from_utf8(bytes)
            .map_err(|_| Source { path, text: "" }.error(None, "not UTF-8 text"))?;
        Self::from_str(&text, path, sensors)
    }

    /// A spec's `text`, read from `path` (which errors name and relative world and
    /// distortion files are found beside).
    pub fn from_str(text: &str, path: &Path, sensors: usize) -> Result<Self> {
        let src = Source { path, text };
        let parsed: SpecFile =
            toml::from_str(text).map_err(|e| src.error(e.span(), e.message().trim()))?;
        Self::from_parsed(&parsed, &src, sensors)
    }

    /// Every key checked in the file's order, then the run list as a whole.
    fn from_parsed(parsed: &SpecFile, src: &Source, sensors: usize) -> Result<Self> {
        let name = parsed.name.get_ref().trim().to_string();
        if name.is_empty() {
            return Err(src.error_at(parsed.name.span(), "name: empty"));
        }
        let listed = match &parsed.worlds {
            Some(list) => Some((worlds(list, src)?, list.span())),
            None => None,
        };
        let profile = super::profile::profile(parsed.profile.as_ref(), src)?;
        // Without `worlds`, the runs are in the profile's world; an error about the
        // worlds (a missing default route) then points at the profile.
        let (worlds, worlds_span) = match (listed, &profile) {
            (Some(listed), _) => listed,
            (None, Some(p)) => {
                let span = parsed.profile.as_ref().map_or(0..0, Spanned::span);
                (vec![profile_world(p, span.clone(), src)?], span)
            }
            (None, None) => {
                return Err(src.error(
                    None,
                    "worlds: missing; list them (\"warehouse\" or world files), or name a profile whose world the runs use",
                ))
            }
        };
        let routes = routes(parsed.routes.as_ref(), worlds_span, &worlds, src)?;
        let (default_distortion, default_noise) = super::profile::defaults(profile.as_ref());
        let spec = Spec {
            name,
            sha256: sha256_hex(src.text.as_bytes()),
            routes,
            seeds: seeds(&parsed.seeds, src)?,
            distortions: distortions(
                parsed.distortions.as_ref(),
                &default_distortion,
                sensors,
                src,
            )?,
            noise_ut: noise_levels(parsed.noise_ut.as_ref(), default_noise, src)?,
            durations_s: durations(parsed.duration_s.as_ref(), src)?,
            worlds,
            profile,
        };
        spec.check_run_list(src)?;
        Ok(spec)
    }

    /// At most [`MAX_RUNS`] runs, no two with one id.
    fn check_run_list(&self, src: &Source) -> Result<()> {
        let routes_per_world = self.routes.as_ref().map_or(1, Vec::len);
        let count = [
            self.worlds.len(),
            routes_per_world,
            self.seeds.len(),
            self.distortions.len(),
            self.noise_ut.len(),
            self.durations_s.len(),
        ]
        .iter()
        .try_fold(1usize, |acc, &n| acc.checked_mul(n))
        .filter(|&n| n <= MAX_RUNS);
        if count.is_none() {
            return Err(src.error(
                None,
                format!("more than {MAX_RUNS} runs; is a list or count mistyped?"),
            ));
        }
        let runs = self.runs();
        if let Some(dup) = first_duplicate(&runs, |r| r.id.clone()) {
            return Err(src.error(None, format!("two runs would be called '{}'", dup.id)));
        }
        Ok(())
    }

    /// The run list: worlds × routes × seeds × distortions × noise × durations, nested
    /// in that order.
    pub fn runs(&self) -> Vec<Run<'_>> {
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
                                    profile: self.profile.as_ref(),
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

/// `seeds`: a list without repeats, or `{ first, count }` within u64 and [`MAX_RUNS`].
fn seeds(seeds: &Spanned<Seeds>, src: &Source) -> Result<Vec<u64>> {
    let span = seeds.span();
    match seeds.get_ref() {
        Seeds::List(list) => {
            if list.is_empty() {
                return Err(src.error_at(span, "seeds: empty list"));
            }
            if let Some(dup) = first_duplicate(list, |&s| s) {
                return Err(src.error_at(span, format!("seeds: {dup} appears twice")));
            }
            Ok(list.clone())
        }
        &Seeds::Range(SeedRange { first, count }) => {
            if count < 1 {
                return Err(src.error_at(span, "seeds: count must be at least 1"));
            }
            if count as u128 > MAX_RUNS as u128 {
                return Err(src.error_at(
                    span,
                    format!("seeds: count {count} is more than {MAX_RUNS} runs"),
                ));
            }
            let last = first.checked_add(count - 1).ok_or_else(|| {
                src.error_at(
                    span,
                    format!("seeds: {first} + {count} passes the largest seed"),
                )
            })?;
            Ok((first..=last).collect())
        }
    }
}

/// `distortions` (default: `[default]`, the profile's or "default"): built-in names
/// or distortion files; no two with one label.
fn distortions(
    list: Option<&Spanned<Vec<Spanned<String>>>>,
    default: &str,
    sensors: usize,
    src: &Source,
) -> Result<Vec<SpecDistortion>> {
    let default = Spanned::new(0..0, vec![Spanned::new(0..0, default.to_string())]);
    let mut distortions: Vec<SpecDistortion> = Vec::new();
    for entry in src.checked(list.unwrap_or(&default), "distortions", |s: &String| {
        s.clone()
    })? {
        let d = distortion(entry, sensors, src)?;
        if let Some(other) = distortions.iter().find(|o| o.label == d.label) {
            return Err(src.error_at(
                entry.span(),
                format!(
                    "distortions: '{}' and '{}' would both be called '{}' in run ids",
                    other.entry, d.entry, d.label
                ),
            ));
        }
        distortions.push(d);
    }
    Ok(distortions)
}

/// One `distortions` entry; a file must calibrate each of the `sensors`.
fn distortion(entry: &Spanned<String>, sensors: usize, src: &Source) -> Result<SpecDistortion> {
    let file_entry = match entry.get_ref().as_str() {
        builtin @ ("default" | "random" | "identity") => {
            return Ok(SpecDistortion {
                label: builtin.into(),
                entry: builtin.into(),
                spec: builtin.parse().unwrap_or(DistortionSpec::Default),
                sha256: None,
            })
        }
        file_entry => file_entry,
    };
    let file = src.beside(file_entry);
    let bytes = std::fs::read(&file).map_err(|e| {
        src.error_at(
            entry.span(),
            format!("cannot read distortion file {}: {e}", file.display()),
        )
    })?;
    let frames: Vec<String> = (0..sensors).map(magsim_msgs::mag_frame).collect();
    magsim_msgs::calibration::read_file(&file, &frames)
        .map_err(|e| src.error_at(entry.span(), e.to_string()))?;
    Ok(SpecDistortion {
        label: stem_label(&file),
        entry: file_entry.into(),
        spec: DistortionSpec::File(file),
        sha256: Some(sha256_hex(&bytes)),
    })
}

/// `noise_ut` (default: `[default]`, the profile's or 0.2): finite σ ≥ 0 µT, no
/// repeats; −0 is 0.
fn noise_levels(
    list: Option<&Spanned<Vec<Spanned<f64>>>>,
    default: f64,
    src: &Source,
) -> Result<Vec<f64>> {
    let default = Spanned::new(0..0, vec![Spanned::new(0..0, default)]);
    let noise_ut = src.checked(list.unwrap_or(&default), "noise_ut", |v: &f64| {
        OrdF64::of(*v)
    })?;
    for v in noise_ut {
        let sigma_ut = *v.get_ref();
        if !(sigma_ut.is_finite() && sigma_ut >= 0.0) {
            return Err(src.error_at(
                v.span(),
                format!("noise_ut: σ must be finite and ≥ 0 µT, got {sigma_ut}"),
            ));
        }
    }
    Ok(noise_ut.iter().map(|v| *v.get_ref() + 0.0).collect())
}

/// `duration_s` (default: the route once, `None`): positive seconds, no repeats.
fn durations(list: Option<&Spanned<Vec<Spanned<f64>>>>, src: &Source) -> Result<Vec<Option<f64>>> {
    let Some(list) = list else {
        return Ok(vec![None]);
    };
    let list = src.checked(list, "duration_s", |v: &f64| OrdF64::of(*v))?;
    for v in list {
        let d = *v.get_ref();
        if !(d.is_finite() && d > 0.0) {
            return Err(src.error_at(
                v.span(),
                format!("duration_s: must be a positive number of seconds, got {d}"),
            ));
        }
        // Refused here, with its line, rather than run by run at generation.
        if d > sim::run::MAX_RUN_S {
            return Err(src.error_at(
                v.span(),
                format!(
                    "duration_s: a run may simulate at most {} s (24 h), got {d}",
                    sim::run::MAX_RUN_S
                ),
            ));
        }
    }
    Ok(list.iter().map(|v| Some(*v.get_ref())).collect())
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
