use super::*;

fn log_with_extrinsic(rotation: msgs::Quaternion) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    let schema = w
        .add_schema("tf2_msgs/msg/TFMessage", "ros2msg", b"")
        .unwrap();
    let tf = w
        .add_channel(schema, msgs::topics::TF_STATIC, "cdr", &BTreeMap::new())
        .unwrap();
    let message = msgs::TfMessage {
        transforms: vec![msgs::TransformStamped {
            header: msgs::Header {
                frame_id: "base_link".into(),
                ..Default::default()
            },
            child_frame_id: "mag_0".into(),
            transform: msgs::Transform {
                rotation,
                ..Default::default()
            },
        }],
    };
    let header = mcap::records::MessageHeader {
        channel_id: tf,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&header, &msgs::encode(&message))
        .unwrap();
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// A zero quaternion on /tf_static gave a NaN extrinsic that went on into the
/// localizers (fuzz `log`): it is now one clear error naming the frame.
#[test]
fn a_zero_quaternion_extrinsic_is_an_error_naming_the_frame() {
    let zero = msgs::Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 0.0,
    };
    let e = read_robot_input_bytes(&log_with_extrinsic(zero))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("<input>: the extrinsic base_link → mag_0") && e.contains("not a rigid"),
        "{e}"
    );
    // A valid one gets past the extrinsics to the next thing missing.
    let e = read_robot_input_bytes(&log_with_extrinsic(msgs::Quaternion::default()))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no wheel odometry"), "{e}");
}

/// A record declaring close to 1 GiB made the reader zero-fill that much before
/// finding the 16 KB file's end: a second and a gigabyte per input (fuzz `log`,
/// a hang). The limit now follows the input's size and reads go in 1 MiB blocks.
#[test]
fn a_record_longer_than_the_log_fails_without_reading_for_it() {
    assert!(record_length_limit(16_000) < (65 << 20));
    let mut bytes = log_with_extrinsic(msgs::Quaternion::default());
    // Rewrite the header record's length (after the 8-byte magic and opcode).
    bytes[9..17].copy_from_slice(&((1u64 << 30) - 1).to_le_bytes());
    let start = std::time::Instant::now();
    let peak_before = start.elapsed();
    assert!(read_robot_input_bytes(&bytes).is_err());
    assert!(start.elapsed() - peak_before < std::time::Duration::from_secs(1));
}

/// `/tf_static` with each sensor frame a child of `base_link` at the identity.
fn write_identity_extrinsics(w: &mut msgs::LogWriter, frames: &[&str]) {
    let tf = msgs::TfMessage {
        transforms: frames
            .iter()
            .map(|f| msgs::TransformStamped {
                header: msgs::Header {
                    frame_id: "base_link".into(),
                    ..Default::default()
                },
                child_frame_id: (*f).into(),
                transform: msgs::Transform::default(),
            })
            .collect(),
    };
    w.write(msgs::topics::TF_STATIC, 0, &tf).unwrap();
}

/// A message of the wrong type on an expected topic was decoded as the contract's
/// type (garbage, or counted as undecodable at best); readings going back in
/// time and duplicated stamps were silently reordered and overwritten. Each is
/// now counted in the report, and the reading kept is the first.
#[test]
fn wrong_types_time_going_back_and_duplicates_are_counted() {
    let path =
        std::env::temp_dir().join(format!("magsim-log-anomalies-{}.mcap", std::process::id()));
    let mut w = msgs::LogWriter::create(&path).unwrap();
    write_identity_extrinsics(&mut w, &["mag_0", "mag_1"]);
    let reading = |x: f64| msgs::MagneticField {
        magnetic_field: msgs::Vector3 {
            x,
            y: 0.0,
            z: -4e-5,
        },
        ..Default::default()
    };
    let ms = 1_000_000u64;
    for (t, x) in [(10, 1e-5), (20, 2e-5), (20, 9e-5), (15, 1.5e-5), (30, 3e-5)] {
        w.write("/mag/0", t * ms, &reading(x)).unwrap();
    }
    // mag_1's readings arrive as odometry messages: the wrong type.
    for t in [10, 20, 30] {
        w.write("/mag/1", t * ms, &msgs::Odometry::default())
            .unwrap();
    }
    for t in [0, 20, 20, 40] {
        w.write(msgs::topics::ODOM, t * ms, &msgs::Odometry::default())
            .unwrap();
    }
    w.finish().unwrap();
    let input = read_robot_input(&path).unwrap();
    std::fs::remove_file(&path).ok();
    let r = &input.report;
    assert_eq!(
        (r.wrong_schema, r.out_of_order, r.duplicated),
        (3, 1, 2),
        "{r:?}"
    );
    let t: Vec<u64> = input.frames.iter().map(|f| f.t_ns / ms).collect();
    assert_eq!(t, [10, 15, 20, 30], "readings in time order");
    let at_20 = input.frames[2].readings_ut[0].unwrap();
    assert!(
        (at_20.x - 20.0).abs() < 1e-9,
        "the first reading at 20 ms kept: {at_20}"
    );
    assert!(input.frames.iter().all(|f| f.readings_ut[1].is_none()));
    assert_eq!(input.odometry.len(), 3);
    assert!(r
        .anomalies()
        .unwrap()
        .contains("3 messages of the wrong message type"));
}

