//! Closed loop on the warehouse: the recipe's survey → GP map → run with raw,
//! distorted sensors → RoSLAC → score against the ground truth, through the
//! libraries (lab, estimator::session, estimator::score), with bounds near what each
//! scenario measures. Through the program (its command surface): magsim's ATE equals
//! evo's from `score --tum-dir`, bad input to the estimator (cut logs, corrupt
//! chunks, NaN and missing readings; a map that does not cover the route is a warning), and
//! compare's tables and rows. Also the GP map's error against the true field on a
//! run's sensor positions.

#[path = "../common/mod.rs"]
mod common;

mod arrays;
mod compare;
mod input;
mod rates;
mod wrong_start;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use estimator::score::{score, EstimateTrack};
use estimator::session::{estimate_files, Method, SessionConfig};
use sim::run::RunConfig;

/// The recipe's survey and its GP map (lab::recipe), built once for all tests of
/// this file.
fn surveyed() -> &'static (tempfile::TempDir, lab::recipe::Surveyed) {
    static MAP: OnceLock<(tempfile::TempDir, lab::recipe::Surveyed)> = OnceLock::new();
    MAP.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let surveyed = lab::recipe::Recipe::default()
            .survey_and_map(&lab::recipe::Scene::warehouse(), dir.path())
            .expect("survey and map");
        (dir, surveyed)
    })
}

fn gp_map() -> (&'static tempfile::TempDir, &'static PathBuf) {
    let (dir, surveyed) = surveyed();
    (dir, &surveyed.map_path)
}

fn magsim(args: &[&str]) -> Result<String, String> {
    let out = Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!stderr.contains("panicked"), "no panic: {stderr}");
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).to_string() + &stderr)
    } else {
        Err(stderr)
    }
}

