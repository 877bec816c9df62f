//! Robots with fewer magnetometers than the Scout Mini's eight.

use super::*;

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
    for (name, keep, e_theta_max) in [("one", vec![0], 4.0), ("four", vec![0, 3, 4, 7], 1.5)] {
        let urdf = robot_with_sensors(&keep);
        array_closed_loop(name, &urdf, keep.len(), &["roslac", "rbpf"], e_theta_max);
    }
}

/// A 32-magnetometer board (the largest array): an 8 × 4 grid over the
/// Scout Mini's top plate (0.6 × 0.28 m), yawed by 0, 90, 180 and 270° in turn and
/// every fifth upside down, RoSLAC from identity on the default distortions, with
/// the thresholds of the four-sensor robot. Measured (seed 41, 60 s, release):
/// RoSLAC 0.0374 m / 0.82 µT, 0.58 ms per frame; RBPF 0.047 m / 0.94 µT at 1.9 ms
/// per frame, left out here for its time.
#[test]
fn a_thirty_two_sensor_robot_localizes_and_calibrates() {
    array_closed_loop("thirty-two", &robot_with_grid(8, 4), 32, &["roslac"], 1.5);
}

/// The Scout Mini with its eight magnetometers replaced by an `nx` × `ny` grid
/// over its top plate, yawed by quarter turns in turn and every fifth rolled 180°.
fn robot_with_grid(nx: usize, ny: usize) -> String {
    let mut sensors = String::new();
    for i in 0..nx * ny {
        let (ix, iy) = (i / ny, i % ny);
        let x = -0.30 + 0.60 * ix as f64 / (nx - 1) as f64;
        let y = -0.14 + 0.28 * iy as f64 / (ny - 1) as f64;
        let roll = if i % 5 == 2 {
            std::f64::consts::PI
        } else {
            0.0
        };
        let yaw = (i % 4) as f64 * std::f64::consts::FRAC_PI_2;
        sensors += &format!(
            "  <link name=\"mag_{i}\"/>\n  <joint name=\"mag_{i}_joint\" type=\"fixed\">\n    \
             <parent link=\"base_link\"/>\n    <child link=\"mag_{i}\"/>\n    \
             <origin xyz=\"{x:.3} {y:.3} 0.080\" rpy=\"{roll:.6} 0 {yaw:.6}\"/>\n  </joint>\n"
        );
    }
    robot_with_sensors(&[]).replace("</robot>", &(sensors + "</robot>"))
}

/// Generate the aisles for 60 s (seed 41) with the robot `urdf` (`sensors`
/// magnetometers), run each of `methods` from identity and check ATE ≤ 0.10 m and a
/// third of dead reckoning's, e_θ ≤ `e_theta_max` and a quarter of the identity's,
/// and never beyond 1 m.
fn array_closed_loop(
    name: &str,
    urdf_text: &str,
    sensors: usize,
    methods: &[&str],
    e_theta_max: f64,
) {
    let (dir, map) = gp_map();
    let urdf = dir.path().join(format!("{name}.urdf"));
    std::fs::write(&urdf, urdf_text).unwrap();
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
    assert_eq!(input.sensors.len(), sensors);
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
    for &method in methods {
        let est = dir.path().join(format!("{name}-{method}.est.mcap"));
        estimate(&log, map, &est, &["--method", method]).expect("estimate");
        let s = common::score_json(&log, &est, &[]);
        let (ate, e_theta) = (
            s["ate_m"].as_f64().unwrap(),
            s["calib_error_ut"].as_f64().unwrap(),
        );
        eprintln!(
            "{name} sensor(s), {method}: ATE {ate:.4} m (dead reckoning {:.4}), \
             e_θ {e_theta:.3} µT (identity {:.3})",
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
