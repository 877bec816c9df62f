//! A world suite (`worlds/suite.toml`): a fixed list of generated worlds, each
//! checked in as its file and named with the `sim::worldgen` parameters that
//! regenerate it byte for byte; and `compare` over it: every method on every world,
//! with the default and a random distortion.
//!
//! Per world: one survey → GP map (the recipe's); per distortion and seed (1 … N):
//! the recipe's calibration drive → p-cal → run, then every method on raw and p-cal
//! input, with the seed's start-pose noise. Each (world, distortion, seed) cell
//! writes its rows to `DIR/<world>-<sha256 prefix>-<map model>/<distortion>/rows.json`
//! for seed 1 and to `…/<distortion>/seed-<k>/rows.json` for seed k > 1,
//! atomically when it is complete, so a second invocation skips finished cells
//! (resume; a work dir from before seeds were counted resumes its seed-1 cells), and
//! `--shard I/N` takes the worlds with index % N == I − 1, as `magsim dataset` does. A
//! run the estimator refuses or that fails is a row with its error, never the end of
//! the suite. With several map draws ([`SuitePlan::map_draws`]) draw k > 0 maps the
//! same survey at pose-noise seed k and runs the same logs on it, keeping its map,
//! p-cals and rows in `…/map-seed-<k>/`.

use std::path::{Path, PathBuf};

use estimator::session::Method;
use serde::{Deserialize, Serialize};
use sim::field_stats::Spread;
use sim::world::World;
use sim::worldgen::{Kind, Params};

use crate::compare::{Evaluation, INPUTS};
use crate::dataset::Shard;
use crate::error::{Error, Result};
use crate::recipe::{MapSource, Recipe, Scene};
use crate::Progress;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    name: String,
    worlds: Vec<SuiteEntry>,
}

/// One world of a suite: its file (relative to the suite's folder) and how it was made.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteEntry {
    pub file: String,
    /// Why the world is in the suite.
    #[serde(default)]
    pub note: String,
    pub seed: u64,
    pub kind: Option<String>,
    pub latitude_deg: Option<f64>,
    pub anomaly_ut: Option<f64>,
    pub size_m: Option<[f64; 2]>,
    pub grain_m: Option<f64>,
}

impl SuiteEntry {
    /// The generator's parameters.
    pub fn params(&self) -> Result<Params> {
        Ok(Params {
            seed: self.seed,
            kind: self.kind.as_deref().map(str::parse::<Kind>).transpose()?,
            latitude_deg: self.latitude_deg,
            anomaly_ut: self.anomaly_ut,
            size_m: self.size_m,
            grain_m: self.grain_m,
        })
    }
}

pub struct Suite {
    pub name: String,
    pub dir: PathBuf,
    pub entries: Vec<SuiteEntry>,
}

impl Suite {
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::File {
            what: "read suite",
            path: path.into(),
            source,
        })?;
        let file: SuiteFile = toml::from_str(&text).map_err(|e| Error::Input {
            path: path.into(),
            line: e
                .span()
                .map(|s| magsim_msgs::error::line_of(&text, s.start)),
            message: e.message().to_string(),
        })?;
        if file.worlds.is_empty() {
            return Err(Error::invalid(format!(
                "{}: the suite names no world",
                path.display()
            )));
        }
        Ok(Self {
            name: file.name,
            dir: path.parent().unwrap_or(Path::new(".")).to_path_buf(),
            entries: file.worlds,
        })
    }

    pub fn path_of(&self, entry: &SuiteEntry) -> PathBuf {
        self.dir.join(&entry.file)
    }
}

