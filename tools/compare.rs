//! `magsim compare`: every method on raw and pre-calibrated readings, over seeds,
//! in the layout of the paper's Table I (ATE raw / p-cal), Table II (calibration
//! error of the methods that calibrate) and time per frame, the paper's warehouse
//! figures beside ours.
//!
//! Per compare: one survey (route `survey`, seed 11, calibrated sensors) and its GP
//! map. Per seed s: a calibration drive (120 s, seed 1000 + s) pre-calibrated by
//! batch least squares on LiDAR-like poses, and the run itself (seed s); all with the
//! default distortion set, as one robot would have. Rows (`--json`, `--csv`):
//! `method`, `input` (`raw` or `pcal`), `seed`, `ate_m`, `calib_error_ut` (null for
//! PF), `frame_ms_mean`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::Vector3;
use serde::Serialize;

use crate::args::CompareArgs;

#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub method: String,
    pub input: String,
    pub seed: u64,
    pub ate_m: f64,
    pub calib_error_ut: Option<f64>,
    pub frame_ms_mean: f64,
}

pub const METHODS: [&str; 3] = ["roslac", "pf", "rbpf"];
/// The paper's warehouse figures (Tables I and II): ATE raw, ATE p-cal, e_θ.
const PAPER: [(&str, f64, f64, Option<f64>); 3] = [
    ("roslac", 0.087, 0.065, Some(1.017)),
    ("pf", 0.453, 0.150, None),
    ("rbpf", 0.342, 0.489, Some(4.138)),
];

