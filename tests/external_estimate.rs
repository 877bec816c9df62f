//! `magsim score` on external estimates: a TUM trajectory and PoseStamped /
//! Odometry topics of an MCAP, converted from a magsim estimate, score the ATE of
//! that estimate; `--max-ate-m` / `--max-calib-ut` gates set the exit code both
//! ways; bad TUM lines and ambiguous topics are one clear error. One short run
//! (20 s) on a true-field map keeps this file to a few seconds.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use estimator::score::EstimateTrack;
use magsim_msgs as msgs;

/// `magsim ARGS`, asserting it did not panic.
fn magsim(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "no panic: {stderr}");
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A 20 s warehouse run, a true-field map, RoSLAC's estimate of the run and its
/// `score --tum-dir` export, made once for this file.
struct Fixture {
    dir: tempfile::TempDir,
    log: PathBuf,
    estimate: PathBuf,
    tum: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("run.mcap");
        let map = dir.path().join("map.mcap");
        let estimate = dir.path().join("estimate.mcap");
        let tum = dir.path().join("tum");
        for args in [
            vec![
                "generate",
                "--seed",
                "5",
                "--duration",
                "20",
                "--quiet",
                "--out",
                s(&log),
            ],
            // 0.25 m keeps the map quick; the ATE's size is not what is tested here.
            vec!["map", "--truth", "--resolution", "0.25", "--out", s(&map)],
            vec![
                "estimate",
                "--log",
                s(&log),
                "--map",
                s(&map),
                "--out",
                s(&estimate),
            ],
            vec![
                "score",
                "--log",
                s(&log),
                "--estimate",
                s(&estimate),
                "--tum-dir",
                s(&tum),
            ],
        ] {
            let out = magsim(&args);
            assert!(
                out.status.success(),
                "{args:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        Fixture {
            dir,
            log,
            estimate,
            tum,
        }
    })
}

/// `magsim score --log <fixture> --estimate EST EXTRA...`.
fn score_run(estimate: &Path, extra: &[&str]) -> Output {
    let f = fixture();
    let mut args = vec!["score", "--log", s(&f.log), "--estimate", s(estimate)];
    args.extend_from_slice(extra);
    magsim(&args)
}

/// [`score_run`] with `--json`, which must succeed → the JSON.
fn score_json(estimate: &Path, extra: &[&str]) -> serde_json::Value {
    common::score_json(&fixture().log, estimate, extra)
}

fn ate(v: &serde_json::Value) -> f64 {
    v["ate_m"].as_f64().unwrap()
}

#[test]
fn a_tum_estimate_scores_like_the_mcap_estimate_it_came_from() {
    let f = fixture();
    let mcap = score_json(&f.estimate, &[]);
    let tum = score_json(&f.tum.join("estimate.tum"), &[]);
    assert!((ate(&mcap) - ate(&tum)).abs() < 1e-6, "{mcap} {tum}");
    assert!(
        (mcap["ate_aligned_m"].as_f64().unwrap() - tum["ate_aligned_m"].as_f64().unwrap()).abs()
            < 1e-6
    );
    assert_eq!(mcap["frames"], tum["frames"]);
    // magsim's estimate has θ; the TUM file has none: absent, not zero.
    assert!(mcap["calib_error_ut"].as_f64().is_some());
    assert!(tum["calib_error_ut"].is_null());
    let out = score_run(&f.tum.join("estimate.tum"), &[]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("calibration: not scored (an external estimate carries no calibration)"),
        "{text}"
    );
    // A pose after the truth's span is counted, not scored, not silently dropped.
    let mut lines = std::fs::read_to_string(f.tum.join("estimate.tum")).unwrap();
    lines.push_str("# one pose past the truth\n1000.0 0 0 0 0 0 0 1\n");
    let late = f.dir.path().join("late.tum");
    std::fs::write(&late, lines).unwrap();
    let v = score_json(&late, &[]);
    assert_eq!(v["outside_truth"].as_u64(), Some(1));
    assert_eq!(v["frames"], mcap["frames"]);
    assert!((ate(&v) - ate(&mcap)).abs() < 1e-6);
}

