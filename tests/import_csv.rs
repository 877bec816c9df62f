//! `magsim import csv` and `magsim export csv`: a generated log exported to the CSV
//! tables and imported back estimates to the same ATE (within 5 %); a reading given
//! in the map frame is turned into its sensor with the pose's yaw; synthetic
//! odometry is marked in the metadata; every bad table is one line naming the file
//! and the line, a failure exit and no output file. One 20 s run on a true-field
//! map keeps this file to a few seconds.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use nalgebra::Vector3;

fn magsim(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "no panic: {stderr}");
    out
}

fn ok(args: &[&str]) -> String {
    let out = magsim(args);
    assert!(
        out.status.success(),
        "magsim {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn ate_m(log: &Path, estimate: &Path) -> f64 {
    common::score_json(log, estimate, &[])["ate_m"]
        .as_f64()
        .unwrap()
}

#[test]
fn an_exported_log_imported_back_estimates_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    ok(&[
        "generate",
        "--seed",
        "5",
        "--duration",
        "20",
        "--quiet",
        "--out",
        s(&p("run.mcap")),
    ]);
    // 0.25 m keeps the map quick; the ATE's size is not what is tested here.
    ok(&[
        "map",
        "--truth",
        "--resolution",
        "0.25",
        "--out",
        s(&p("map.mcap")),
    ]);
    ok(&[
        "export",
        "csv",
        "--log",
        s(&p("run.mcap")),
        "--out-dir",
        s(&p("csv")),
    ]);
    let csv = p("csv");
    ok(&[
        "import",
        "csv",
        "--readings",
        s(&csv.join("readings.csv")),
        "--poses",
        s(&csv.join("poses.csv")),
        "--odometry",
        s(&csv.join("odometry.csv")),
        "--sensors",
        s(&csv.join("sensors.toml")),
        "--out",
        s(&p("imported.mcap")),
    ]);
    let original = estimator::log::read_robot_input(&p("run.mcap")).unwrap();
    let imported = estimator::log::read_robot_input(&p("imported.mcap")).unwrap();
    assert_eq!(imported.frames.len(), original.frames.len());
    assert_eq!(imported.odometry.len(), original.odometry.len());
    assert_eq!(imported.frame_ids(), original.frame_ids());
    for (a, b) in original.sensors.iter().zip(&imported.sensors) {
        let d = (a.base_from_sensor.inverse() * b.base_from_sensor).to_homogeneous()
            - nalgebra::Matrix4::identity();
        assert!(d.abs().max() < 1e-12, "{}: extrinsic kept", a.frame_id);
    }
    for log in ["run", "imported"] {
        ok(&[
            "estimate",
            "--log",
            s(&p(&format!("{log}.mcap"))),
            "--map",
            s(&p("map.mcap")),
            "--out",
            s(&p(&format!("{log}.estimate.mcap"))),
        ]);
    }
    let before = ate_m(&p("run.mcap"), &p("run.estimate.mcap"));
    let after = ate_m(&p("imported.mcap"), &p("imported.estimate.mcap"));
    eprintln!("ATE {before:.5} m from the log, {after:.5} m from its CSV import");
    assert!(
        (after - before).abs() <= 0.05 * before,
        "ATE {after} m after the round trip vs {before} m"
    );
}

