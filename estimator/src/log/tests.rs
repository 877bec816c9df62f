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

/// A message of the wrong type on an expected topic was decoded as the contract's
/// type (garbage, or counted as undecodable at best); readings going back in
/// time and duplicated stamps were silently reordered and overwritten. Each is
/// now counted in the report, and the reading kept is the first.
#[test]
fn wrong_types_time_going_back_and_duplicates_are_counted() {
    let path =
        std::env::temp_dir().join(format!("magsim-log-anomalies-{}.mcap", std::process::id()));
    let mut w = msgs::LogWriter::create(&path).unwrap();
    let tf = msgs::TfMessage {
        transforms: ["mag_0", "mag_1"]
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
