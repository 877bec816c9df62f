//! Interoperability: a log read by the Python `mcap` + `mcap-ros2-support`
//! packages, and the truth field recomputed by `magpylib` from `magsim sources`
//! (tests/python/check_log.py). Needs `pip install -r tests/python/requirements.txt`
//! (`.ci/run` does it); set MAGSIM_SKIP_PYTHON=1 to skip on a machine without them.

use std::process::Command;

mod common;

#[test]
fn python_tools_decode_the_log_and_magpylib_agrees_with_the_truth_field() {
    if common::python_skipped() {
        return;
    }
    let have = Command::new("python3")
        .args(["-c", "import mcap, mcap_ros2, magpylib, numpy"])
        .status();
    assert!(
        have.is_ok_and(|s| s.success()),
        "python3 with mcap, mcap-ros2-support, magpylib and numpy is needed: pip install -r tests/python/requirements.txt (or set MAGSIM_SKIP_PYTHON=1)"
    );
    let dir = tempfile::tempdir().unwrap();
    let (log, sources) = (dir.path().join("run.mcap"), dir.path().join("sources.json"));
    let world = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/warehouse.toml");
    let bin = env!("CARGO_BIN_EXE_magsim");
    let run = |args: &[&str]| {
        let out = Command::new(bin).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&[
        "generate",
        "--world",
        world,
        "--duration",
        "20",
        "--distortion",
        "random",
        "--seed",
        "5",
        "--out",
        log.to_str().unwrap(),
    ]);
    run(&[
        "sources",
        "--world",
        world,
        "--out",
        sources.to_str().unwrap(),
    ]);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_log.py");
    let out = Command::new("python3")
        .args([
            script,
            log.to_str().unwrap(),
            sources.to_str().unwrap(),
            "--every",
            "100",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "check_log.py failed");
    assert!(stdout.contains("decoded all") && stdout.contains("magpylib"));
}

/// The movers' and the mains' field (`/truth/disturbance/<i>`) against magpylib at
/// sampled instants (tests/python/check_disturbance.py re-implements the movers'
/// kinematics from their documentation).
#[test]
fn magpylib_agrees_with_the_disturbance_truth() {
    if common::python_skipped() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("busy.mcap");
    let world = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/warehouse-busy.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args([
            "generate",
            "--world",
            world,
            "--duration",
            "12",
            "--seed",
            "3",
            "--quiet",
        ])
        .arg("--out")
        .arg(&log)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/check_disturbance.py"
    );
    let out = Command::new("python3")
        .arg(script)
        .arg(&log)
        .arg(world)
        .args(["--every", "25"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}");
    assert!(
        out.status.success(),
        "check_disturbance.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("magpylib agrees"));
}

/// A `std_msgs/Float32MultiArray` magnetometer array encoded by
/// `mcap-ros2-support` (tests/python/write_mag_array.py) decodes in magsim as it
/// was written: its data offset skipped, 3 values per sensor, the field's size.
#[test]
fn a_multi_array_written_by_mcap_ros2_decodes_as_written() {
    if common::python_skipped() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("array.mcap");
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/write_mag_array.py"
    );
    let out = Command::new("python3")
        .args([script, log.to_str().unwrap()])
        .output()
        .expect("python3 (pip install -r tests/python/requirements.txt)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let inspection = estimator::log::inspect::inspect(&log).unwrap();
    let t = &inspection.topics[0];
    assert_eq!(t.schema, "std_msgs/msg/Float32MultiArray");
    assert_eq!((t.messages, t.values_per_message), (10, Some(6)));
    let norm = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let (a, b) = (norm([20.0, 0.0, -44.0]), norm([21.0, 1.0, -43.0]));
    // Ten rows of each norm: the median is the upper middle one, `a` (the leading
    // values, if the offset were not skipped, would make the summary differ).
    let median = t.median_field_norm.unwrap();
    assert!((median - a).abs() < 1e-4 && b < a, "{median}");
    assert!((t.rate_hz.unwrap() - 100.0).abs() < 1e-9);
    // And every message's values, decoded, are the ones written.
    let mut decoded = 0;
    estimator::log::read_messages(&log, |_, _, data| {
        let m = magsim_msgs::decode::<magsim_msgs::Float32MultiArray>(data).unwrap();
        assert_eq!(m.layout.data_offset, 3);
        assert_eq!(
            (
                m.layout.dim.len(),
                m.layout.dim[0].size,
                m.layout.dim[1].stride
            ),
            (2, 2, 3)
        );
        assert_eq!(&m.data[3..], &[20.0, 0.0, -44.0, 21.0, 1.0, -43.0]);
        decoded += 1;
    })
    .unwrap();
    assert_eq!(decoded, 10);
}
