//! A log in another robot's layout, read through an input profile: a generated run
//! rewritten the way another robot's bag would hold it — magnetometers on
//! `/sensors/mag_array/<name>` in frames `mag_<name>` hung off a `board` frame
//! (`base_link → board → mag_<name>` on `/tf_static`), wheel odometry at 30 Hz on
//! `/wheel/odom`, ground truth on `/vicon/pose`, as `nav_msgs/Odometry` on
//! `/vicon/odom` and as the tf edge `map → base_link` on `/tf` — goes through
//! `magsim inspect` (whose suggested profile is used as it is, text and JSON),
//! `estimate --profile` and `score --profile`, and estimates as the original log
//! does. The same bag with all sensors on one topic (MagneticField messages told
//! apart by frame) and as one `Float32MultiArray` per instant in µT reads to the
//! same readings; a survey read through a profile maps as the original does.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use magsim_msgs as msgs;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

fn magsim(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "no panic: {stderr}");
    assert!(out.status.success(), "magsim {}: {stderr}", args.join(" "));
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const NAMES: [&str; 8] = ["a", "b", "c", "d", "e", "f", "g", "h"];
const ODOM_RATE_HZ: f64 = 30.0;

/// How the bag holds its magnetometers.
#[derive(Clone, Copy, PartialEq)]
enum Layout {
    /// `/sensors/mag_array/<name>`, one topic per sensor.
    TopicPerSensor,
    /// `/sensors/mag_array`: every sensor's MagneticField on one topic.
    OneTopic,
    /// `/sensors/mag_array`: one Float32MultiArray of 8 × (x, y, z) µT per
    /// instant, logged at the instant (no header).
    MultiArray,
}

