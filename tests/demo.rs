//! `magsim demo` end to end on a short run: the table on stdout, the report's
//! pictures, a Foxglove view that decodes with the log contract's types and with
//! the Python `mcap-ros2-support` reader (tests/python/check_view.py; skipped with
//! MAGSIM_SKIP_PYTHON=1), and every log it says it wrote.

mod common;

use std::process::Command;

use magsim_msgs as msgs;

#[test]
fn demo_writes_its_table_pictures_view_and_logs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args(["demo", "--duration", "30", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{stderr}");
    for needle in ["Table I", "Table II", "| roslac |", "| rbpf |", "| pf |"] {
        assert!(stdout.contains(needle), "stdout has {needle}: {stdout}");
    }
    assert!(stderr.contains("Everything is in"), "{stderr}");
    for name in [
        "trajectories.png",
        "calibration.png",
        "error.png",
        "localizability.png",
        "route_information.png",
        "calibration_excitation.png",
    ] {
        let bytes = std::fs::read(out.join("report").join(name)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name}");
    }
    let layout: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report/foxglove_layout.json")).unwrap())
            .unwrap();
    assert!(layout["configById"].is_object() && layout["layout"].is_object());
    // Six estimate logs, and the table's rows for them.
    let rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("report/table.json")).unwrap()).unwrap();
    assert_eq!(rows.len(), 6);
    for method in ["roslac", "pf", "rbpf"] {
        for input in ["raw", "pcal"] {
            let est = out.join(format!("logs/estimate_{method}_{input}.mcap"));
            let log = common::read_log(&est);
            assert!(
                log.topics[msgs::topics::ESTIMATE_POSE].len() > 2000,
                "{method} {input}"
            );
        }
    }
    // The view: every topic the layout uses decodes as its schema says.
    let view = common::read_log(&out.join("report/view.mcap"));
    let grid: Vec<(u64, msgs::OccupancyGrid)> = common::decode_all(&view, "/map/field");
    let g = &grid[0].1;
    assert_eq!(g.data.len(), (g.info.width * g.info.height) as usize);
    assert!(g.data.iter().all(|&v| (0..=100).contains(&v)));
    let error: Vec<(u64, msgs::TrajectoryError)> = common::decode_all(&view, "/score/error");
    assert!(error.len() > 200 && error.iter().all(|(_, e)| e.roslac_m.is_finite()));
    let path: Vec<(u64, msgs::Path)> = common::decode_all(&view, "/estimate/roslac/path");
    assert!(path.last().unwrap().1.poses.len() > 20);
    let diag: Vec<(u64, msgs::EstimatorDiagnostics)> =
        common::decode_all(&view, "/estimate/roslac/diagnostics");
    assert!(diag
        .iter()
        .all(|(_, d)| d.gradient_ut_per_m.0[0].is_finite()));
    for topic in [
        "/ground_truth/pose",
        "/estimate/pf/pose",
        "/estimate/rbpf/pose",
    ] {
        let poses: Vec<(u64, msgs::PoseStamped)> = common::decode_all(&view, topic);
        assert!(poses.len() > 200, "{topic}");
    }
    if std::env::var_os("MAGSIM_SKIP_PYTHON").is_none() {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/check_view.py");
        let o = Command::new("python3")
            .args([
                script,
                out.join("report/view.mcap").to_str().unwrap(),
                out.join("logs/estimate_roslac_raw.mcap").to_str().unwrap(),
            ])
            .output()
            .unwrap();
        let text =
            String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
        assert!(
            o.status.success() && text.contains("decoded view"),
            "check_view.py: {text}"
        );
    }
}