/// `magsim estimate --log LOG --map MAP --out OUT [EXTRA...]`.
fn estimate(log: &Path, map: &Path, out: &Path, extra: &[&str]) -> Result<String, String> {
    let mut args = vec![
        "estimate",
        "--log",
        log.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    magsim(&args)
}

/// Generate a warehouse run, run RoSLAC over it from identity (the library's
/// session, as `magsim estimate` runs it) and score it.
fn closed_loop(name: &str, config: RunConfig) -> estimator::score::Score {
    let (dir, map) = gp_map();
    let (log, _) = common::generate(dir.path(), &format!("{name}.mcap"), &config);
    let outcome = estimate_files(&log, map, None, SessionConfig::default()).expect("estimate runs");
    let truth = estimator::log::read_truth(&log).unwrap();
    let s = score(&truth, &EstimateTrack::from_outcome(&outcome)).unwrap();
    eprintln!(
        "{name}: ATE {:.4} m (aligned {:.4}), e_θ {:.3} µT, per sensor {:?}, {:.3} ms per frame (p99 {:.3}), {} frames",
        s.ate_m,
        s.ate_aligned_m,
        s.calib_error_ut.unwrap(),
        s.calib_error_ut_per_sensor.as_ref().unwrap(),
        s.frame_ms_mean,
        s.frame_ms_p99,
        s.frames
    );
    s
}

/// Measured on these scenarios (the aisles once, from identity) on the first
/// stage's `se-fixed` maps: default distortions seed 21, random distortions seed
/// 22, and `compare --duration 40` seed 1. Each bound is 1.5× its measurement: the
/// seed-to-seed spread of `compare --seeds 3` on the warehouse is about ±15 %, so
/// only a regression of half again fails. The bounds were kept when the default
/// map became `curl-free`, which gives seed 21 0.0301 m / 1.090 µT and seed 22
/// 0.0370 m / 1.350 µT (within them; the e_θ cost of that map is in the README),
/// and when RoSLAC's calibration prior became physical with its heading gauge
/// held, which gives 0.0268 m / 1.088 µT and 0.0278 m / 1.310 µT.
const DEFAULT_ATE_M: f64 = 0.030;
const DEFAULT_E_THETA_UT: f64 = 0.92;
const RANDOM_ATE_M: f64 = 0.035;
const RANDOM_E_THETA_UT: f64 = 1.13;
const COMPARE_ROSLAC_M: f64 = 0.043;

#[test]
fn roslac_localizes_and_calibrates_from_identity_on_the_default_distortions() {
    let s = closed_loop(
        "default",
        RunConfig {
            seed: 21,
            ..Default::default()
        },
    );
    assert!(s.ate_m <= 1.5 * DEFAULT_ATE_M, "ATE {}", s.ate_m);
    let e_theta = s.calib_error_ut.unwrap();
    assert!(e_theta <= 1.5 * DEFAULT_E_THETA_UT, "e_θ {e_theta}");
    assert_eq!(s.skipped, 0);
}

#[test]
fn roslac_converges_from_identity_on_random_distortions() {
    let s = closed_loop(
        "random",
        RunConfig {
            seed: 22,
            distortion: sim::sensors::DistortionSpec::Random,
            ..Default::default()
        },
    );
    assert!(s.ate_m <= 1.5 * RANDOM_ATE_M, "ATE {}", s.ate_m);
    let e_theta = s.calib_error_ut.unwrap();
    assert!(e_theta <= 1.5 * RANDOM_E_THETA_UT, "e_θ {e_theta}");
}

/// e_B, which `score` takes from the readings' moments, is the RMS of
/// ‖θ_e(B_raw) − θ_g(B_raw)‖ over the log's readings taken one by one (20 s of
/// random distortions, RoSLAC from identity).
#[test]
fn the_field_error_is_the_calibrations_error_on_each_reading() {
    let (dir, map) = gp_map();
    let config = RunConfig {
        seed: 23,
        duration_s: Some(20.0),
        distortion: sim::sensors::DistortionSpec::Random,
        ..Default::default()
    };
    let (log, _) = common::generate(dir.path(), "field_error.mcap", &config);
    let outcome = estimate_files(&log, map, None, SessionConfig::default()).expect("estimate runs");
    let truth = estimator::log::read_truth(&log).unwrap();
    let track = EstimateTrack::from_outcome(&outcome);
    let s = score(&truth, &track).unwrap();
    let scored = s.calib_field_error_ut_per_sensor.expect("e_B is scored");
    let input = estimator::log::read_robot_input(&log).unwrap();
    let true_theta = truth.calibration();
    let estimated = track.calibration.unwrap();
    let frames = input.frame_ids();
    for (k, (frame, theta)) in estimated.iter().enumerate() {
        let i = frames.iter().position(|f| f == frame).unwrap();
        let g = true_theta[frame];
        let errors: Vec<f64> = input
            .frames
            .iter()
            .filter_map(|f| f.readings_ut[i])
            .map(|raw| (theta.apply(&raw) - g.apply(&raw)).norm_squared())
            .collect();
        assert!(errors.len() > 1000, "{frame}: {} readings", errors.len());
        let direct = (errors.iter().sum::<f64>() / errors.len() as f64).sqrt();
        assert!(
            (direct - scored[k]).abs() <= 1e-6 * direct.max(1.0),
            "{frame}: scored {} µT, reading by reading {direct} µT",
            scored[k]
        );
    }
    eprintln!(
        "e_θ {:.3} µT, e_B {:.3} µT",
        s.calib_error_ut.unwrap(),
        s.calib_field_error_ut.unwrap()
    );
}

#[test]
fn magsim_ate_equals_evo_ate() {
    let have_evo = Command::new("evo_ape")
        .arg("--help")
        .output()
        .is_ok_and(|o| o.status.success());
    if common::python_skipped() {
        return;
    }
    assert!(have_evo, "evo_ape is needed: pip install -r tests/python/requirements.txt (or set MAGSIM_SKIP_PYTHON=1)");
    let (dir, map) = gp_map();
    let (log, _) = common::generate(
        dir.path(),
        "evo.mcap",
        &RunConfig {
            seed: 23,
            duration_s: Some(60.0),
            ..Default::default()
        },
    );
    let est = dir.path().join("evo.est.mcap");
    estimate(&log, map, &est, &[]).unwrap();
    let tum = dir.path().join("tum");
    let s = common::score_json(&log, &est, &["--tum-dir", tum.to_str().unwrap()]);
    let evo = |align: bool| -> f64 {
        let mut args = vec![
            "tum".to_string(),
            tum.join("groundtruth.tum").display().to_string(),
            tum.join("estimate.tum").display().to_string(),
            "--no_warnings".into(),
        ];
        if align {
            args.push("--align".into());
        }
        let out = Command::new("evo_ape").args(&args).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{text}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        text.lines()
            .find_map(|l| {
                l.trim()
                    .strip_prefix("rmse")
                    .map(|v| v.trim().parse::<f64>().unwrap())
            })
            .expect("evo prints an rmse")
    };
    let (ours, ours_aligned) = (
        s["ate_m"].as_f64().unwrap(),
        s["ate_aligned_m"].as_f64().unwrap(),
    );
    let (theirs, theirs_aligned) = (evo(false), evo(true));
    eprintln!("ATE magsim {ours:.6} / evo {theirs:.6}; aligned magsim {ours_aligned:.6} / evo {theirs_aligned:.6}");
    // evo reads the TUM files (9 decimals) magsim wrote and prints its RMSE to 6
    // decimals: the two agree to half its last digit (a relative bound of 1e-5
    // failed on a 0.0316 m ATE by that rounding alone).
    assert!((ours - theirs).abs() <= 5.1e-7, "{ours} vs {theirs}");
    assert!(
        (ours_aligned - theirs_aligned).abs() <= 1e-4 * theirs_aligned.max(1e-3),
        "{ours_aligned} vs {theirs_aligned}"
    );
}

#[test]
fn gp_map_agrees_with_the_true_field_where_the_robot_drives() {
    // Held-out points: the sensor positions of a localization run (not the survey).
    let (dir, map_path) = gp_map();
    let map = estimator::map::GridMap::read(map_path).unwrap();
    let (log, _) = common::generate(
        dir.path(),
        "heldout.mcap",
        &RunConfig {
            seed: 24,
            duration_s: Some(120.0),
            ..Default::default()
        },
    );
    let log = common::read_log(&log);
    let poses = common::decode_all::<magsim_msgs::PoseStamped>(
        &log,
        magsim_msgs::topics::GROUND_TRUTH_POSE,
    );
    let robot = sim::robot::Robot::scout_mini();
    let (mut se, mut n, mut worst) = (0.0, 0.0, 0.0f64);
    for i in 0..8 {
        let truth = common::decode_all::<magsim_msgs::MagneticField>(
            &log,
            &magsim_msgs::truth_mag_topic(i),
        );
        for ((_, p), (_, b)) in poses.iter().zip(&truth).step_by(10) {
            let map_from_sensor = p.pose.to_isometry() * robot.sensors[i].base_from_sensor;
            let q = map_from_sensor.translation.vector;
            let b_map = map_from_sensor.rotation * common::vec3(&b.magnetic_field) * 1e6;
            let e = (map.sample_at([q.x, q.y, q.z]).b_ut - b_map).norm();
            se += e * e;
            n += 1.0;
            worst = worst.max(e);
        }
    }
    let rmse = (se / n).sqrt();
    eprintln!("GP map against the true field at {n} held-out sensor positions: RMSE {rmse:.3} µT, worst {worst:.3} µT");
    assert!(rmse < 0.4, "RMSE {rmse}");
}
