//! Closed loop on the warehouse: the recipe's survey → GP map → run with raw,
//! distorted sensors → RoSLAC → score against the ground truth, through the
//! libraries (lab, estimator::session, estimator::score), with bounds near what each
//! scenario measures. Through the program (its command surface): magsim's ATE equals
//! evo's from `score --tum-dir`, bad input to the estimator (cut logs, corrupt
//! chunks, NaN and missing readings; a map that does not cover the route is a warning), and
//! compare's tables and rows. Also the GP map's error against the true field on a
//! run's sensor positions.

mod common;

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

/// At own stamps a drop is found as a gap in its sensor's stamps, so the drop of a
/// sensor's very last reading is not seen: at most one per sensor goes uncounted,
/// and none is counted that was not dropped.
fn assert_own_stamps_skip_only_drops(own: &serde_json::Value, dropped: u64, sensors: u64) {
    let skipped = own["skipped"].as_u64().unwrap();
    assert!(
        skipped <= dropped && skipped + sensors >= dropped,
        "own stamps: {skipped} skipped of {dropped} dropped"
    );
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

#[test]
fn estimator_survives_damaged_and_incomplete_input() {
    let (dir, map) = gp_map();
    let (log, _) = common::generate(
        dir.path(),
        "short.mcap",
        &RunConfig {
            seed: 25,
            duration_s: Some(10.0),
            ..Default::default()
        },
    );
    let bytes = std::fs::read(&log).unwrap();
    let out = dir.path().join("damaged.est.mcap");
    // Cut at many bytes: a clear error or an estimate up to the damage with a warning.
    let cut = dir.path().join("cut.mcap");
    let (mut estimated, mut refused) = (0, 0);
    for k in 1..40 {
        let at = bytes.len() * k / 40;
        std::fs::write(&cut, &bytes[..at]).unwrap();
        match estimate(&cut, map, &out, &[]) {
            Ok(text) => {
                estimated += 1;
                assert!(
                    text.contains("warning") && text.contains("cut.mcap"),
                    "{text}"
                );
            }
            Err(e) => {
                refused += 1;
                assert!(e.contains("cut.mcap") && e.lines().count() == 1, "{e}");
            }
        }
    }
    eprintln!("cut logs: {estimated} estimated up to the damage, {refused} refused");
    assert!(estimated > 20, "most cuts keep the data before them");
    // A corrupt chunk in the middle.
    let mut corrupt = bytes.clone();
    let mid = corrupt.len() / 2;
    for b in &mut corrupt[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let bad = dir.path().join("corrupt.mcap");
    std::fs::write(&bad, &corrupt).unwrap();
    let text = estimate(&bad, map, &out, &[]).expect("estimates up to the corrupt chunk");
    assert!(text.contains("warning"), "{text}");
    // Not a log at all.
    std::fs::write(&bad, b"hello").unwrap();
    let e = estimate(&bad, map, &out, &[]).unwrap_err();
    assert!(e.contains("corrupt.mcap"), "{e}");
    // A map that is not a map, and one that does not cover the route.
    let e = estimate(&log, &log, &out, &[]).unwrap_err();
    assert!(e.contains("not a valid magsim map"), "{e}");
    let small = dir.path().join("small_map.mcap");
    estimator::map::GridMap::sample([20.0, 20.0], 0.1, 20, 20, vec![0.2], "test", |_| {
        [0.0, 20.0, -44.0]
    })
    .write(&small, Default::default())
    .unwrap();
    // Not a refusal (issue 12): the readings off the map carry no information,
    // the estimate follows odometry, and the user is told once.
    let text = estimate(&log, &small, &out, &[]).expect("a map off the route is no refusal");
    assert_eq!(
        text.matches("lie off the map's extent").count(),
        1,
        "{text}"
    );
    assert!(text.contains("carry no information"), "{text}");
    // Each frame says how many sensors were off the map at its estimate: the map
    // covers [20, 21.9]², so most of the route is off it.
    let diagnostics: Vec<(u64, magsim_msgs::EstimatorDiagnostics)> = common::decode_all(
        &common::read_log(&out),
        magsim_msgs::topics::ESTIMATE_DIAGNOSTICS,
    );
    let off = diagnostics
        .iter()
        .filter(|(_, d)| d.off_map_sensors > 0)
        .count();
    let n_sensors = estimator::log::read_robot_input(&log)
        .unwrap()
        .sensors
        .len();
    assert!(
        off > 0
            && diagnostics
                .iter()
                .all(|(_, d)| usize::from(d.off_map_sensors) <= n_sensors)
    );
    assert!(
        text.contains(&format!("{off} of {} estimates", diagnostics.len())),
        "{text}"
    );
    // Where every sensor is off the map the estimate follows odometry: its motion
    // from frame to frame is the odometry's.
    let input = estimator::log::read_robot_input(&log).unwrap();
    let (track, _) = EstimateTrack::read(&out).unwrap();
    let planar = |p: &nalgebra::Isometry3<f64>| {
        estimator::localizer::Planar::new(
            p.translation.x,
            p.translation.y,
            p.rotation.euler_angles().2,
        )
    };
    let poses: Vec<(u64, estimator::localizer::Planar)> =
        track.poses.iter().map(|(t, p)| (*t, planar(p))).collect();
    let all_off = |k: usize| diagnostics[k].1.off_map_sensors as usize == input.sensors.len();
    let mut followed = 0;
    let mut worst: f64 = 0.0;
    for k in 1..poses.len() {
        if !(all_off(k - 1) && all_off(k)) {
            continue;
        }
        let odometry = |t| estimator::localizer::odometry_at(&input.odometry, t);
        let moved = odometry(poses[k - 1].0).between(&odometry(poses[k].0));
        let estimated = poses[k - 1].1.between(&poses[k].1);
        let heading = estimator::localizer::wrap(moved.yaw - estimated.yaw).abs();
        worst = worst
            .max((moved.x - estimated.x).hypot(moved.y - estimated.y))
            .max(heading);
        followed += 1;
    }
    eprintln!(
        "off the map: {followed} steps, worst departure from odometry {worst:.2e} (m or rad)"
    );
    assert!(followed > 100, "{followed} steps wholly off the map");
    assert!(
        worst < 1e-6,
        "off the map the estimate moved {worst} m from odometry in a step"
    );
    // RBPF there: no reading weighs a particle or teaches its θ, so θ stays the
    // prior (I, 0) to the last bit.
    let rbpf = dir.path().join("small-map-rbpf.est.mcap");
    estimate(&log, &small, &rbpf, &["--method", "rbpf"]).expect("RBPF off the map");
    let (track, _) = EstimateTrack::read(&rbpf).unwrap();
    let identity = magsim_msgs::Calibration::identity().vector();
    for (frame, theta) in track.calibration.expect("RBPF reports θ") {
        assert_eq!(theta.vector(), identity, "{frame}: θ taught off the map");
    }
    // On a map that covers the route, none is.
    let covered = dir.path().join("covered.est.mcap");
    estimate(&log, map, &covered, &[]).unwrap();
    let diagnostics: Vec<(u64, magsim_msgs::EstimatorDiagnostics)> = common::decode_all(
        &common::read_log(&covered),
        magsim_msgs::topics::ESTIMATE_DIAGNOSTICS,
    );
    assert!(diagnostics.iter().all(|(_, d)| d.off_map_sensors == 0));
}

#[test]
fn nan_and_missing_readings_are_skipped_and_counted() {
    use magsim_msgs as msgs;
    let (dir, map) = gp_map();
    let (log, _) = common::generate(
        dir.path(),
        "gaps.mcap",
        &RunConfig {
            seed: 26,
            duration_s: Some(20.0),
            ..Default::default()
        },
    );
    // Rewrite the log: NaN in every 50th reading of mag_2, mag_5 missing for 2 s.
    let src = common::read_log(&log);
    let gaps = dir.path().join("gaps_rewritten.mcap");
    let mut w = magsim_msgs::LogWriter::create(&gaps).unwrap();
    let mut all: Vec<(u64, String, String, Vec<u8>)> = Vec::new();
    for (topic, msgs_) in &src.topics {
        for (t, schema, data) in msgs_ {
            all.push((*t, topic.clone(), schema.clone(), data.clone()));
        }
    }
    all.sort_by(|a, b| (a.0, &a.1).cmp(&(b.0, &b.1)));
    let (mut nans, mut dropped, mut mag2) = (0u64, 0u64, 0u64);
    for (t, topic, schema, data) in &all {
        macro_rules! copy {
            ($ty:ty) => {{
                let m: $ty = msgs::decode(data).unwrap();
                w.write(topic, *t, &m).unwrap();
            }};
        }
        if topic == "/mag/5" && (5_000_000_000..7_000_000_000).contains(t) {
            dropped += 1;
            continue;
        }
        match schema.as_str() {
            "sensor_msgs/msg/MagneticField" => {
                let mut m: msgs::MagneticField = msgs::decode(data).unwrap();
                if topic == "/mag/2" {
                    mag2 += 1;
                    if mag2 % 50 == 0 {
                        m.magnetic_field.x = f64::NAN;
                        nans += 1;
                    }
                }
                w.write(topic, *t, &m).unwrap();
            }
            "nav_msgs/msg/Odometry" => copy!(msgs::Odometry),
            "sensor_msgs/msg/JointState" => copy!(msgs::JointState),
            "tf2_msgs/msg/TFMessage" => copy!(msgs::TfMessage),
            "geometry_msgs/msg/PoseStamped" => copy!(msgs::PoseStamped),
            "magsim_msgs/msg/MagnetometerCalibration" => copy!(msgs::MagnetometerCalibration),
            other => panic!("unexpected schema {other}"),
        }
    }
    w.finish().unwrap();
    let est = dir.path().join("gaps.est.mcap");
    let text = estimate(&gaps, map, &est, &[]).unwrap();
    assert!(text.contains("non-finite"), "{text}");
    let s = common::score_json(&gaps, &est, &[]);
    assert!(nans > 0 && dropped > 0);
    assert_eq!(
        s["skipped"].as_u64().unwrap(),
        nans + dropped,
        "every gap counted"
    );
    // Measured 0.064 m (20 s from identity, seed 26, with the gaps); bound 1.5× as
    // above.
    let ate = s["ate_m"].as_f64().unwrap();
    eprintln!("gaps: ATE {ate:.4} m");
    assert!(ate <= 1.5 * 0.064, "ATE {ate}");
}

/// Every localizer on the same scenario, raw and pre-calibrated, through the
/// harness `compare` and the demo use (lab::compare::Evaluation): RoSLAC's raw ATE
/// well below PF's, pre-calibration helping PF, RBPF localizing and calibrating.
#[test]
fn every_method_on_the_same_scenario() {
    let (dir, surveyed) = surveyed();
    let recipe = lab::recipe::Recipe::default();
    let files = recipe
        .seed_run(
            &lab::recipe::Scene::warehouse(),
            surveyed,
            31,
            Some(150.0),
            (dir.path(), "_harness"),
        )
        .unwrap();
    // p-cal reads the readings' noise from the calibration drive itself: the
    // simulated sensors' σ is 0.2 µT on every axis (the median of 12 000 squared
    // second differences has a standard error of about 2 % of σ).
    assert_eq!(files.pcal_noise_ut.len(), files.pcal.len());
    for (noise, (frame, _)) in files.pcal_noise_ut.iter().zip(&files.pcal) {
        assert!(
            noise.iter().all(|s| (s / 0.2 - 1.0).abs() < 0.06),
            "{frame}: noise σ {noise} µT"
        );
    }
    let input = estimator::log::read_robot_input(&files.log).unwrap();
    let truth = estimator::log::read_truth(&files.log).unwrap();
    let evaluation =
        lab::compare::Evaluation::new(&input, &files.log, &truth, &surveyed.map, &files.pcal, 31)
            .unwrap();
    let mut rows = std::collections::BTreeMap::new();
    for method in Method::ALL {
        for input in lab::compare::INPUTS {
            let (row, _) = evaluation.run(method, input).unwrap();
            eprintln!("{}", lab::compare::row_line(&row));
            assert_eq!(row.calib_error_ut.is_none(), method == Method::Pf);
            rows.insert((method, input), row);
        }
    }
    let ate = |m, i| rows[&(m, i)].ate_m;
    let e_theta = |m, i| rows[&(m, i)].calib_error_ut.unwrap();
    // Orderings the paper reports, which must hold with a clear factor.
    assert!(
        ate(Method::Roslac, "raw") * 3.0 < ate(Method::Pf, "raw"),
        "RoSLAC on raw readings well below PF"
    );
    assert!(
        ate(Method::Pf, "pcal") < ate(Method::Pf, "raw") / 3.0,
        "pre-calibration helps PF"
    );
    // Bounds near what this scenario measures (seed 31, 150 s), at 1.5× (the
    // seed-to-seed spread of `compare --seeds 3` on the warehouse is about ±15 %),
    // so a regression of half again fails.
    const MEASURED_ATE_M: [(Method, &str, f64); 4] = [
        (Method::Roslac, "raw", 0.036),
        (Method::Roslac, "pcal", 0.028),
        (Method::Rbpf, "raw", 0.020),
        (Method::Pf, "pcal", 0.016),
    ];
    // e_θ on the default map, curl-free since the maps issue: RoSLAC 1.47, RBPF
    // 1.50 µT. On se-fixed maps they were 1.12 and 0.95: the fitted maps' longer
    // ℓ (0.66 m here) smooths the field along the survey lines this route drives,
    // and θ absorbs it (README "Maps"; ATE is unchanged). A further rise of half
    // again still fails.
    const MEASURED_E_THETA_UT: [(Method, f64); 2] = [(Method::Roslac, 1.47), (Method::Rbpf, 1.50)];
    for (m, i, measured) in MEASURED_ATE_M {
        assert!(
            ate(m, i) <= 1.5 * measured,
            "{m} {i}: ATE {:.4} m, measured {measured}",
            ate(m, i)
        );
    }
    for (m, measured) in MEASURED_E_THETA_UT {
        let e = e_theta(m, "raw");
        assert!(
            e <= 1.5 * measured,
            "{m}: e_θ {e:.3} µT, measured {measured}"
        );
    }
}

#[test]
fn calibrate_and_compare_reject_bad_input() {
    let (dir, map) = gp_map();
    let out = dir.path().join("never.toml");
    let e = magsim(&[
        "calibrate",
        "--log",
        "/no/log.mcap",
        "--map",
        map.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap_err();
    assert!(e.contains("/no/log.mcap") && e.lines().count() == 1, "{e}");
    let e = magsim(&[
        "calibrate",
        "--log",
        map.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap_err();
    assert!(e.contains("map.mcap"), "{e}");
    let e = magsim(&["compare", "--seeds", "0"]).unwrap_err();
    assert!(e.contains("--seeds"), "{e}");
    let e = magsim(&["compare", "--duration", "-3"]).unwrap_err();
    assert!(e.contains("--duration"), "{e}");
    let e = magsim(&["compare", "--world", "/no/world.toml"]).unwrap_err();
    assert!(e.contains("/no/world.toml"), "{e}");
    let e = magsim(&["compare", "--json", "/no/folder/rows.json"]).unwrap_err();
    assert!(e.contains("/no/folder"), "{e}");
    let bad = dir.path().join("bad_pcal.toml");
    std::fs::write(
        &bad,
        "[[sensor]]\nframe_id = \"mag_0\"\nc = [0,0,0,0,0,0,0,0,0]\nb_ut = [0,0,0]\n",
    )
    .unwrap();
    let (log, _) = common::generate(
        dir.path(),
        "pcal_bad.mcap",
        &RunConfig {
            seed: 32,
            duration_s: Some(2.0),
            ..Default::default()
        },
    );
    let e = estimate(
        &log,
        map,
        &out,
        &["--precalibration", bad.to_str().unwrap()],
    )
    .unwrap_err();
    assert!(e.contains("bad_pcal.toml"), "{e}");
}

#[test]
fn compare_writes_the_tables_and_rows() {
    let dir = tempfile::tempdir().unwrap();
    let (json, csv) = (dir.path().join("rows.json"), dir.path().join("rows.csv"));
    let text = magsim(&[
        "compare",
        "--seeds",
        "1",
        "--duration",
        "40",
        "--json",
        json.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ])
    .unwrap();
    assert!(
        text.contains("Table I") && text.contains("Table II"),
        "{text}"
    );
    let rows: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Table I shows magsim's own rows: each method's raw and p-cal ATE as the JSON has it.
    let ate = |m: &str, i: &str| {
        rows.iter()
            .find(|r| r["method"] == m && r["input"] == i)
            .and_then(|r| r["ate_m"].as_f64())
            .unwrap()
    };
    for m in ["roslac", "pf", "rbpf"] {
        let line = format!("| {m} | {:.3} | {:.3} |", ate(m, "raw"), ate(m, "pcal"));
        assert!(text.contains(&line), "{line} in {text}");
    }
    // RoSLAC on 40 s of the warehouse from identity, bound as above.
    assert!(
        ate("roslac", "raw") <= 1.5 * COMPARE_ROSLAC_M,
        "{}",
        ate("roslac", "raw")
    );
    assert_eq!(rows.len(), 6, "3 methods × raw/pcal × 1 seed");
    for r in &rows {
        for key in [
            "method",
            "input",
            "seed",
            "ate_m",
            "calib_error_ut",
            "frame_ms_mean",
            "calib_field_error_ut",
        ] {
            assert!(r.get(key).is_some(), "{key} in {r}");
        }
        assert_eq!(r["calib_error_ut"].is_null(), r["method"] == "pf");
    }
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 7);
}

/// A recorder's timing (issue 12): log time = stamp + 0–3 ms, sensor i stamped
/// i × 0.5 ms late with jitter, 1 % of readings and odometry dropped, odometry at
/// its own phase. Frames were grouped by exact log time (two thirds of the
/// readings skipped, ATE 0.026 → 0.063 m) and `score` refused ("share no
/// stamps"). RoSLAC on the recorder log of the same seed is now within 10 % of the
/// ideal log's ATE, and the readings skipped are the dropped ones.
#[test]
fn recorder_timing_keeps_the_ate_and_skips_only_dropped_readings() {
    let (dir, map) = gp_map();
    let run = |timing: &str| {
        let log = dir.path().join(format!("timing-{timing}.mcap"));
        let out = magsim(&[
            "generate",
            "--seed",
            "31",
            "--duration",
            "40",
            "--quiet",
            "--timing",
            timing,
            "--out",
            log.to_str().unwrap(),
        ])
        .expect("generate");
        let est = dir.path().join(format!("timing-{timing}-estimate.mcap"));
        estimate(&log, map, &est, &[]).expect("estimate");
        (out, common::score_json(&log, &est, &[]))
    };
    let (_, ideal) = run("ideal");
    let (said, recorder) = run("recorder");
    // The same log with each reading at its own stamp (odometry interpolated to it).
    let log = dir.path().join("timing-recorder.mcap");
    let est = dir.path().join("timing-recorder-own.mcap");
    estimate(&log, map, &est, &["--own-stamps"]).expect("estimate --own-stamps");
    let own = common::score_json(&log, &est, &[]);
    let ate = |s: &serde_json::Value| s["ate_m"].as_f64().unwrap();
    eprintln!("ideal {ideal}\nrecorder {recorder}\n{said}");
    let dropped: u64 = said
        .split("messages, ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("generate reports the dropped readings");
    assert!(dropped > 0, "1 % of the readings dropped");
    assert_eq!(ideal["skipped"].as_u64(), Some(0));
    assert_eq!(recorder["skipped"].as_u64(), Some(dropped));
    // Every frame is there; only the last may be stamped after the last truth pose
    // (its readings are up to 3.5 ms later than the step): counted, not scored.
    let frames = |s: &serde_json::Value| s["frames"].as_u64().unwrap();
    let outside = recorder["outside_truth"].as_u64().unwrap();
    assert!(outside <= 1, "{outside} estimates outside the truth");
    assert_eq!(frames(&recorder) + outside, frames(&ideal));
    let (a, b) = (ate(&ideal), ate(&recorder));
    assert!(
        (b - a).abs() <= 0.10 * a,
        "ATE ideal {a:.4} m, recorder {b:.4} m"
    );
    let sensors = 8;
    assert_own_stamps_skip_only_drops(&own, dropped, sensors);
    assert!(own["outside_truth"].as_u64().unwrap() <= sensors);
    // One reading per frame is a different run, not only a different timing (the
    // method makes eight small updates per instant where it made one): held to
    // the Must-show's 10 % and no closer. Measured: 0.0213 m against 0.0210 m
    // ideal (0.0222 / 0.0212 on seed 37 below).
    let c = ate(&own);
    assert!(c <= 1.10 * a, "ATE ideal {a:.4} m, own stamps {c:.4} m");
}

/// The same must-show on a log that magsim did not retime: a magsim log rewritten
/// by the Python `mcap` package the way a recorder writes a bag (latency 0–3 ms,
/// sensor i stamped i × 0.5 ms late, 1 % of readings and odometry dropped;
/// tests/python/retime_log.py). The ATE stays within 10 % of the ideal-timing
/// ATE on the same run, in frames and at own stamps, and only dropped readings
/// are skipped.
#[test]
fn a_log_retimed_outside_magsim_keeps_the_ate() {
    if common::python_skipped() {
        return;
    }
    let (dir, map) = gp_map();
    let (ideal, _) = common::generate(
        dir.path(),
        "retime-ideal.mcap",
        &RunConfig {
            seed: 37,
            duration_s: Some(40.0),
            ..Default::default()
        },
    );
    let retimed = dir.path().join("retime-recorded.mcap");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/retime_log.py");
    let out = Command::new("python3")
        .args([script, ideal.to_str().unwrap(), retimed.to_str().unwrap()])
        .args(["--seed", "2"])
        .output()
        .expect("python3 (pip install -r tests/python/requirements.txt)");
    assert!(
        out.status.success(),
        "retime_log.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let said: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let dropped = said["dropped_readings"].as_u64().unwrap();
    assert!(dropped > 0 && said["dropped_odometry"].as_u64().unwrap() > 0);
    let score = |log: &Path, name: &str, extra: &[&str]| {
        let est = dir.path().join(name);
        estimate(log, map, &est, extra).expect("estimate");
        common::score_json(log, &est, &[])
    };
    let base = score(&ideal, "retime-ideal.est.mcap", &[]);
    let framed = score(&retimed, "retime-framed.est.mcap", &[]);
    let own = score(&retimed, "retime-own.est.mcap", &["--own-stamps"]);
    eprintln!("ideal {base}\nretimed {framed}\nown stamps {own}");
    let a = base["ate_m"].as_f64().unwrap();
    let b = framed["ate_m"].as_f64().unwrap();
    assert!(
        (b - a).abs() <= 0.10 * a,
        "ATE ideal {a:.4} m, retimed {b:.4} m"
    );
    // At own stamps a frame is one reading, so the method takes 8 small updates
    // where it took one: a different run, not only a different timing. Held to
    // the Must-show's 10 %, as above.
    let c = own["ate_m"].as_f64().unwrap();
    assert!(c <= 1.10 * a, "ATE ideal {a:.4} m, own stamps {c:.4} m");
    assert_eq!(framed["skipped"].as_u64(), Some(dropped));
    assert_own_stamps_skip_only_drops(&own, dropped, 8);
}

/// The Scout Mini's URDF with only the magnetometers `keep` (renumbered
/// mag_0 … mag_<k−1>, as the URDF loader requires).
fn robot_with_sensors(keep: &[usize]) -> String {
    let mut urdf = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/scout_mini.urdf"
    ))
    .unwrap();
    let cut = |urdf: &mut String, open: &str, close: &str| {
        let start = urdf
            .find(open)
            .unwrap_or_else(|| panic!("{open} in the URDF"));
        let end = start + urdf[start..].find(close).unwrap() + close.len();
        urdf.replace_range(start..end, "");
    };
    for i in (0..8).filter(|i| !keep.contains(i)) {
        cut(&mut urdf, &format!("<link name=\"mag_{i}\">"), "</link>");
        cut(
            &mut urdf,
            &format!("<joint name=\"mag_{i}_joint\""),
            "</joint>",
        );
    }
    for (new, old) in keep.iter().enumerate() {
        urdf = urdf.replace(&format!("mag_{old}"), &format!("mag_{new}"));
    }
    urdf
}

/// A robot with one magnetometer, and one with four (the corners of the eight's
/// board: mag_0, mag_3 front, mag_4, mag_7 rear), from identity on the default
/// distortions, by RoSLAC and RBPF (issue 14: any array).
///
/// Thresholds. ATE ≤ 0.10 m, the suite median, and at most a third of
/// dead reckoning's from the same start (the map must be what localizes). e_θ
/// ≤ 1.5 µT with four sensors (the bound); with one, ≤ 4 µT and at most a
/// quarter of the identity's error: a single sensor's 12 parameters are observed
/// only through its own heading changes and field variation, and none of the
/// others' readings constrain it. Measured on seeds 41–43 (60 s): one sensor
/// RoSLAC 0.054–0.057 m / 2.46–2.67 µT, RBPF 0.038–0.041 m / 1.26–1.57 µT; four
/// sensors RoSLAC 0.030–0.031 m / 1.15–1.23 µT, RBPF 0.029–0.031 m / 0.94–1.07 µT;
/// with the physical calibration prior and the heading gauge bounded, seed 41:
/// one sensor RoSLAC 0.0435 m / 1.17 µT, RBPF 0.0386 m / 1.31 µT; four RoSLAC
/// 0.0311 m / 0.97 µT, RBPF 0.0339 m / 1.26 µT.
#[test]
fn one_and_four_sensor_robots_localize_and_calibrate() {
    let (dir, map) = gp_map();
    for (name, keep, e_theta_max) in [("one", vec![0], 4.0), ("four", vec![0, 3, 4, 7], 1.5)] {
        let urdf = dir.path().join(format!("{name}.urdf"));
        std::fs::write(&urdf, robot_with_sensors(&keep)).unwrap();
        let log = dir.path().join(format!("{name}-sensors.mcap"));
        magsim(&[
            "generate",
            "--robot",
            urdf.to_str().unwrap(),
            "--seed",
            "41",
            "--duration",
            "60",
            "--quiet",
            "--out",
            log.to_str().unwrap(),
        ])
        .expect("generate");
        // Dead reckoning from the true start (stricter than from the estimators'
        // noisy one), with the identity θ.
        let input = estimator::log::read_robot_input(&log).unwrap();
        assert_eq!(input.sensors.len(), keep.len());
        let truth = estimator::log::read_truth(&log).unwrap();
        let (_, first) = truth.poses.iter().next().unwrap();
        let start = estimator::localizer::Planar::new(
            first.translation.x,
            first.translation.y,
            first.rotation.euler_angles().2,
        );
        let o0 = input.odometry[0];
        let origin = estimator::localizer::Planar::new(o0.x, o0.y, o0.yaw);
        let dead_reckoning = EstimateTrack {
            method: "dead reckoning".into(),
            poses: input
                .frames
                .iter()
                .map(|f| {
                    let o = estimator::localizer::odometry_at(&input.odometry, f.t_ns);
                    let p = start.compose(&origin.between(&o));
                    (f.t_ns, p.at_height(first.translation.z))
                })
                .collect(),
            calibration: Some(
                input
                    .frame_ids()
                    .into_iter()
                    .map(|f| (f, magsim_msgs::Calibration::identity()))
                    .collect(),
            ),
            ..Default::default()
        };
        let baseline = score(&truth, &dead_reckoning).unwrap();
        for method in ["roslac", "rbpf"] {
            let est = dir.path().join(format!("{name}-{method}.est.mcap"));
            estimate(&log, map, &est, &["--method", method]).expect("estimate");
            let s = common::score_json(&log, &est, &[]);
            let (ate, e_theta) = (
                s["ate_m"].as_f64().unwrap(),
                s["calib_error_ut"].as_f64().unwrap(),
            );
            eprintln!(
                "{name} sensor(s), {method}: ATE {ate:.4} m (dead reckoning {:.4}), e_θ {e_theta:.3} µT (identity {:.3})",
                baseline.ate_m,
                baseline.calib_error_ut.unwrap()
            );
            assert!(
                ate <= 0.10 && ate <= baseline.ate_m / 3.0,
                "{name}, {method}: ATE {ate}"
            );
            assert!(e_theta <= e_theta_max, "{name}, {method}: e_θ {e_theta}");
            assert!(
                e_theta <= 0.25 * baseline.calib_error_ut.unwrap(),
                "{name}, {method}: e_θ {e_theta} is not learnt"
            );
            assert_eq!(s["longest_over_1m_s"].as_f64(), Some(0.0));
        }
    }
}