/// One row: a method on one input of one (world, distortion) cell.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SuiteRow {
    pub world: String,
    pub distortion: String,
    /// The run's seed (its distortion draw, noise and start-pose noise); rows saved
    /// before seeds were counted are seed 1's.
    #[serde(default = "first_seed")]
    pub seed: u64,
    /// The map's draw: the seed of the survey's LiDAR-like pose noise it was
    /// made with (`magsim map --seed`); rows saved before draws were counted are
    /// draw 0's.
    #[serde(default)]
    pub map_seed: u64,
    pub method: String,
    pub input: String,
    pub ate_m: Option<f64>,
    pub calib_error_ut: Option<f64>,
    /// The longest stretch with a position error above 1 m, s.
    #[serde(default)]
    pub longest_over_1m_s: Option<f64>,
    /// The longest of those stretches while the estimator said `tracking`, s
    /// ([`estimator::score::Integrity`]); none for a method without states and
    /// for rows saved before states were scored.
    #[serde(default)]
    pub longest_tracking_over_1m_s: Option<f64>,
    /// θ's error on the run's own readings, µT
    /// ([`estimator::score::Score::calib_field_error_ut`]); rows saved before it
    /// was scored have none.
    #[serde(default)]
    pub calib_field_error_ut: Option<f64>,
    /// Why there is no figure: the estimator refused, a step failed.
    pub error: Option<String>,
}

fn first_seed() -> u64 {
    1
}

/// The distortions every world runs with.
pub const DISTORTIONS: [&str; 2] = ["default", "random"];
/// The `method` of a row that stands for every method of its cell: a step every
/// method needs (survey, map, run) failed, so the row counts as a failure of each.
pub const EVERY_METHOD: &str = "all";

/// What a suite comparison runs: seeds 1 … `seeds` per distortion, each on
/// `map_draws` maps of every world, runs of `duration_s`, the worlds of `shard`.
#[derive(Clone, Copy, Debug)]
pub struct SuitePlan {
    pub seeds: u64,
    /// Maps per world, from its one survey at pose-noise seeds 0 … N − 1
    /// (`magsim map --seed`): a GP map is one draw of the survey's LiDAR-like
    /// pose error, and the estimators' figures move with it (README "The
    /// suite's map is one draw"), so a bound is checked over draws, not one.
    pub map_draws: u64,
    pub duration_s: Option<f64>,
    pub shard: Option<Shard>,
    /// The survey's GP model, or the true field ([`MapSource::Truth`]: one map,
    /// no survey, no draws).
    pub map_source: MapSource,
}

/// Every method on every (shard's) world of the suite, with the distortions,
/// seeds and map draws of `plan`.
pub fn compare_suite(
    suite: &Suite,
    plan: &SuitePlan,
    dir: &Path,
    progress: Progress,
) -> Result<Vec<SuiteRow>> {
    let mut rows = Vec::new();
    for (index, entry) in suite.entries.iter().enumerate() {
        if plan.shard.is_some_and(|s| !s.takes(index)) {
            continue;
        }
        let world_path = suite.path_of(entry);
        let (world, text) = World::load(Some(&world_path))?;
        // Keyed by the file's bytes and the map model too: a changed world or
        // another model is never resumed from another's rows.
        let sha = crate::dataset::spec::sha256_hex(text.as_bytes());
        let model = plan.map_source;
        let world_dir = dir.join(format!("{}-{}-{model}", world.name, &sha[..12]));
        let mut made = Made::default();
        for map_seed in 0..plan.map_draws {
            // Draw 0 keeps the world's folder (as before draws were counted).
            let draw_dir = match map_seed {
                0 => world_dir.clone(),
                k => world_dir.join(format!("map-seed-{k}")),
            };
            let draw = Draw {
                world: &world.name,
                path: &world_path,
                map_seed,
                world_dir: &world_dir,
                dir: &draw_dir,
            };
            rows.extend(compare_draw(&draw, plan, &mut made, progress)?);
        }
    }
    Ok(rows)
}

/// One world on one map draw. The survey and every cell's logs live in draw 0's
/// folders (`world_dir`) and serve every draw: they do not depend on the map.
struct Draw<'a> {
    world: &'a str,
    path: &'a Path,
    map_seed: u64,
    world_dir: &'a Path,
    dir: &'a Path,
}

/// What this invocation has generated for a world so far (the survey, the
/// cells' logs), so a later draw reuses it instead of generating it again.
#[derive(Default)]
struct Made {
    survey: bool,
    logs: std::collections::HashSet<(String, u64)>,
}

