//! Interoperability: a log read by the Python `mcap` + `mcap-ros2-support`
//! packages, and the truth field recomputed by `magpylib` from `magsim sources`
//! (tests/python/check_log.py). Needs `pip install -r tests/python/requirements.txt`
//! (`.ci/run` does it); set MAGSIM_SKIP_PYTHON=1 to skip on a machine without them.

use std::process::Command;

#[test]
fn python_tools_decode_the_log_and_magpylib_agrees_with_the_truth_field() {
    if std::env::var_os("MAGSIM_SKIP_PYTHON").is_some() {
        eprintln!("MAGSIM_SKIP_PYTHON set: skipped");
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
    if std::env::var_os("MAGSIM_SKIP_PYTHON").is_some() {
        eprintln!("MAGSIM_SKIP_PYTHON set: skipped");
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