pub fn run(args: CompareArgs) -> Result<()> {
    anyhow::ensure!(
        args.seeds >= 1 && args.seeds <= 1000,
        "--seeds must be between 1 and 1000, got {}",
        args.seeds
    );
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d}"
        );
    }
    for out in [&args.json, &args.csv].into_iter().flatten() {
        crate::generate::check_output(out)?;
    }
    let (world, world_text) = crate::generate::load_world(args.world.as_deref())?;
    let survey_route = world.survey_route()?.name.clone();
    let robot = sim::robot::Robot::scout_mini();
    let temporary = args.work_dir.is_none();
    let dir = args.work_dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("magsim-compare-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let result = compare(&args, &world, &world_text, &robot, &survey_route, &dir);
    if temporary {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let rows = result?;
    print_tables(&rows, &world.name);
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.csv {
        let mut text = String::from("method,input,seed,ate_m,calib_error_ut,frame_ms_mean\n");
        for r in &rows {
            text += &format!(
                "{},{},{},{},{},{}\n",
                r.method,
                r.input,
                r.seed,
                r.ate_m,
                r.calib_error_ut.map(|v| v.to_string()).unwrap_or_default(),
                r.frame_ms_mean
            );
        }
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

pub fn generate(
    world: &sim::world::World,
    text: &str,
    robot: &sim::robot::Robot,
    config: sim::run::RunConfig,
    out: &Path,
) -> Result<()> {
    sim::run::generate(world, text, robot, &config, out, &mut |_, _| {})?;
    Ok(())
}

fn compare(
    args: &CompareArgs,
    world: &sim::world::World,
    text: &str,
    robot: &sim::robot::Robot,
    survey_route: &str,
    dir: &Path,
) -> Result<Vec<Row>> {
    let survey = dir.join("survey.mcap");
    eprintln!("compare: survey …");
    generate(
        world,
        text,
        robot,
        sim::run::RunConfig {
            route: Some(survey_route.into()),
            seed: 11,
            distortion: sim::sensors::DistortionSpec::Identity,
            ..Default::default()
        },
        &survey,
    )?;
    let (map, _) = estimator::gp::map_from_survey(&survey, 0.1, &[0.1, 0.2, 0.3], 0)?;
    let map_path = dir.join("map.mcap");
    map.write(&map_path, BTreeMap::new())?;
    let mut rows = Vec::new();
    for seed in 1..=args.seeds {
        eprintln!("compare: seed {seed}: calibration drive and run …");
        let calib_log = dir.join(format!("calib_{seed}.mcap"));
        generate(
            world,
            text,
            robot,
            sim::run::RunConfig {
                seed: 1000 + seed,
                duration_s: Some(120.0),
                ..Default::default()
            },
            &calib_log,
        )?;
        let (pcal, _) = estimator::calib::precalibrate(&calib_log, &map, seed)?;
        let pcal_path = dir.join(format!("pcal_{seed}.toml"));
        crate::calibrate::write(&pcal_path, &pcal)?;
        let log = dir.join(format!("run_{seed}.mcap"));
        generate(
            world,
            text,
            robot,
            sim::run::RunConfig {
                seed,
                duration_s: args.duration,
                ..Default::default()
            },
            &log,
        )?;
        let truth = estimator::log::read_truth(&log)?;
        for method in METHODS {
            for input in ["raw", "pcal"] {
                let (row, _) = evaluate(&log, &map_path, &pcal_path, method, input, seed, &truth)?;
                rows.push(row);
            }
        }
    }
    Ok(rows)
}

/// One method on one input (`raw` or `pcal`) of a run: its table row and outcome.
pub fn evaluate(
    log: &Path,
    map_path: &Path,
    pcal_path: &Path,
    method: &str,
    input: &str,
    seed: u64,
    truth: &estimator::log::Truth,
) -> Result<(Row, crate::estimate::Outcome)> {
    let outcome = crate::estimate::estimate(
        log,
        map_path,
        method,
        (input == "pcal").then_some(pcal_path),
        seed,
        Default::default(),
    )?;
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = outcome
        .run
        .t_ns
        .iter()
        .zip(&outcome.run.estimates)
        .filter_map(|(t, e)| {
            truth.poses.get(t).map(|g| {
                (
                    Vector3::new(e.pose.x, e.pose.y, outcome.z0),
                    g.translation.vector,
                )
            })
        })
        .collect();
    let (ate, _, _) = estimator::score::ate(&pairs);
    let calib_error_ut = (method != "pf")
        .then(|| {
            let last = outcome.run.estimates.last()?;
            let est: Vec<([f64; 9], [f64; 3])> = last
                .calibration
                .iter()
                .map(|c| {
                    (
                        std::array::from_fn(|k| c.c[(k / 3, k % 3)]),
                        [c.b_ut.x, c.b_ut.y, c.b_ut.z],
                    )
                })
                .collect();
            estimator::score::calibration_errors(&est, &truth.calibration)
                .map(|(t, _, _)| t.iter().sum::<f64>() / t.len() as f64)
        })
        .flatten();
    let (frame_ms_mean, _) = estimator::score::mean_p99(&outcome.run.frame_ms);
    eprintln!(
        "  {method:6} {input:4}: ATE {ate:.3} m, e_θ {}, {frame_ms_mean:.3} ms per frame",
        calib_error_ut
            .map(|v| format!("{v:.3} µT"))
            .unwrap_or_else(|| "—".into())
    );
    Ok((
        Row {
            method: method.into(),
            input: input.into(),
            seed,
            ate_m: ate,
            calib_error_ut,
            frame_ms_mean,
        },
        outcome,
    ))
}

fn mean(rows: &[Row], method: &str, input: &str, f: impl Fn(&Row) -> Option<f64>) -> Option<f64> {
    let v: Vec<f64> = rows
        .iter()
        .filter(|r| r.method == method && r.input == input)
        .filter_map(f)
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The tables, for runs on `world` (the paper's columns are its warehouse's).
pub fn print_tables(rows: &[Row], world: &str) {
    let seeds = rows
        .iter()
        .map(|r| r.seed)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    let fmt = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "—".into());
    println!("Table I: localization ATE (m) on {world}, mean over {seeds} seed(s); the paper's on its warehouse");
    println!("| method | raw | p-cal | paper raw | paper p-cal |");
    println!("| --- | --- | --- | --- | --- |");
    for (m, pr, pp, _) in PAPER {
        println!(
            "| {m} | {} | {} | {pr:.3} | {pp:.3} |",
            fmt(mean(rows, m, "raw", |r| Some(r.ate_m))),
            fmt(mean(rows, m, "pcal", |r| Some(r.ate_m)))
        );
    }
    println!();
    println!("Table II: calibration error e_θ (µT), raw input");
    println!("| method | ours | paper |");
    println!("| --- | --- | --- |");
    for (m, _, _, pe) in PAPER.iter().filter(|p| p.3.is_some()) {
        println!(
            "| {m} | {} | {} |",
            fmt(mean(rows, m, "raw", |r| r.calib_error_ut)),
            fmt(*pe)
        );
    }
    println!();
    let base = mean(rows, "roslac", "raw", |r| Some(r.frame_ms_mean)).unwrap_or(f64::NAN);
    println!(
        "Time per frame (ms, one run each, {} rayon threads for the particle filters)",
        rayon::current_num_threads()
    );
    println!("| method | raw | ratio to RoSLAC | paper |");
    println!("| --- | --- | --- | --- |");
    for (m, paper) in [("roslac", "7.5"), ("pf", "—"), ("rbpf", "≥ 15")] {
        let t = mean(rows, m, "raw", |r| Some(r.frame_ms_mean));
        println!(
            "| {m} | {} | {} | {paper} |",
            fmt(t),
            t.map(|t| format!("{:.1}×", t / base))
                .unwrap_or_else(|| "—".into())
        );
    }
}
