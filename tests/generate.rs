//! Closed-loop tests of the generator on the warehouse: the log holds every topic
//! of the contract and decodes whole; readings carry exactly the configured
//! distortion and noise; runs are deterministic; the robot drives its routes
//! without touching anything; the odometry drifts, and plausibly.

mod common;

use magsim_msgs as msgs;
use msgs::topics;
use nalgebra::{Matrix3, Vector3};
use sim::run::RunConfig;

fn short(seed: u64, duration_s: f64) -> RunConfig {
    RunConfig {
        seed,
        duration_s: Some(duration_s),
        ..Default::default()
    }
}

#[test]
fn every_message_of_every_topic_decodes() {
    let dir = tempfile::tempdir().unwrap();
    let (path, summary) = common::generate(dir.path(), "run.mcap", &short(1, 5.0));
    let log = common::read_log(&path);
    let n = 8;
    let mut expected: Vec<String> = (0..n)
        .flat_map(|i| [msgs::mag_topic(i), msgs::truth_mag_topic(i)])
        .collect();
    expected.extend(
        [
            topics::ODOM,
            topics::JOINT_STATES,
            topics::TF_STATIC,
            topics::GROUND_TRUTH_POSE,
            topics::TRUTH_CALIBRATION,
        ]
        .map(String::from),
    );
    expected.sort();
    assert_eq!(log.topics.keys().cloned().collect::<Vec<_>>(), expected);

    let frames = summary.frames as usize;
    assert_eq!(frames, 501, "0 … 5 s at 100 Hz");
    let mut decoded = 0;
    for i in 0..n {
        let raw = common::decode_all::<msgs::MagneticField>(&log, &msgs::mag_topic(i));
        let truth = common::decode_all::<msgs::MagneticField>(&log, &msgs::truth_mag_topic(i));
        assert_eq!(raw.len(), frames);
        for ((t_raw, r), (t_truth, tr)) in raw.iter().zip(&truth) {
            assert_eq!(t_raw, t_truth, "truth pairs with its reading");
            assert_eq!(r.header.stamp, tr.header.stamp);
            assert_eq!(r.header.frame_id, msgs::mag_frame(i));
            assert!(r.magnetic_field.x.abs() < 2e-4, "tesla, not µT");
        }
        decoded += raw.len() + truth.len();
    }
    let poses = common::decode_all::<msgs::PoseStamped>(&log, topics::GROUND_TRUTH_POSE);
    assert_eq!(poses.len(), frames);
    assert!(poses.iter().all(|(_, p)| p.header.frame_id == "map"));
    let raw0 = common::decode_all::<msgs::MagneticField>(&log, &msgs::mag_topic(0));
    assert!(
        poses.iter().zip(&raw0).all(|((tp, _), (tm, _))| tp == tm),
        "ground truth sampled at the readings' instants"
    );
    let odom = common::decode_all::<msgs::Odometry>(&log, topics::ODOM);
    assert_eq!(odom.len(), 251, "50 Hz");
    assert!(odom
        .iter()
        .all(|(_, o)| o.header.frame_id == "odom" && o.child_frame_id == "base_link"));
    let joints = common::decode_all::<msgs::JointState>(&log, topics::JOINT_STATES);
    assert_eq!(joints.len(), 251);
    assert!(joints
        .iter()
        .all(|(_, j)| j.name.len() == 4 && j.position.len() == 4 && j.velocity.len() == 4));
    let tf = common::decode_all::<msgs::TfMessage>(&log, topics::TF_STATIC);
    assert_eq!(tf.len(), 1);
    let frames_in_tf: Vec<_> = tf[0]
        .1
        .transforms
        .iter()
        .map(|t| (t.header.frame_id.as_str(), t.child_frame_id.clone()))
        .collect();
    assert_eq!(
        frames_in_tf,
        (0..n)
            .map(|i| ("base_link", msgs::mag_frame(i)))
            .collect::<Vec<_>>()
    );
    let calib =
        common::decode_all::<msgs::MagnetometerCalibration>(&log, topics::TRUTH_CALIBRATION);
    assert_eq!(calib.len(), n);
    decoded += poses.len() + odom.len() + joints.len() + tf.len() + calib.len();
    assert_eq!(
        decoded as u64,
        summary.messages + 1 + n as u64,
        "every message counted (tf and calibration are extra)"
    );

    let meta = &log.metadata[topics::METADATA_NAME];
    for key in [
        "world",
        "robot",
        "seed",
        "route",
        "mag_rate_hz",
        "noise_ut",
        "distortion",
        "version",
    ] {
        assert!(meta.contains_key(key), "metadata has {key}");
    }
    assert_eq!(meta["seed"], "1");
    assert_eq!(
        log.attachments["world.toml"],
        sim::world::WAREHOUSE_TOML.as_bytes()
    );
    assert_eq!(
        log.attachments["robot.urdf"],
        sim::robot::SCOUT_MINI_URDF.as_bytes()
    );
}

