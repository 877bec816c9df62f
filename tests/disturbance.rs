//! The world's disturbances (`[[movers]]`, `[mains]`): a bad mover is refused with
//! its file and line. Their field against magpylib is tests/interop.rs's.

mod common;

#[test]
fn a_mover_route_through_a_rack_is_one_line_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let busy = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/worlds/warehouse-busy.toml"
    ))
    .unwrap();
    // The forklift's aisle moved onto the west block's first row (y 5.9–8.1).
    let bad = busy.replace("[[4.0, 20.0], [43.2, 20.0]]", "[[4.0, 7.0], [43.2, 7.0]]");
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, &bad).unwrap();
    let line = bad
        .lines()
        .position(|l| l == "name = \"forklift\"")
        .unwrap()
        + 1;
    let out = dir.path().join("run.mcap");
    let (ok, _, err) = common::magsim(&[
        "generate",
        "--world",
        path.to_str().unwrap(),
        "--duration",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        err.contains(&format!("bad.toml:{line}: mover 'forklift'")) && err.contains("crosses"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}
