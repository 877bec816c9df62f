//! Every method on raw and pre-calibrated readings, over seeds, in the layout of the
//! paper's Table I (ATE raw / p-cal), Table II (calibration error of the methods
//! that calibrate) and time per frame, the paper's warehouse figures beside ours.
//!
//! One survey and its map per comparison; per seed, the recipe's calibration drive,
//! p-cal and run ([`crate::recipe`]). Rows: `method`, `input` (`raw` or `pcal`),
//! `seed`, `ate_m`, `calib_error_ut` (null for a method that does not estimate θ),
//! `frame_ms_mean`, `longest_over_1m_s`, `calib_field_error_ut` (what θ's error does
//! to the run's readings, [`estimator::score::Score::calib_field_error_ut`]).

use std::path::Path;

use estimator::log::{RobotInput, Truth};
use estimator::map::GridMap;
use estimator::session::{estimate, Method, Outcome, SessionConfig};
use magsim_msgs::Calibration;
use serde::Serialize;

use crate::error::Result;
use crate::recipe::{Recipe, Scene};

#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub method: String,
    pub input: String,
    pub seed: u64,
    pub ate_m: f64,
    pub calib_error_ut: Option<f64>,
    pub frame_ms_mean: f64,
    /// The longest stretch with a position error above 1 m, s.
    pub longest_over_1m_s: f64,
    /// The longest stretch beyond 1 m while the estimator said `tracking`, s
    /// (null for a method that reports no state).
    pub longest_tracking_over_1m_s: Option<f64>,
    /// θ's error on the run's own readings, µT (null where e_θ is).
    pub calib_field_error_ut: Option<f64>,
}

/// The two inputs every method runs on.
pub const INPUTS: [&str; 2] = ["raw", "pcal"];

/// The paper's warehouse figures (Tables I and II): method, ATE raw, ATE p-cal, e_θ,
/// time per frame (ms, as printed).
const PAPER: [(Method, f64, f64, Option<f64>, &str); 3] = [
    (Method::Roslac, 0.087, 0.065, Some(1.017), "7.5"),
    (Method::Pf, 0.453, 0.150, None, "—"),
    (Method::Rbpf, 0.342, 0.489, Some(4.138), "≥ 15"),
];

/// A run as every method sees it: its input, first pose, truth and p-cal.
pub struct Evaluation<'a> {
    pub input: &'a RobotInput,
    pub first_pose: nalgebra::Isometry3<f64>,
    pub truth: &'a Truth,
    pub map: &'a GridMap,
    /// The p-cal by frame id, in the input's sensor order.
    pub pcal: Vec<Calibration>,
    pub seed: u64,
}

impl<'a> Evaluation<'a> {
    /// Read a run log's input and start pose; `pcal` is matched to its sensors by
    /// frame id.
    pub fn new(
        input: &'a RobotInput,
        log: &Path,
        truth: &'a Truth,
        map: &'a GridMap,
        pcal: &[(String, Calibration)],
        seed: u64,
    ) -> Result<Self> {
        let (_, first_pose) = estimator::log::read_first_pose(log)?;
        let pcal = input
            .frame_ids()
            .iter()
            .map(|f| {
                pcal.iter()
                    .find(|(g, _)| g == f)
                    .map(|(_, c)| *c)
                    .ok_or_else(|| crate::Error::invalid(format!("the p-cal has no sensor {f}")))
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            input,
            first_pose,
            truth,
            map,
            pcal,
            seed,
        })
    }

    /// One method on one input (`raw` or `pcal`): its table row and outcome.
    pub fn run(&self, method: Method, input: &str) -> Result<(Row, Outcome)> {
        let config = SessionConfig {
            method,
            seed: self.seed,
            precalibration: (input == "pcal").then(|| self.pcal.clone()),
            ..Default::default()
        };
        let outcome = estimate(
            self.input.clone(),
            self.map.clone(),
            &self.first_pose,
            &config,
        )?;
        let score = estimator::score::score(
            self.truth,
            &estimator::score::EstimateTrack::from_outcome(&outcome),
        )?;
        let row = Row {
            method: method.name().into(),
            input: input.into(),
            seed: self.seed,
            ate_m: score.ate_m,
            calib_error_ut: score.calib_error_ut,
            frame_ms_mean: score.frame_ms_mean,
            longest_over_1m_s: score.longest_over_1m_s,
            longest_tracking_over_1m_s: score
                .integrity
                .as_ref()
                .map(|i| i.longest_tracking_over_1m_s),
            calib_field_error_ut: score.calib_field_error_ut,
        };
        Ok((row, outcome))
    }
}

use crate::Progress;