/// Every pending cell of one world on one map draw (finished ones read back).
fn compare_draw(
    draw: &Draw,
    plan: &SuitePlan,
    made: &mut Made,
    progress: Progress,
) -> Result<Vec<SuiteRow>> {
    // Every run of the suite uses maps of this model, made at this draw's seed.
    let base = Recipe {
        map: crate::recipe::MapSettings {
            source: plan.map_source,
            pose_seed: draw.map_seed,
            ..Default::default()
        },
        ..Recipe::default()
    };
    let (name, world_dir, map_seed) = (draw.world, draw.dir, draw.map_seed);
    let label = match map_seed {
        0 => name.to_string(),
        k => format!("{name} map seed {k}"),
    };
    let mut rows = Vec::new();
    let mut pending = Vec::new();
    for d in DISTORTIONS {
        for seed in 1..=plan.seeds {
            let cell_dir = cell_dir(world_dir, d, seed);
            match std::fs::read(cell_dir.join("rows.json"))
                .ok()
                .and_then(|b| serde_json::from_slice::<Vec<SuiteRow>>(&b).ok())
            {
                Some(done) => {
                    progress(&format!(
                        "suite: {label} {d} seed {seed}: done before, skipped"
                    ));
                    rows.extend(done);
                }
                None => pending.push((d, seed, cell_dir)),
            }
        }
    }
    if pending.is_empty() {
        return Ok(rows);
    }
    let scene = Scene::load(Some(draw.path), None)?;
    progress(&format!("suite: {label}: {} …", base.map_step()));
    std::fs::create_dir_all(world_dir)
        .map_err(|e| Error::invalid(format!("cannot create {}: {e}", world_dir.display())))?;
    let survey = draw.world_dir.join("survey.mcap");
    let surveyed = match made.survey || !base.needs_survey() {
        true => Ok(()),
        false => base.survey(&scene, &survey).map(|_| made.survey = true),
    }
    .and_then(|()| base.map_survey(&scene, survey, world_dir));
    for (d, seed, cell_dir) in pending {
        let failed = |what: String| SuiteRow {
            world: name.into(),
            distortion: d.into(),
            seed,
            map_seed,
            method: EVERY_METHOD.into(),
            input: "-".into(),
            ate_m: None,
            calib_error_ut: None,
            longest_over_1m_s: None,
            longest_tracking_over_1m_s: None,
            calib_field_error_ut: None,
            error: Some(what),
        };
        let surveyed = match &surveyed {
            Ok(s) => s,
            Err(e) => {
                rows.push(failed(format!("survey/map: {e}")));
                continue;
            }
        };
        progress(&format!(
            "suite: {label} {d} seed {seed}: calibration drive and run …"
        ));
        let recipe = Recipe {
            distortion: d.parse().unwrap_or_else(|never| match never {}),
            ..base.clone()
        };
        std::fs::create_dir_all(&cell_dir)
            .map_err(|e| Error::invalid(format!("cannot create {}: {e}", cell_dir.display())))?;
        let logs_dir = self::cell_dir(draw.world_dir, d, seed);
        std::fs::create_dir_all(&logs_dir)
            .map_err(|e| Error::invalid(format!("cannot create {}: {e}", logs_dir.display())))?;
        let cell = Cell {
            world: name,
            distortion: d,
            seed,
            map_seed,
            logs_dir: &logs_dir,
            dir: &cell_dir,
        };
        let cell_rows = match run_cell(&scene, &recipe, surveyed, plan, made, &cell) {
            Ok(r) => r,
            Err(e) => vec![failed(format!("run: {e}"))],
        };
        for r in &cell_rows {
            progress(&format!("  {}", row_line(r)));
        }
        // Only complete cells are kept for a resume; a failed step is retried.
        if cell_rows.iter().all(|r| r.method != EVERY_METHOD) {
            let json = serde_json::to_string_pretty(&cell_rows).unwrap_or_default();
            magsim_msgs::atomic::write_atomic(&cell_dir.join("rows.json"), json.as_bytes())?;
        }
        rows.extend(cell_rows);
    }
    Ok(rows)
}

/// Where a (world, distortion, seed) cell keeps its files: seed 1 in the
/// distortion's folder (as before seeds were counted), seed k in `seed-<k>/` there.
fn cell_dir(world_dir: &Path, distortion: &str, seed: u64) -> PathBuf {
    match seed {
        1 => world_dir.join(distortion),
        k => world_dir.join(distortion).join(format!("seed-{k}")),
    }
}