/// The fixture's estimate rewritten as an external estimator's MCAP: Odometry on
/// `/other/odom` and PoseStamped on `/slam/pose`, logged 2 ms after their stamps
/// (as a recorder would; a zero stamp means "unset" in the contract, so the pose at
/// t = 0, if any, is logged at its stamp).
fn external_mcap(path: &Path, topics: &[&str]) {
    let f = fixture();
    let (track, _) = EstimateTrack::read(&f.estimate).unwrap();
    let mut w = msgs::LogWriter::create(path).unwrap();
    for (&t, pose) in &track.poses {
        let header = msgs::Header {
            stamp: msgs::Time::from_nanos(t),
            frame_id: "map".into(),
        };
        let log_time = if t > 0 { t + 2_000_000 } else { t };
        let pose = msgs::Pose::from_isometry(pose);
        for topic in topics {
            if topic.ends_with("odom") {
                let odometry = msgs::Odometry {
                    header: header.clone(),
                    child_frame_id: "base_link".into(),
                    pose: msgs::PoseWithCovariance {
                        pose,
                        ..Default::default()
                    },
                    ..Default::default()
                };
                w.write(topic, log_time, &odometry).unwrap();
            } else {
                let stamped = msgs::PoseStamped {
                    header: header.clone(),
                    pose,
                };
                w.write(topic, log_time, &stamped).unwrap();
            }
        }
    }
    w.finish().unwrap();
}