/// Every method on both inputs of `seeds` runs (seeds 1 … N), files in `dir`.
pub fn compare(
    scene: &Scene,
    recipe: &Recipe,
    seeds: u64,
    duration_s: Option<f64>,
    dir: &Path,
    progress: Progress,
) -> Result<Vec<Row>> {
    progress(&format!("compare: {} …", recipe.map_step()));
    let surveyed = recipe.survey_and_map(scene, dir)?;
    let mut rows = Vec::new();
    for seed in 1..=seeds {
        progress(&format!(
            "compare: seed {seed}: calibration drive and run …"
        ));
        let files = recipe.seed_run(
            scene,
            &surveyed,
            seed,
            duration_s,
            (dir, &format!("_{seed}")),
        )?;
        let input = estimator::log::read_robot_input(&files.log)?;
        let truth = estimator::log::read_truth(&files.log)?;
        let evaluation =
            Evaluation::new(&input, &files.log, &truth, &surveyed.map, &files.pcal, seed)?;
        for method in Method::ALL {
            for input in INPUTS {
                let (row, _) = evaluation.run(method, input)?;
                progress(&row_line(&row));
                rows.push(row);
            }
        }
    }
    Ok(rows)
}

/// "  roslac raw : ATE 0.031 m, e_θ 0.898 µT (e_B 0.212 µT), 0.078 ms per frame".
pub fn row_line(r: &Row) -> String {
    let e_b = r
        .calib_field_error_ut
        .map(|v| format!(" (e_B {v:.3} µT)"))
        .unwrap_or_default();
    format!(
        "  {:6} {:4}: ATE {:.3} m, e_θ {}{e_b}, {:.3} ms per frame",
        r.method,
        r.input,
        r.ate_m,
        r.calib_error_ut
            .map(|v| format!("{v:.3} µT"))
            .unwrap_or_else(|| "—".into()),
        r.frame_ms_mean
    )
}

/// Mean of `f` over the rows of `method` on `input` (None if there are none).
pub fn mean(
    rows: &[Row],
    method: Method,
    input: &str,
    f: impl Fn(&Row) -> Option<f64>,
) -> Option<f64> {
    let v: Vec<f64> = rows
        .iter()
        .filter(|r| r.method == method.name() && r.input == input)
        .filter_map(f)
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The tables, for runs on `world` (the paper's columns are its warehouse's).
pub fn tables(rows: &[Row], world: &str, threads: usize) -> String {
    use std::fmt::Write;
    let seeds = rows
        .iter()
        .map(|r| r.seed)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let fmt = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "—".into());
    let mut t = String::new();
    let _ = writeln!(t, "Table I: localization ATE (m) on {world}, mean over {seeds} seed(s); the paper's on its warehouse");
    let _ = writeln!(t, "| method | raw | p-cal | paper raw | paper p-cal |");
    let _ = writeln!(t, "| --- | --- | --- | --- | --- |");
    for (m, pr, pp, _, _) in PAPER {
        let _ = writeln!(
            t,
            "| {m} | {} | {} | {pr:.3} | {pp:.3} |",
            fmt(mean(rows, m, "raw", |r| Some(r.ate_m))),
            fmt(mean(rows, m, "pcal", |r| Some(r.ate_m)))
        );
    }
    let _ = writeln!(t);
    let _ = writeln!(
        t,
        "Table II: calibration error e_θ (µT), raw input; and e_B, θ's error on the run's own readings (µT)"
    );
    let _ = writeln!(t, "| method | ours | paper | e_B |");
    let _ = writeln!(t, "| --- | --- | --- | --- |");
    for (m, _, _, pe, _) in PAPER.iter().filter(|p| p.0.estimates_calibration()) {
        let _ = writeln!(
            t,
            "| {m} | {} | {} | {} |",
            fmt(mean(rows, *m, "raw", |r| r.calib_error_ut)),
            fmt(*pe),
            fmt(mean(rows, *m, "raw", |r| r.calib_field_error_ut))
        );
    }
    let _ = writeln!(t);
    let base = mean(rows, Method::Roslac, "raw", |r| Some(r.frame_ms_mean)).unwrap_or(f64::NAN);
    let _ = writeln!(
        t,
        "Time per frame (ms, one run each, {threads} rayon threads for the particle filters)"
    );
    let _ = writeln!(t, "| method | raw | ratio to RoSLAC | paper |");
    let _ = writeln!(t, "| --- | --- | --- | --- |");
    for (m, _, _, _, paper) in PAPER {
        let time = mean(rows, m, "raw", |r| Some(r.frame_ms_mean));
        let ratio = time
            .map(|x| format!("{:.1}×", x / base))
            .unwrap_or_else(|| "—".into());
        let _ = writeln!(t, "| {m} | {} | {ratio} | {paper} |", fmt(time));
    }
    t
}

/// The rows as pretty JSON.
pub fn rows_json(rows: &[Row]) -> String {
    serde_json::to_string_pretty(rows).expect("rows serialize") + "\n"
}

/// The rows as CSV (`calib_error_ut` and `calib_field_error_ut` empty where null).
pub fn rows_csv(rows: &[Row]) -> String {
    let mut text =
        String::from("method,input,seed,ate_m,calib_error_ut,frame_ms_mean,calib_field_error_ut\n");
    let opt = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    for r in rows {
        text += &format!(
            "{},{},{},{},{},{},{}\n",
            r.method,
            r.input,
            r.seed,
            r.ate_m,
            opt(r.calib_error_ut),
            r.frame_ms_mean,
            opt(r.calib_field_error_ut)
        );
    }
    text
}
