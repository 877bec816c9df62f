//! Bad and incomplete input to the estimator (cut logs, corrupt chunks, NaN and
//! missing readings) and a recorder's timing, through the program.

use super::*;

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