#[test]
fn an_odometry_topic_estimate_scores_like_the_mcap_estimate_it_came_from() {
    let f = fixture();
    let mcap = score_json(&f.estimate, &[]);
    let single = f.dir.path().join("odometry.mcap");
    external_mcap(&single, &["/other/odom"]);
    // The only pose topic is used without naming it.
    let v = score_json(&single, &[]);
    assert!((ate(&v) - ate(&mcap)).abs() < 1e-6, "{v} {mcap}");
    assert_eq!(v["frames"], mcap["frames"]);
    assert!(v["calib_error_ut"].is_null());
    // Two pose topics: name one, or one error listing both.
    let two = f.dir.path().join("two.mcap");
    external_mcap(&two, &["/other/odom", "/slam/pose"]);
    for topic in ["/other/odom", "/slam/pose"] {
        let v = score_json(&two, &["--estimate-topic", topic]);
        assert!((ate(&v) - ate(&mcap)).abs() < 1e-6, "{topic}: {v}");
    }
    let out = score_run(&two, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    for needle in [
        "two.mcap",
        "--estimate-topic",
        "/other/odom (nav_msgs/msg/Odometry",
        "/slam/pose (geometry_msgs/msg/PoseStamped",
    ] {
        assert!(stderr.contains(needle), "{needle}: {stderr}");
    }
    let out = score_run(&two, &["--estimate-topic", "/nope"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("/nope") && stderr.contains("/slam/pose"),
        "{stderr}"
    );
    // A run log's own truth topic, scored as an estimate, is the truth: ATE 0.
    let v = score_json(&f.log, &["--estimate-topic", "/ground_truth/pose"]);
    assert!(ate(&v) < 1e-12, "{v}");
    // Naming a magsim estimate's own topic reads it as magsim's (with its θ).
    let v = score_json(&f.estimate, &["--estimate-topic", "/estimate/pose"]);
    assert_eq!(v["calib_error_ut"], mcap["calib_error_ut"]);
}

#[test]
fn gates_set_the_exit_code_both_ways() {
    let f = fixture();
    let mcap = score_json(&f.estimate, &[]);
    let (a, e) = (ate(&mcap), mcap["calib_error_ut"].as_f64().unwrap());
    let tum = f.tum.join("estimate.tum");
    let run = score_run;
    let (above_a, below_a) = (format!("{}", a * 1.01), format!("{}", a * 0.99));
    let (above_e, below_e) = (format!("{}", e * 1.01), format!("{}", e * 0.99));
    for estimate in [&f.estimate, &tum] {
        assert_eq!(
            run(estimate, &["--max-ate-m", &above_a]).status.code(),
            Some(0)
        );
        let out = run(estimate, &["--max-ate-m", &below_a]);
        assert_eq!(out.status.code(), Some(3));
        // The score is printed before the gate fails.
        assert!(String::from_utf8_lossy(&out.stdout).contains("ATE"));
        assert!(String::from_utf8_lossy(&out.stderr).contains("gate failed: ATE"));
    }
    assert_eq!(
        run(&f.estimate, &["--max-calib-ut", &above_e])
            .status
            .code(),
        Some(0)
    );
    let out = run(
        &f.estimate,
        &["--max-calib-ut", &below_e, "--max-ate-m", &above_a],
    );
    assert_eq!(out.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&out.stderr).contains("e_θ"));
    // A calibration gate on an estimate without calibration is an input error.
    let out = run(&tum, &["--max-calib-ut", &above_e]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("carries no calibration"), "{stderr}");
    let out = run(&tum, &["--max-ate-m=-1"]);
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn bad_tum_lines_name_the_file_and_line() {
    let f = fixture();
    let good = "# t x y z qx qy qz qw\n1.0 0 0 0 0 0 0 1\n";
    for (name, bad, needle) in [
        ("columns", "2.0 0 0 0 0 0 1\n", "7 columns"),
        (
            "number",
            "2.0 0 zero 0 0 0 0 1\n",
            "'zero' is not a finite number",
        ),
        ("nan", "2.0 0 0 nan 0 0 0 1\n", "is not a finite number"),
        ("time", "x 0 0 0 0 0 0 1\n", "is not a time"),
        ("monotonic", "0.5 0 0 0 0 0 0 1\n", "not after line 2"),
        ("repeat", "1.0 0 0 0 0 0 0 1\n", "not after line 2"),
        ("quaternion", "2.0 0 0 0 0 0 0.3 0.9\n", "norm"),
    ] {
        let path = f.dir.path().join(format!("bad-{name}.tum"));
        std::fs::write(&path, format!("{good}{bad}")).unwrap();
        let out = score_run(&path, &[]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{name}: {stderr}");
        let at = format!("bad-{name}.tum:3:");
        assert!(
            stderr.contains(&at) && stderr.contains(needle),
            "{name}: {stderr}"
        );
    }
    // A topic flag on a TUM file and a file with no poses are refused too.
    let path = f.dir.path().join("empty.tum");
    std::fs::write(&path, "# nothing\n").unwrap();
    let out = score_run(&path, &[]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("no poses"));
    let out = score_run(&f.tum.join("estimate.tum"), &["--estimate-topic", "/x"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("TUM trajectory"));
}

/// `score --timeline`: one CSV row per scored frame with both poses, the error
/// (the distance between the row's own poses) and the estimate's state; magsim's
/// estimate carries states and so an integrity score, a TUM trajectory neither.
#[test]
fn a_timeline_has_a_row_per_scored_frame_with_its_error_and_state() {
    let f = fixture();
    for (estimate, name, states) in [
        (f.estimate.clone(), "roslac.csv", true),
        (f.tum.join("estimate.tum"), "tum.csv", false),
    ] {
        let csv = f.dir.path().join(name);
        let v = score_json(&estimate, &["--timeline", s(&csv)]);
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some(estimator::score::integrity::TIMELINE_HEADER)
        );
        let rows: Vec<Vec<String>> = lines
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        assert_eq!(rows.len() as u64, v["frames"].as_u64().unwrap(), "{name}");
        let mut max_error = 0.0f64;
        for row in &rows {
            let x: Vec<f64> = row[1..9].iter().map(|c| c.parse().unwrap()).collect();
            let error = (x[3] - x[0]).hypot(x[4] - x[1]);
            assert!((error - x[6]).abs() < 2e-4, "{name}: {row:?}");
            max_error = max_error.max(x[6]);
            assert_eq!(row[9].is_empty(), !states, "{name}: {row:?}");
        }
        let scored = v["max_error_m"].as_f64().unwrap();
        assert!(
            (max_error - scored).abs() < 1e-3,
            "{name}: {max_error} {scored}"
        );
        let integrity = &v["integrity"];
        assert_eq!(integrity.is_null(), !states, "{name}: {integrity}");
        if states {
            // A 20 s warehouse run on its true field stays within 1 m.
            assert_eq!(integrity["over_1m_s"].as_f64(), Some(0.0), "{integrity}");
            assert_eq!(integrity["tracking_over_1m_s"].as_f64(), Some(0.0));
        }
    }
}

#[test]
fn a_timeline_into_a_missing_folder_is_refused_before_scoring() {
    let f = fixture();
    let csv = f.dir.path().join("no-such-folder").join("t.csv");
    let out = score_run(&f.estimate, &["--timeline", s(&csv)]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("no-such-folder"), "{stderr}");
    assert!(out.stdout.is_empty(), "nothing scored or printed");
}
