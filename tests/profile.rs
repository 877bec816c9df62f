//! A log in another robot's layout, read through an input profile: a generated run
//! rewritten the way another robot's bag would hold it — magnetometers on
//! `/sensors/mag_array/<name>` in frames `mag_<name>` hung off a `board` frame
//! (`base_link → board → mag_<name>` on `/tf_static`), wheel odometry at 30 Hz on
//! `/wheel/odom`, ground truth on `/vicon/pose` and as the tf edge `map →
//! base_link` on `/tf` — goes through `magsim inspect`
//! (whose suggested profile is used as it is), `estimate --profile` and `score
//! --profile`, and estimates as the original log does.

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

/// Rewrite `log` into the other layout (see the file doc).
fn rewrite(log: &Path, out: &Path) {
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
            w.write(&format!("/sensors/mag_array/{}", NAMES[i]), t, &m)
                .unwrap();
        } else if topic == "/ground_truth/pose" {
            let p = msgs::decode::<msgs::PoseStamped>(data).unwrap();
            w.write("/vicon/pose", t, &p).unwrap();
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

fn ate_m(out: &Output) -> f64 {
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["ate_m"].as_f64().unwrap()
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
    rewrite(&p("run.mcap"), &p("bag.mcap"));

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
    let before = ate_m(&magsim(&[
        "score",
        "--log",
        s(&p("run.mcap")),
        "--estimate",
        s(&p("run.est.mcap")),
        "--json",
    ]));
    let after = ate_m(&magsim(&[
        "score",
        "--log",
        s(&p("bag.mcap")),
        "--profile",
        s(&p("profile.toml")),
        "--estimate",
        s(&p("bag.est.mcap")),
        "--json",
    ]));
    // The truth taken from the tf edge map → base_link instead scores the same.
    let mut tf_truth = estimator::log::InputProfile::from_file(&p("profile.toml")).unwrap();
    tf_truth.ground_truth.tf_parent = Some("map".into());
    tf_truth.ground_truth.tf_child = Some("base_link".into());
    std::fs::write(p("tf_truth.toml"), tf_truth.to_text()).unwrap();
    let via_tf = ate_m(&magsim(&[
        "score",
        "--log",
        s(&p("bag.mcap")),
        "--profile",
        s(&p("tf_truth.toml")),
        "--estimate",
        s(&p("bag.est.mcap")),
        "--json",
    ]));
    assert!(
        (via_tf - after).abs() < 1e-9,
        "truth on tf: {via_tf} vs {after}"
    );
    eprintln!("ATE {before:.5} m from the log, {after:.5} m from the bag (30 Hz odometry)");
    // The bag's odometry is the log's resampled at 30 Hz: the same motion, sampled
    // more coarsely, so the estimate may differ a little, not more.
    assert!(
        (after - before).abs() <= 0.10 * before,
        "ATE {after} m through the profile vs {before} m"
    );
}