/// Write `name` in `dir` with `text`.
fn file(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

const SENSORS: &str = "[[sensor]]\nframe_id = \"imu\"\ntranslation_m = [0.1, 0.0, 0.2]\nrpy_rad = [0.0, 0.0, 0.0]\nfield_frame = \"map\"\ncalibrated = true\n";

/// Poses turning from yaw 0 to yaw π/2 over 1 s, at 10 Hz.
fn poses_text() -> String {
    let mut text = "t_s,x_m,y_m,yaw_rad\n".to_string();
    for k in 0..=10 {
        let t = k as f64 * 0.1;
        text += &format!("{t},{},0,{}\n", 0.1 * t, std::f64::consts::FRAC_PI_2 * t);
    }
    text
}

#[test]
fn map_frame_readings_are_turned_into_the_sensor_and_synthetic_odometry_is_marked() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let readings = file(
        d,
        "r.csv",
        "t_s,sensor,bx_ut,by_ut,bz_ut\n0.0,imu,20,0,-40\n0.5,0,20,0,-40\n1.0,imu,20,0,-40\n",
    );
    let out = d.join("out.mcap");
    ok(&[
        "import",
        "csv",
        "--readings",
        &readings,
        "--poses",
        &file(d, "p.csv", &poses_text()),
        "--synthetic-odometry",
        "0,0,3",
        "--sensors",
        &file(d, "s.toml", SENSORS),
        "--out",
        s(&out),
    ]);
    let input = estimator::log::read_robot_input(&out).unwrap();
    assert_eq!(input.frame_ids(), vec!["mag_0".to_string()]);
    // The field (20, 0, −40) µT in map, seen by a sensor turned by yaw: at π/2 the
    // map's x is the sensor's −y.
    let expected = |yaw: f64| Vector3::new(20.0 * yaw.cos(), -20.0 * yaw.sin(), -40.0);
    for (frame, yaw) in input.frames.iter().zip([0.0, 0.25, 0.5]) {
        let b = frame.readings_ut[0].unwrap();
        let want = expected(yaw * std::f64::consts::PI);
        assert!((b - want).norm() < 1e-6, "{b:?} vs {want:?}");
    }
    let truth = estimator::log::read_truth(&out).unwrap();
    assert_eq!(truth.poses.len(), 11);
    assert_eq!(
        truth.last_calibration("mag_0"),
        Some(magsim_msgs::Calibration::identity()),
        "calibrated = true gives the identity as true θ"
    );
    let meta = &input.report.metadata["magsim"];
    assert_eq!(meta["imported"], "csv");
    assert_eq!(meta["odometry"], "synthetic");
    assert_eq!(meta["sensor_frame_ids"], "mag_0=imu");
    // Without errors the synthetic odometry is the true motion from the origin.
    let last = input.odometry.last().unwrap();
    assert!((last.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
}

#[test]
fn bad_tables_are_one_line_naming_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sensors = file(d, "s.toml", SENSORS);
    let poses = file(d, "p.csv", &poses_text());
    let good = "t_s,sensor,bx_ut,by_ut,bz_ut\n0.0,imu,20,0,-40\n";
    let cases: Vec<(&str, String, &str, &str)> = vec![
        // (name, readings text, expected location, expected words)
        (
            "missing",
            "t_s,sensor,bx_ut,by_ut\n0,imu,1,2\n".into(),
            ":1:",
            "missing column bz_ut",
        ),
        (
            "unknown-column",
            "t_s,sensor,bx_ut,by_ut,bz_ut,temp\n0,imu,1,2,3,4\n".into(),
            ":1:",
            "unknown column",
        ),
        (
            "text",
            format!("{good}0.1,imu,2O,0,-40\n"),
            ":3:",
            "column bx_ut: invalid float",
        ),
        (
            "back",
            format!("{good}0.2,imu,20,0,-40\n0.1,imu,20,0,-40\n"),
            ":4:",
            "does not follow",
        ),
        (
            "sensor",
            format!("{good}0.1,mag_9,20,0,-40\n"),
            ":3:",
            "unknown sensor 'mag_9'",
        ),
        (
            "nan",
            format!("{good}0.1,imu,NaN,0,-40\n"),
            ":3:",
            "bx_ut NaN is not a finite number",
        ),
        (
            "twice",
            format!("{good}0.0,0,20,0,-40\n"),
            ":3:",
            "second reading",
        ),
        ("short", format!("{good}0.1,imu,20\n"), ":3:", "3 fields"),
        (
            "outside",
            format!("{good}1.5,imu,20,0,-40\n"),
            ":3:",
            "outside the poses' time span",
        ),
    ];
    for (name, text, line, words) in cases {
        let readings = file(d, &format!("{name}.csv"), &text);
        let out = d.join(format!("{name}.mcap"));
        let result = magsim(&[
            "import",
            "csv",
            "--readings",
            &readings,
            "--poses",
            &poses,
            "--synthetic-odometry",
            "0,0,1",
            "--sensors",
            &sensors,
            "--out",
            s(&out),
        ]);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(!result.status.success(), "{name}: refused");
        assert_eq!(
            stderr.trim().lines().count(),
            1,
            "{name}: one line: {stderr}"
        );
        assert!(
            stderr.contains(&format!("{name}.csv{line}")) && stderr.contains(words),
            "{name}: {stderr}"
        );
        assert!(!out.exists(), "{name}: no output");
        let left: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains("partial"))
            .collect();
        assert!(left.is_empty(), "{name}: no partial file left");
    }
    // Poses whose time does not increase, and a sensors file with a typo.
    let back = file(
        d,
        "back-poses.csv",
        "t_s,x_m,y_m,yaw_rad\n0,0,0,0\n0,1,0,0\n",
    );
    let typo = file(
        d,
        "typo.toml",
        "[[sensor]]\nframe_id = \"imu\"\ntranslation = [0, 0, 0]\n",
    );
    for (readings, poses, sensors, expect) in [
        (
            file(d, "g.csv", good),
            back,
            sensors.clone(),
            "back-poses.csv:3:",
        ),
        (file(d, "g.csv", good), poses, typo, "typo.toml:3:"),
    ] {
        let result = magsim(&[
            "import",
            "csv",
            "--readings",
            &readings,
            "--poses",
            &poses,
            "--synthetic-odometry",
            "0,0,1",
            "--sensors",
            &sensors,
            "--out",
            s(&d.join("x.mcap")),
        ]);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(
            !result.status.success() && stderr.contains(expect),
            "{expect}: {stderr}"
        );
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
    }
}