/// Rewrite `log` into the other layout (see the file doc).
fn rewrite(log: &Path, out: &Path, layout: Layout) {
    let input = estimator::log::read_robot_input(log).unwrap();
    let base_from_board = Isometry3::from_parts(
        Translation3::new(0.1, 0.0, 0.15),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
    );
    let mut w = msgs::LogWriter::create(out).unwrap();
    let tf = |parent: &str, child: &str, pose: &Isometry3<f64>| {
        let p = msgs::Pose::from_isometry(pose);
        msgs::TransformStamped {
            header: msgs::Header {
                stamp: msgs::Time::from_nanos(0),
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: msgs::Transform {
                translation: p.position,
                rotation: p.orientation,
            },
        }
    };
    let mut transforms = vec![tf("base_link", "board", &base_from_board)];
    for (s, name) in input.sensors.iter().zip(NAMES) {
        let board_from_sensor = base_from_board.inverse() * s.base_from_sensor;
        transforms.push(tf("board", &format!("mag_{name}"), &board_from_sensor));
    }
    w.write("/tf_static", 0, &msgs::TfMessage { transforms })
        .unwrap();
    // Odometry at 30 Hz, interpolated from the log's 50 Hz.
    let odo = &input.odometry;
    let pose_of = |o: &estimator::log::OdomSample| {
        Isometry3::from_parts(
            Translation3::new(o.x, o.y, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, o.yaw),
        )
    };
    let mut odometry = Vec::new();
    let (t0, t1) = (odo[0].t_ns, odo.last().unwrap().t_ns);
    let mut k = 0u64;
    loop {
        let t = t0 + (k as f64 * 1e9 / ODOM_RATE_HZ) as u64;
        if t > t1 {
            break;
        }
        let j = odo.partition_point(|o| o.t_ns <= t).clamp(1, odo.len() - 1);
        let pose = estimator::log::stamps::interpolate(
            &pose_of(&odo[j - 1]),
            odo[j - 1].t_ns,
            &pose_of(&odo[j]),
            odo[j].t_ns,
            t,
        );
        odometry.push((t, pose));
        k += 1;
    }
    let mut next_odom = odometry.iter().peekable();
    let mut row: Vec<f32> = Vec::new();
    estimator::log::read_messages(log, |topic, t, data| {
        while let Some((to, pose)) = next_odom.next_if(|(to, _)| *to <= t) {
            let msg = msgs::Odometry {
                header: msgs::Header {
                    stamp: msgs::Time::from_nanos(*to),
                    frame_id: "odom".into(),
                },
                child_frame_id: "base_link".into(),
                pose: msgs::PoseWithCovariance {
                    pose: msgs::Pose::from_isometry(pose),
                    ..Default::default()
                },
                ..Default::default()
            };
            w.write("/wheel/odom", *to, &msg).unwrap();
        }
        if let Some(i) = topic
            .strip_prefix("/mag/")
            .and_then(|i| i.parse::<usize>().ok())
        {
            let mut m = msgs::decode::<msgs::MagneticField>(data).unwrap();
            m.header.frame_id = format!("mag_{}", NAMES[i]);
            match layout {
                Layout::TopicPerSensor => w
                    .write(&format!("/sensors/mag_array/{}", NAMES[i]), t, &m)
                    .unwrap(),
                Layout::OneTopic => w.write("/sensors/mag_array", t, &m).unwrap(),
                Layout::MultiArray => {
                    // The log writes sensors 0…7 of an instant in order.
                    let f = m.magnetic_field;
                    row.extend([f.x, f.y, f.z].map(|v| (v * 1e6) as f32));
                    if i == NAMES.len() - 1 {
                        let msg = msgs::Float32MultiArray {
                            data: std::mem::take(&mut row),
                            ..Default::default()
                        };
                        w.write("/sensors/mag_array", t, &msg).unwrap();
                    }
                }
            }
        } else if topic == "/ground_truth/pose" {
            let p = msgs::decode::<msgs::PoseStamped>(data).unwrap();
            w.write("/vicon/pose", t, &p).unwrap();
            let as_odometry = msgs::Odometry {
                header: p.header.clone(),
                child_frame_id: "base_link".into(),
                pose: msgs::PoseWithCovariance {
                    pose: p.pose,
                    ..Default::default()
                },
                ..Default::default()
            };
            w.write("/vicon/odom", t, &as_odometry).unwrap();
            // The same truth as a tf edge map → base_link (a localization stack's way).
            let edge = msgs::TransformStamped {
                header: p.header.clone(),
                child_frame_id: "base_link".into(),
                transform: msgs::Transform {
                    translation: p.pose.position,
                    rotation: p.pose.orientation,
                },
            };
            w.write(
                "/tf",
                t,
                &msgs::TfMessage {
                    transforms: vec![edge],
                },
            )
            .unwrap();
        }
    })
    .unwrap();
    w.finish().unwrap();
}

/// `magsim score --json`'s ATE of `estimate` against `log`, read through `profile`
/// if one is given.
fn ate_m(log: &Path, estimate: &Path, profile: Option<&Path>) -> f64 {
    let extra = match profile {
        Some(profile) => vec!["--profile", s(profile)],
        None => vec![],
    };
    common::score_json(log, estimate, &extra)["ate_m"]
        .as_f64()
        .unwrap()
}

#[test]
fn another_layout_runs_through_inspect_estimate_and_score_with_a_profile() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    magsim(&[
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
    magsim(&[
        "map",
        "--truth",
        "--resolution",
        "0.25",
        "--out",
        s(&p("map.mcap")),
    ]);
    rewrite(&p("run.mcap"), &p("bag.mcap"), Layout::TopicPerSensor);

    let inspected = magsim(&["inspect", "--log", s(&p("bag.mcap"))]);
    let text = String::from_utf8(inspected.stdout).unwrap();
    for expected in [
        "/sensors/mag_array/a",
        "tf /tf_static: base_link → board",
        "tf /tf_static: board → mag_h",
        "/wheel/odom",
        "30.00",
    ] {
        assert!(text.contains(expected), "inspect lists {expected}:\n{text}");
    }
    std::fs::write(p("profile.toml"), &text).unwrap();
    let profile = estimator::log::InputProfile::from_file(&p("profile.toml")).unwrap();
    assert_eq!(profile.magnetometers.len(), 8);
    assert_eq!(profile.odometry_topic, "/wheel/odom");
    assert_eq!(profile.ground_truth.topic, "/vicon/pose");
    assert_eq!(profile.magnetometers[7].frame_id.as_deref(), Some("mag_h"));

    // The bag, read through the profile, places the sensors where the log has them.
    let options = estimator::log::ReadOptions {
        profile: Some(std::sync::Arc::new(profile)),
        ..Default::default()
    };
    let original = estimator::log::read_robot_input(&p("run.mcap")).unwrap();
    let bag = estimator::log::read_robot_input_with(&p("bag.mcap"), &options).unwrap();
    assert_eq!(bag.frames.len(), original.frames.len());
    for (a, b) in original.sensors.iter().zip(&bag.sensors) {
        let d = (a.base_from_sensor.inverse() * b.base_from_sensor).to_homogeneous()
            - nalgebra::Matrix4::identity();
        assert!(d.abs().max() < 1e-9, "{}: chain composed", b.frame_id);
    }
    magsim(&[
        "estimate",
        "--log",
        s(&p("run.mcap")),
        "--map",
        s(&p("map.mcap")),
        "--out",
        s(&p("run.est.mcap")),
    ]);
    magsim(&[
        "estimate",
        "--log",
        s(&p("bag.mcap")),
        "--map",
        s(&p("map.mcap")),
        "--profile",
        s(&p("profile.toml")),
        "--out",
        s(&p("bag.est.mcap")),
    ]);
    let before = ate_m(&p("run.mcap"), &p("run.est.mcap"), None);
    let after = ate_m(&p("bag.mcap"), &p("bag.est.mcap"), Some(&p("profile.toml")));
    // The truth taken from the tf edge map → base_link instead scores the same.
    let mut tf_truth = estimator::log::InputProfile::from_file(&p("profile.toml")).unwrap();
    tf_truth.ground_truth.tf_parent = Some("map".into());
    tf_truth.ground_truth.tf_child = Some("base_link".into());
    std::fs::write(p("tf_truth.toml"), tf_truth.to_text()).unwrap();
    let via_tf = ate_m(
        &p("bag.mcap"),
        &p("bag.est.mcap"),
        Some(&p("tf_truth.toml")),
    );
    assert!(
        (via_tf - after).abs() < 1e-9,
        "truth on tf: {via_tf} vs {after}"
    );
    // And from the same poses as nav_msgs/Odometry (the type is the channel's).
    let mut odometry_truth = estimator::log::InputProfile::from_file(&p("profile.toml")).unwrap();
    odometry_truth.ground_truth.topic = "/vicon/odom".into();
    std::fs::write(p("odom_truth.toml"), odometry_truth.to_text()).unwrap();
    let via_odometry = ate_m(
        &p("bag.mcap"),
        &p("bag.est.mcap"),
        Some(&p("odom_truth.toml")),
    );
    assert!(
        (via_odometry - after).abs() < 1e-9,
        "truth as Odometry: {via_odometry} vs {after}"
    );
    eprintln!("ATE {before:.5} m from the log, {after:.5} m from the bag (30 Hz odometry)");
    // The bag's odometry is the log's resampled at 30 Hz: the same motion, sampled
    // more coarsely, so the estimate may differ a little, not more.
    assert!(
        (after - before).abs() <= 0.10 * before,
        "ATE {after} m through the profile vs {before} m"
    );
}

/// The profile `magsim inspect` suggests for `bag` (from its text output, which
/// must agree with its JSON), written to `out`.
fn suggested(bag: &Path, out: &Path) -> estimator::log::InputProfile {
    let text = String::from_utf8(magsim(&["inspect", "--log", s(bag)]).stdout).unwrap();
    std::fs::write(out, &text).unwrap();
    let profile = estimator::log::InputProfile::from_file(out).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&magsim(&["inspect", "--log", s(bag), "--json"]).stdout).unwrap();
    let from_json: estimator::log::InputProfile =
        serde_json::from_value(json["suggested_profile"].clone()).unwrap();
    assert_eq!(
        from_json, profile,
        "inspect's text and JSON suggest one profile"
    );
    let topics = json["inspection"]["topics"].as_array().unwrap();
    let listed = |topic: &str| topics.iter().any(|t| t["topic"] == topic);
    assert!(profile.magnetometers.iter().all(|m| listed(&m.topic)));
    assert!(profile.arrays.iter().all(|a| listed(&a.topic)));
    profile
}

/// Several sensors on one topic: MagneticField messages told apart by their frame,
/// and one Float32MultiArray per instant. Both read to the readings of the topic
/// per sensor layout (the array's to f32 precision), through the profile
/// `inspect` suggests, and a frame the profile does not list is counted.
#[test]
fn magnetometer_arrays_on_one_topic_read_as_the_sensors_do() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    magsim(&[
        "generate",
        "--seed",
        "8",
        "--duration",
        "5",
        "--quiet",
        "--out",
        s(&p("run.mcap")),
    ]);
    let read = |bag: &Path, profile: &Path| {
        let options = estimator::log::ReadOptions {
            profile: Some(std::sync::Arc::new(
                estimator::log::InputProfile::from_file(profile).unwrap(),
            )),
            ..Default::default()
        };
        estimator::log::read_robot_input_with(bag, &options).unwrap()
    };
    rewrite(&p("run.mcap"), &p("per.mcap"), Layout::TopicPerSensor);
    suggested(&p("per.mcap"), &p("per.toml"));
    let per = read(&p("per.mcap"), &p("per.toml"));
    for (layout, name, tolerance_ut) in [
        (Layout::OneTopic, "one", 1e-9),
        // f32 keeps 24 bits: ~3e-6 of a 60 µT reading.
        (Layout::MultiArray, "multi", 1e-5),
    ] {
        let bag = p(&format!("{name}.mcap"));
        rewrite(&p("run.mcap"), &bag, layout);
        let profile = suggested(&bag, &p(&format!("{name}.toml")));
        assert_eq!(profile.arrays.len(), 1, "{name}: one array suggested");
        assert_eq!(profile.arrays[0].frame_ids.len(), 8);
        if layout == Layout::MultiArray {
            assert_eq!(profile.units, estimator::log::profile::Units::MicroTesla);
        }
        let input = read(&bag, &p(&format!("{name}.toml")));
        assert_eq!(input.frames.len(), per.frames.len(), "{name}");
        assert_eq!(input.sensors.len(), per.sensors.len(), "{name}");
        assert_eq!(input.report.missing_readings, 0, "{name}");
        for (a, b) in per.sensors.iter().zip(&input.sensors) {
            assert_eq!(a.frame_id, b.frame_id);
            assert!(
                (a.base_from_sensor.translation.vector - b.base_from_sensor.translation.vector)
                    .norm()
                    < 1e-12
            );
        }
        for (fa, fb) in per.frames.iter().zip(&input.frames) {
            assert_eq!(fa.t_ns, fb.t_ns, "{name}: stamped alike");
            for (ra, rb) in fa.readings_ut.iter().zip(&fb.readings_ut) {
                let (ra, rb) = (ra.unwrap(), rb.unwrap());
                assert!((ra - rb).abs().max() < tolerance_ut, "{name}: {ra} vs {rb}");
            }
        }
    }
    // A frame the array does not list is skipped and counted, not misplaced.
    let mut short = estimator::log::InputProfile::from_file(&p("one.toml")).unwrap();
    short.arrays[0].frame_ids.pop();
    std::fs::write(p("short.toml"), short.to_text()).unwrap();
    let input = read(&p("one.mcap"), &p("short.toml"));
    assert_eq!(input.sensors.len(), 7);
    assert_eq!(input.report.unknown_frames, per.frames.len() as u64);
    // A MultiArray that does not hold 3 values per listed sensor does not decode.
    let mut wrong = estimator::log::InputProfile::from_file(&p("multi.toml")).unwrap();
    wrong.arrays[0].frame_ids.pop();
    std::fs::write(p("wrong.toml"), wrong.to_text()).unwrap();
    let options = estimator::log::ReadOptions {
        profile: Some(std::sync::Arc::new(wrong)),
        ..Default::default()
    };
    let e = estimator::log::read_robot_input_with(&p("multi.mcap"), &options).unwrap_err();
    assert!(e.to_string().contains("no magnetometer readings"), "{e}");
}