/// One (world, distortion, seed) of the suite.
struct Cell<'a> {
    world: &'a str,
    distortion: &'a str,
    seed: u64,
    map_seed: u64,
    /// Where the cell's logs are (draw 0's folder), and its draw's p-cal and rows.
    logs_dir: &'a Path,
    dir: &'a Path,
}

fn run_cell(
    scene: &Scene,
    recipe: &Recipe,
    surveyed: &crate::recipe::Surveyed,
    plan: &SuitePlan,
    made: &mut Made,
    cell: &Cell,
) -> Result<Vec<SuiteRow>> {
    let Cell {
        world,
        distortion: d,
        seed,
        map_seed,
        logs_dir,
        dir,
    } = *cell;
    let calibration_log = logs_dir.join("calibration.mcap");
    let log = logs_dir.join("run.mcap");
    if !made.logs.contains(&(d.to_string(), seed)) {
        recipe.seed_logs(scene, seed, plan.duration_s, (logs_dir, ""))?;
        made.logs.insert((d.to_string(), seed));
    }
    let (_, pcal, _) = recipe.seed_pcal(&calibration_log, &surveyed.map, seed, (dir, ""))?;
    let input = estimator::log::read_robot_input(&log)?;
    let truth = estimator::log::read_truth(&log)?;
    let evaluation = Evaluation::new(&input, &log, &truth, &surveyed.map, &pcal, seed)?;
    let mut rows = Vec::new();
    for method in Method::ALL {
        for input in INPUTS {
            let row = match evaluation.run(method, input) {
                Ok((r, _)) => SuiteRow {
                    world: world.into(),
                    distortion: d.into(),
                    seed,
                    map_seed,
                    method: r.method,
                    input: r.input,
                    ate_m: Some(r.ate_m),
                    calib_error_ut: r.calib_error_ut,
                    longest_over_1m_s: Some(r.longest_over_1m_s),
                    longest_tracking_over_1m_s: r.longest_tracking_over_1m_s,
                    calib_field_error_ut: r.calib_field_error_ut,
                    error: None,
                },
                Err(e) => SuiteRow {
                    world: world.into(),
                    distortion: d.into(),
                    seed,
                    map_seed,
                    method: method.name().into(),
                    input: input.into(),
                    ate_m: None,
                    calib_error_ut: None,
                    longest_over_1m_s: None,
                    longest_tracking_over_1m_s: None,
                    calib_field_error_ut: None,
                    error: Some(e.to_string()),
                },
            };
            rows.push(row);
        }
    }
    Ok(rows)
}

fn row_line(r: &SuiteRow) -> String {
    let cell = match r.map_seed {
        0 => format!("{} {} seed {}", r.world, r.distortion, r.seed),
        k => format!("{} map seed {k} {} seed {}", r.world, r.distortion, r.seed),
    };
    match &r.error {
        Some(e) => format!("{cell} {} {}: error: {e}", r.method, r.input),
        None => format!(
            "{cell} {} {}: ATE {:.3} m, e_θ {}, e_B {}, longest > 1 m {:.1} s",
            r.method,
            r.input,
            r.ate_m.unwrap_or(f64::NAN),
            r.calib_error_ut
                .map_or("—".into(), |v| format!("{v:.2} µT")),
            r.calib_field_error_ut
                .map_or("—".into(), |v| format!("{v:.2} µT")),
            r.longest_over_1m_s.unwrap_or(f64::NAN)
        ),
    }
}

/// A run whose error stays above 1 m for longer than this counts as having
/// stayed lost, s (the robustness issue's criterion).
pub const STAYED_LOST_S: f64 = 5.0;