#[test]
fn noise_residual_has_the_configured_sigma() {
    let dir = tempfile::tempdir().unwrap();
    for (distortion, sigma) in [
        (sim::sensors::DistortionSpec::Default, 0.2),
        (sim::sensors::DistortionSpec::Random, 0.5),
    ] {
        let config = RunConfig {
            seed: 7,
            duration_s: Some(60.0),
            distortion,
            noise_ut: sigma,
            ..Default::default()
        };
        let (path, _) = common::generate(dir.path(), "noise.mcap", &config);
        let log = common::read_log(&path);
        let calib =
            common::decode_all::<msgs::MagnetometerCalibration>(&log, topics::TRUTH_CALIBRATION);
        let (mut sum, mut sum2, mut count) = (Vector3::zeros(), Vector3::zeros(), 0.0);
        for (i, (_, c)) in calib.iter().enumerate() {
            let cm = Matrix3::from_row_slice(&c.c.0);
            let b_ut = Vector3::from(c.b.0) * 1e6;
            let c_inv = cm.try_inverse().unwrap();
            let raw = common::decode_all::<msgs::MagneticField>(&log, &msgs::mag_topic(i));
            let truth = common::decode_all::<msgs::MagneticField>(&log, &msgs::truth_mag_topic(i));
            for ((_, r), (_, t)) in raw.iter().zip(&truth) {
                let expected = c_inv * (common::vec3(&t.magnetic_field) * 1e6 - b_ut);
                let residual = common::vec3(&r.magnetic_field) * 1e6 - expected;
                sum += residual;
                sum2 += residual.component_mul(&residual);
                count += 1.0;
            }
        }
        let mean = sum / count;
        for axis in 0..3 {
            let std = (sum2[axis] / count - mean[axis].powi(2)).sqrt();
            eprintln!("σ = {sigma}: axis {axis}: residual mean {:+.4} µT, std {std:.4} µT over {count} readings", mean[axis]);
            assert!((std / sigma - 1.0).abs() < 0.05, "std {std} vs σ {sigma}");
            // The mean of n samples has a standard error σ/√n; allow four of them.
            assert!(
                mean[axis].abs() < 4.0 * sigma / count.sqrt(),
                "mean {}",
                mean[axis]
            );
        }
    }
}

/// `random:SEED` gives another log the sensors a random run of that seed has: the
/// calibration drive before a run (its own seed) calibrates the run's robot.
#[test]
fn random_of_a_seed_is_that_random_runs_sensors() {
    let dir = tempfile::tempdir().unwrap();
    // The true θ of a 1 s log of `seed` with `distortion`.
    let truth = |seed: u64, distortion: &str| {
        let config = RunConfig {
            distortion: distortion.parse().unwrap(),
            ..short(seed, 1.0)
        };
        let name = format!("{seed}-{}.mcap", distortion.replace(':', "-"));
        let (log, _) = common::generate(dir.path(), &name, &config);
        estimator::log::read_truth(&log).unwrap().calibration()
    };
    let (run, drive, other) = (
        truth(42, "random"),
        truth(1042, "random:42"),
        truth(1042, "random"),
    );
    assert_eq!(run.len(), 8);
    for ((frame, r), (_, d)) in run.iter().zip(&drive) {
        assert!((r.vector() - d.vector()).norm() < 1e-12, "{frame}");
    }
    let first = |m: &std::collections::BTreeMap<String, magsim_msgs::Calibration>| {
        m.values().next().unwrap().vector()
    };
    assert!((first(&run) - first(&other)).norm() > 1.0);
    assert_eq!(
        "random:42"
            .parse::<sim::sensors::DistortionSpec>()
            .unwrap()
            .to_string(),
        "random:42"
    );
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let config = RunConfig {
        distortion: sim::sensors::DistortionSpec::Random,
        ..short(42, 3.0)
    };
    let (a, _) = common::generate(dir.path(), "a.mcap", &config);
    let (b, _) = common::generate(dir.path(), "b.mcap", &config);
    let (c, _) = common::generate(
        dir.path(),
        "c.mcap",
        &RunConfig {
            seed: 43,
            ..config.clone()
        },
    );
    let (a, b, c) = (
        std::fs::read(a).unwrap(),
        std::fs::read(b).unwrap(),
        std::fs::read(c).unwrap(),
    );
    assert!(a == b, "same seed, same bytes");
    assert!(a != c, "another seed, other bytes");
}

/// The bytes of a reference run are pinned: a change that alters what `generate`
/// writes for a seed (for every existing dataset) must say so and update this. The
/// digest is the one the generator wrote before the library restructure (issue 10).
#[test]
fn a_reference_run_keeps_its_bytes() {
    use sha2::Digest;
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = common::generate(dir.path(), "reference.mcap", &short(0, 2.0));
    let digest = sha2::Sha256::digest(std::fs::read(path).unwrap());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(
        hex, "fa6d6faacdf7d66ed88a7115a6206eccea301b8d47103d750f7f70ab3b9abea0",
        "seed 0, 2 s, default distortions: generate's bytes changed"
    );
}