/// `map --survey --profile`: a survey in the other layout maps as the original.
#[test]
fn a_survey_read_through_a_profile_maps_as_the_original() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    // A run of the aisles as the "survey" (any drive maps where it went); ideal
    // sensors, since the bag carries no /truth/calibration for the mapper to use.
    magsim(&[
        "generate",
        "--seed",
        "9",
        "--duration",
        "20",
        "--distortion",
        "identity",
        "--quiet",
        "--out",
        s(&p("survey.mcap")),
    ]);
    rewrite(&p("survey.mcap"), &p("bag.mcap"), Layout::TopicPerSensor);
    suggested(&p("bag.mcap"), &p("bag.toml"));
    let map = |survey: &Path, out: &Path, extra: &[&str]| {
        let mut args = vec![
            "map",
            "--survey",
            s(survey),
            "--model",
            "se-fixed",
            "--holdout-lines",
            "0",
            "--resolution",
            "0.25",
            "--out",
            s(out),
        ];
        args.extend_from_slice(extra);
        magsim(&args);
        estimator::map::GridMap::read(out).unwrap()
    };
    let a = map(&p("survey.mcap"), &p("a.mcap"), &[]);
    let b = map(
        &p("bag.mcap"),
        &p("b.mcap"),
        &["--profile", s(&p("bag.toml"))],
    );
    assert_eq!((a.nx, a.ny), (b.nx, b.ny));
    let worst = a
        .values_ut
        .iter()
        .zip(&b.values_ut)
        .map(|(x, y)| (0..3).map(|k| (x[k] - y[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "maps differ by {worst} µT");
}