/// The per-row table and a summary per method and input: median and worst ATE,
/// e_θ and θ's error on the run's readings (e_B) over the cells that ran, how
/// many failed, and how many stayed lost (error above 1 m for more than
/// [`STAYED_LOST_S`]). Rows of several map draws get a map-seed column and a
/// second summary per draw, so a bound can be read on each draw as well as
/// over all of them.
pub fn tables(rows: &[SuiteRow]) -> String {
    let draws: std::collections::BTreeSet<u64> = rows.iter().map(|r| r.map_seed).collect();
    let several = draws.len() > 1;
    let f = figure;
    let (draw_head, draw_rule) = if several {
        ("| map seed ", "| --- ")
    } else {
        ("", "")
    };
    let mut out = format!(
        "| world | distortion | seed {draw_head}| method | input | ATE | e_θ | e_B | longest > 1 m | error |\n\
         | --- | --- | --- {draw_rule}| --- | --- | --- | --- | --- | --- | --- |\n"
    );
    for r in rows {
        let draw = if several {
            format!(" {} |", r.map_seed)
        } else {
            String::new()
        };
        out += &format!(
            "| {} | {} | {} |{draw} {} | {} | {} | {} | {} | {} | {} |\n",
            r.world,
            r.distortion,
            r.seed,
            r.method,
            r.input,
            f(r.ate_m, "m"),
            f(r.calib_error_ut, "µT"),
            f(r.calib_field_error_ut, "µT"),
            r.longest_over_1m_s
                .map_or("—".to_string(), |v| format!("{v:.1} s")),
            r.error.as_deref().unwrap_or("")
        );
    }
    let head = "| cells | failed | median ATE | worst ATE | median e_θ | worst e_θ | median e_B \
                | worst e_B | runs > 1 m for > 5 s | of them saying tracking |\n";
    let rule = "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    out += &format!("\n| method | input {head}| --- | --- {rule}");
    for method in Method::ALL {
        for input in INPUTS {
            let line = summary_line(rows, method.name(), input, None);
            out += &format!("| {} | {input} {line}", method.name());
        }
    }
    if several {
        out += &format!("\n| method | input | map seed {head}| --- | --- | --- {rule}");
        for method in Method::ALL {
            for input in INPUTS {
                for &draw in &draws {
                    let line = summary_line(rows, method.name(), input, Some(draw));
                    out += &format!("| {} | {input} | {draw} {line}", method.name());
                }
            }
        }
    }
    out
}

/// A figure to three decimals with its unit, or "—" for none.
fn figure(v: Option<f64>, unit: &str) -> String {
    v.map_or("—".to_string(), |v| format!("{v:.3} {unit}"))
}

/// The summary's cells for one method and input (on one map draw, or all):
/// `| cells | failed | … | runs > 1 m for > 5 s | of them saying tracking |` and
/// a newline: the last, runs that stayed beyond 1 m for more than
/// [`STAYED_LOST_S`] while the estimator said `tracking` (lost unnoticed; "—"
/// for a method that reports no state).
fn summary_line(rows: &[SuiteRow], method: &str, input: &str, draw: Option<u64>) -> String {
    let f = figure;
    let mine: Vec<&SuiteRow> = rows
        .iter()
        .filter(|r| (r.method == method && r.input == input) || r.method == EVERY_METHOD)
        .filter(|r| draw.is_none_or(|d| r.map_seed == d))
        .collect();
    let ate: Vec<f64> = mine.iter().filter_map(|r| r.ate_m).collect();
    let eth: Vec<f64> = mine.iter().filter_map(|r| r.calib_error_ut).collect();
    let e_b: Vec<f64> = mine.iter().filter_map(|r| r.calib_field_error_ut).collect();
    let (ate, eth, e_b) = (Spread::of(&ate), Spread::of(&eth), Spread::of(&e_b));
    let stayed_lost = mine
        .iter()
        .filter(|r| r.longest_over_1m_s.is_some_and(|s| s > STAYED_LOST_S))
        .count();
    let unnoticed = match mine.iter().any(|r| r.longest_tracking_over_1m_s.is_some()) {
        true => mine
            .iter()
            .filter(|r| {
                r.longest_tracking_over_1m_s
                    .is_some_and(|s| s > STAYED_LOST_S)
            })
            .count()
            .to_string(),
        false => "—".into(),
    };
    format!(
        "| {} | {} | {} | {} | {} | {} | {} | {} | {stayed_lost} | {unnoticed} |\n",
        mine.len(),
        mine.iter().filter(|r| r.error.is_some()).count(),
        f(ate.map(|s| s.median), "m"),
        f(ate.map(|s| s.max), "m"),
        f(eth.map(|s| s.median), "µT"),
        f(eth.map(|s| s.max), "µT"),
        f(e_b.map(|s| s.median), "µT"),
        f(e_b.map(|s| s.max), "µT"),
    )
}