#[test]
fn robot_drives_its_routes_on_the_floor_without_touching_anything() {
    let dir = tempfile::tempdir().unwrap();
    for route in ["aisles", "survey"] {
        let config = RunConfig {
            route: Some(route.into()),
            ..Default::default()
        };
        let (path, summary) = common::generate(dir.path(), "route.mcap", &config);
        let route_length = sim::world::World::warehouse()
            .route(route)
            .unwrap()
            .length_m();
        eprintln!(
            "{route}: {:.1} m in {:.1} s (route {route_length:.1} m), height error {:.4} m, contact steps {}, odometry {:.2} m per 100 m, final yaw error {:.1}°",
            summary.distance_m,
            summary.duration_s,
            summary.max_height_error_m,
            summary.contact_steps,
            summary.odom_error_per_100m,
            summary.odom_final_yaw_error_rad.to_degrees()
        );
        assert!(summary.route_finished, "{route} finished");
        assert_eq!(
            summary.contact_steps, 0,
            "{route}: never touched a rack, pillar, conveyor or wall"
        );
        assert!(summary.max_height_error_m < 0.02, "stayed on the floor");
        assert!(
            (summary.distance_m / route_length - 1.0).abs() < 0.03,
            "drove the route's length"
        );
        // The truth must end near the route's end.
        let log = common::read_log(&path);
        let poses = common::decode_all::<msgs::PoseStamped>(&log, topics::GROUND_TRUTH_POSE);
        let last = poses.last().unwrap().1.pose.position;
        let world = sim::world::World::warehouse();
        let r = world.route(route).unwrap();
        let end = if r.closed {
            r.waypoints_m[0]
        } else {
            *r.waypoints_m.last().unwrap()
        };
        assert!(((last.x - end[0]).powi(2) + (last.y - end[1]).powi(2)).sqrt() < 0.2);
        assert!(poses.iter().all(|(_, p)| p.pose.position.x > 0.5
            && p.pose.position.x < 44.5
            && p.pose.position.y > 0.5
            && p.pose.position.y < 39.5));
    }
}

#[test]
fn odometry_drifts_plausibly() {
    // Drift comes from wheel slip in rapier alone; for a skid steer with calibrated
    // effective track a few metres per 100 m and a few degrees per turn are typical.
    let dir = tempfile::tempdir().unwrap();
    let (_, summary) = common::generate(dir.path(), "odo.mcap", &RunConfig::default());
    eprintln!(
        "odometry: {:.2} m after {:.1} m ({:.2} m per 100 m), yaw error {:.1}°",
        summary.odom_final_error_m,
        summary.distance_m,
        summary.odom_error_per_100m,
        summary.odom_final_yaw_error_rad.to_degrees()
    );
    assert!(
        summary.odom_error_per_100m > 0.2,
        "odometry is not ground truth"
    );
    assert!(
        summary.odom_error_per_100m < 10.0,
        "but it is odometry, not noise"
    );
    assert!(summary.odom_final_yaw_error_rad.to_degrees() < 45.0);
}

#[test]
fn skid_steer_track_scale_is_calibrated() {
    // The yaw the encoders imply with the geometric track, over the true yaw, in
    // every turn of a run: the constant the drive and the odometry use.
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = common::generate(dir.path(), "turns.mcap", &short(0, 120.0));
    let log = common::read_log(&path);
    let robot = sim::robot::Robot::scout_mini();
    let joints = common::decode_all::<msgs::JointState>(&log, topics::JOINT_STATES);
    let poses: std::collections::BTreeMap<u64, f64> =
        common::decode_all::<msgs::PoseStamped>(&log, topics::GROUND_TRUTH_POSE)
            .into_iter()
            .map(|(t, p)| (t, 2.0 * p.pose.orientation.z.atan2(p.pose.orientation.w)))
            .collect();
    let side = |j: &msgs::JointState, left: bool| {
        let v: Vec<f64> = robot
            .wheels
            .iter()
            .zip(&j.position)
            .filter(|(w, _)| w.left == left)
            .map(|(_, p)| *p)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (mut implied, mut truth) = (0.0, 0.0);
    for w in joints.windows(2) {
        let ((t0, j0), (t1, j1)) = (&w[0], &w[1]);
        let d_geom = robot.wheel_radius_m
            * ((side(j1, false) - side(j0, false)) - (side(j1, true) - side(j0, true)))
            / robot.track_m;
        let d_true = sim::drive::wrap(poses[t1] - poses[t0]);
        if d_geom.abs() > 1e-3 {
            implied += d_geom.abs();
            truth += d_true.abs();
        }
    }
    let scale = implied / truth;
    eprintln!(
        "skid-steer track scale measured {scale:.3}, configured {}",
        sim::run::SKID_TRACK_SCALE
    );
    assert!(truth > 3.0, "the run turns");
    assert!((scale / sim::run::SKID_TRACK_SCALE - 1.0).abs() < 0.05);
}