/// Frames were grouped by exact log time: a recorder's latency (log time =
/// stamp + 0–3 ms) and sensors sampled 0.5 ms apart split every instant into one
/// frame per sensor. Readings are now placed by header stamp, grouped within half
/// the period, and a dropped reading is one missing slot, not a split frame.
#[test]
fn readings_are_grouped_by_stamp_within_half_a_period() {
    let path = std::env::temp_dir().join(format!("magsim-log-stamps-{}.mcap", std::process::id()));
    let mut w = msgs::LogWriter::create(&path).unwrap();
    let frames = ["mag_0", "mag_1", "mag_2"];
    write_identity_extrinsics(&mut w, &frames);
    let (period, skew, ms) = (10_000_000u64, 500_000u64, 1_000_000u64);
    let dropped = (4usize, 1usize);
    for k in 1..=20usize {
        for (i, frame_id) in frames.iter().enumerate() {
            if (k, i) == dropped {
                continue;
            }
            let stamp = k as u64 * period + i as u64 * skew;
            let m = msgs::MagneticField {
                header: msgs::Header {
                    stamp: msgs::Time::from_nanos(stamp),
                    frame_id: (*frame_id).into(),
                },
                magnetic_field: msgs::Vector3 {
                    x: k as f64 * 1e-6,
                    y: 0.0,
                    z: 0.0,
                },
                ..Default::default()
            };
            // Latency differing per message (0–3 ms), written in log-time order.
            let latency = ((k * 7 + i * 3) % 4) as u64 * ms;
            w.write(&format!("/mag/{i}"), stamp + latency, &m).unwrap();
        }
    }
    for k in 0..12u64 {
        let mut o = msgs::Odometry::default();
        o.header.stamp = msgs::Time::from_nanos(k * 2 * period + 3 * ms);
        o.pose.pose.position.x = k as f64;
        w.write(msgs::topics::ODOM, k * 2 * period + 5 * ms, &o)
            .unwrap();
    }
    w.finish().unwrap();
    let input = read_robot_input(&path).unwrap();
    // A tolerance below the skew splits the frames again, as asked.
    let narrow = ReadOptions {
        frame_tolerance_ns: Some(skew / 2),
        ..Default::default()
    };
    let split = read_robot_input_with(&path, &narrow).unwrap();
    let own = ReadOptions {
        own_stamps: true,
        ..Default::default()
    };
    let own = read_robot_input_with(&path, &own).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(split.frames.len(), 59);
    // At own stamps every reading is a frame at its stamp; the empty slots are
    // other instants', and the one drop is found in sensor 1's stamps and
    // reported at its next reading.
    assert_eq!(own.frames.len(), 59);
    assert_eq!(own.report.missing_readings, 1);
    let after_drop = (dropped.0 as u64 + 1) * period + dropped.1 as u64 * skew;
    for f in &own.frames {
        assert_eq!(f.readings_ut.iter().flatten().count(), 1);
        assert_eq!(
            f.skipped,
            u32::from(f.t_ns == after_drop),
            "frame at {}",
            f.t_ns
        );
    }
    let r = &input.report;
    assert_eq!(input.frames.len(), 20, "one frame per instant");
    assert_eq!(r.frame_tolerance_ns, period / 2);
    assert_eq!(
        (r.missing_readings, r.duplicated, r.out_of_order),
        (1, 0, 0)
    );
    for (k, f) in input.frames.iter().enumerate() {
        let k = k + 1;
        let present = f.readings_ut.iter().flatten().count();
        // The mean stamp; with sensor 1 dropped, the mean of sensors 0 and 2.
        let expected_t = k as u64 * period + skew;
        assert_eq!(f.t_ns, expected_t, "frame {k} at its readings' mean stamp");
        assert_eq!(present, if k == dropped.0 { 2 } else { 3 });
        assert_eq!(f.skipped as usize, 3 - present);
        assert!(f
            .readings_ut
            .iter()
            .flatten()
            .all(|b| (b.x - k as f64).abs() < 1e-9));
    }
    assert_eq!(
        input.odometry[1].t_ns,
        2 * period + 3 * ms,
        "odometry by stamp"
    );
}

/// Truth was matched by exact stamp: it is interpolated between its stamps, and
/// nothing is made up outside them.
#[test]
fn truth_is_interpolated_inside_its_span_only() {
    let mut truth = Truth::default();
    let yaw = |a: f64| nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, a);
    truth.poses.insert(
        100,
        Isometry3::from_parts(nalgebra::Translation3::new(0.0, 0.0, 0.0), yaw(0.0)),
    );
    truth.poses.insert(
        200,
        Isometry3::from_parts(nalgebra::Translation3::new(2.0, 0.0, 0.0), yaw(1.0)),
    );
    let mid = truth.pose_at(150).unwrap();
    assert!((mid.translation.x - 1.0).abs() < 1e-12);
    assert!((mid.rotation.euler_angles().2 - 0.5).abs() < 1e-12);
    assert_eq!(truth.pose_at(200).unwrap().translation.x, 2.0);
    assert!(truth.pose_at(99).is_none() && truth.pose_at(201).is_none());
}
