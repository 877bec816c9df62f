//! A dataset spec (TOML) validated into worlds, routes, seeds, distortions, noise
//! levels and durations, and expanded into the run list.

use std::collections::BTreeSet;
use std::ops::Range;
use std::path::Path;

use serde::Deserialize;
use sha2::{Digest, Sha256};
use toml::Spanned;

use sim::sensors::DistortionSpec;

use crate::error::{Error, Result};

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
}

impl Run<'_> {
    pub fn file(&self) -> String {
        format!("{}.mcap", self.id)
    }

    /// The settings `magsim generate` would build from the same options.
    pub fn config(&self) -> sim::run::RunConfig {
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
fn spec_error(path: &Path, text: &str, span: Option<Range<usize>>, message: &str) -> Error {
    Error::Input {
        path: path.into(),
        line: span.map(|span| {
            text.as_bytes()[..span.start.min(text.len())]
                .iter()
                .filter(|&&c| c == b'\n')
                .count()
                + 1
        }),
        message: message.into(),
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

impl Spec {
    pub fn from_file(path: &Path, sensors: usize) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(Error::file("read spec", path))?;
        let text =
            String::from_utf8(bytes).map_err(|_| spec_error(path, "", None, "not UTF-8 text"))?;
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
            err: &dyn Fn(Range<usize>, String) -> Error,
        ) -> Result<&'a [Spanned<T>]> {
            if !(!list.get_ref().is_empty()) {
                return Err(err(list.span(), format!("{what}: empty list")));
            }
            if let Some(dup) = first_duplicate(list.get_ref(), |v| key(v.get_ref())) {
                return Err(err(
                    dup.span(),
                    format!("{what}: '{}' appears twice", key(dup.get_ref())),
                ));
            }
            Ok(list.get_ref())
        }

        let name = parsed.name.get_ref().trim().to_string();
        if !(!name.is_empty()) {
            return Err(err(parsed.name.span(), "name: empty".into()));
        }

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
                return Err(err(
                    entry.span(),
                    format!(
                        "worlds: '{}' and '{}' would both be called '{}' in run ids",
                        other.file.as_deref().unwrap_or("warehouse"),
                        entry.get_ref(),
                        world.label
                    ),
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
                if !(!list.is_empty()) {
                    return Err(err(parsed.seeds.span(), "seeds: empty list".into()));
                }
                if let Some(dup) = first_duplicate(list, |&s| s) {
                    return Err(err(
                        parsed.seeds.span(),
                        format!("seeds: {dup} appears twice"),
                    ));
                }
                list.clone()
            }
            Seeds::Range(SeedRange { first, count }) => {
                let span = parsed.seeds.span();
                if !(*count >= 1) {
                    return Err(err(span, "seeds: count must be at least 1".into()));
                }
                if !(*count as u128 <= MAX_RUNS as u128) {
                    return Err(err(
                        span.clone(),
                        format!("seeds: count {count} is more than {MAX_RUNS} runs"),
                    ));
                }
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
                    let frames: Vec<String> = (0..sensors).map(magsim_msgs::mag_frame).collect();
                    magsim_msgs::calibration::read_file(&file, &frames)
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
                return Err(err(
                    entry.span(),
                    format!(
                        "distortions: '{}' and '{}' would both be called '{}' in run ids",
                        other.entry, d.entry, d.label
                    ),
                ));
            }
            distortions.push(d);
        }

        let default_noise = Spanned::new(0..0, vec![Spanned::new(0..0, 0.2)]);
        let noise_list = parsed.noise_ut.as_ref().unwrap_or(&default_noise);
        let noise_ut = checked(noise_list, "noise_ut", |v: &f64| OrdF64::of(*v), &err)?;
        for v in noise_ut {
            if !(v.get_ref().is_finite() && *v.get_ref() >= 0.0) {
                return Err(err(
                    v.span(),
                    format!("noise_ut: σ must be finite and ≥ 0 µT, got {}", v.get_ref()),
                ));
            }
        }
        let durations_s = match &parsed.duration_s {
            None => vec![None],
            Some(list) => {
                let list = checked(list, "duration_s", |v: &f64| OrdF64::of(*v), &err)?;
                for v in list {
                    if !(v.get_ref().is_finite() && *v.get_ref() > 0.0) {
                        return Err(err(
                            v.span(),
                            format!(
                                "duration_s: must be a positive number of seconds, got {}",
                                v.get_ref()
                            ),
                        ));
                    }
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
        if count.is_none() {
            return Err(spec_error(
                path,
                &text,
                None,
                &format!("more than {MAX_RUNS} runs; is a list or count mistyped?"),
            ));
        }
        let runs = spec.runs();
        if let Some(dup) = first_duplicate(&runs, |r| r.id.clone()) {
            return Err(spec_error(
                path,
                &text,
                None,
                &format!("two runs would be called '{}'", dup.id),
            ));
        }
        Ok(spec)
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
