//! `magsim dataset`: the run list, shards and merge, resume, checksums, same spec
//! same bytes, and one-line errors for bad specs. Runs are 1 s of simulated time.

mod common;

use std::collections::BTreeMap;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::Command;

use sha2::{Digest, Sha256};

use common::magsim;

fn ok(args: &[&str]) -> (String, String) {
    let (success, stdout, stderr) = magsim(args);
    assert!(success, "{args:?} failed: {stderr}");
    (stdout, stderr)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// 2 seeds × 2 distortion sets, 1 s each: four runs.
const SMALL: &str = r#"
name = "test-small"
worlds = ["warehouse"]
seeds = [0, 1]
distortions = ["default", "identity"]
noise_ut = [0.2]
duration_s = [1.0]
"#;

fn write_spec(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("spec.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Every file of a folder, hidden ones (temporary files) too, with its bytes.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

fn manifest(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn list(spec: &Path, shard: Option<&str>) -> Vec<String> {
    let mut args = vec!["dataset", "--spec", s(spec), "--list"];
    if let Some(shard) = shard {
        args.extend(["--shard", shard]);
    }
    ok(&args).0.lines().map(String::from).collect()
}

#[test]
fn the_example_spec_parses() {
    let spec = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/dataset-example.toml");
    let runs = list(Path::new(spec), None);
    assert_eq!(runs.len(), 12, "{runs:?}");
    assert_eq!(runs[0], "warehouse-aisles-s0-default-n0.2-d5");
}

#[test]
fn shards_partition_the_run_list() {
    let dir = tempfile::tempdir().unwrap();
    // 2 worlds (one a file) × 2 routes × 3 seeds × 2 distortions = 24 runs.
    std::fs::write(dir.path().join("hall.toml"), sim::world::WAREHOUSE_TOML).unwrap();
    let spec = write_spec(
        dir.path(),
        r#"
name = "partition"
worlds = ["warehouse", "hall.toml"]
routes = ["aisles", "survey"]
seeds = { first = 5, count = 3 }
distortions = ["random", "default"]
"#,
    );
    let all = list(&spec, None);
    assert_eq!(all.len(), 24);
    assert_eq!(
        all[0], "warehouse-aisles-s5-random-n0.2-once",
        "nesting order"
    );
    assert_eq!(all[1], "warehouse-aisles-s5-default-n0.2-once");
    assert_eq!(all[23], "hall-survey-s7-default-n0.2-once");
    for n in [1, 2, 3, 5, 7, 24, 30] {
        let mut seen = BTreeMap::new();
        for i in 1..=n {
            for id in list(&spec, Some(&format!("{i}/{n}"))) {
                let index = all
                    .iter()
                    .position(|a| *a == id)
                    .expect("a run of the spec");
                assert_eq!(index % n, i - 1, "{id} in shard {i}/{n}");
                assert!(seen.insert(id, i).is_none(), "a run in two shards of {n}");
            }
        }
        assert_eq!(seen.len(), all.len(), "every run in a shard of {n}");
    }
}

#[test]
fn shards_merge_to_the_unsharded_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write_spec(dir.path(), SMALL);
    let whole = dir.path().join("whole");
    ok(&["dataset", "--spec", s(&spec), "--out", s(&whole), "--quiet"]);
    let whole_manifest = std::fs::read(whole.join("manifest.json")).unwrap();

    // Three shards into a separate folder, generating every run anew.
    let sharded = dir.path().join("sharded");
    for i in 1..=3 {
        let shard = format!("{i}/3");
        ok(&[
            "dataset",
            "--spec",
            s(&spec),
            "--out",
            s(&sharded),
            "--shard",
            &shard,
        ]);
    }
    let shard_manifests: Vec<PathBuf> = (1..=3)
        .map(|i| sharded.join(format!("manifest-shard-{i}-of-3.json")))
        .collect();
    let merged = sharded.join("manifest.json");
    let mut args = vec!["dataset", "merge", "--check", "--out", s(&merged)];
    args.extend(shard_manifests.iter().map(|p| s(p)));
    ok(&args);
    assert_eq!(
        std::fs::read(&merged).unwrap(),
        whole_manifest,
        "merged = unsharded"
    );
    for (name, bytes) in files(&whole) {
        assert_eq!(files(&sharded)[&name], bytes, "{name}");
    }

    // More shards than runs, in the unsharded folder: nothing to redo, shard 5 empty.
    for i in 1..=5 {
        let shard = format!("{i}/5");
        let (_, stderr) = ok(&[
            "dataset",
            "--spec",
            s(&spec),
            "--out",
            s(&whole),
            "--shard",
            &shard,
        ]);
        assert!(stderr.contains("0 to generate"), "{stderr}");
    }
    let five: Vec<PathBuf> = (1..=5)
        .map(|i| whole.join(format!("manifest-shard-{i}-of-5.json")))
        .collect();
    assert_eq!(manifest(&five[4])["runs"].as_array().unwrap().len(), 0);
    let merged5 = dir.path().join("merged5.json");
    let mut args = vec!["dataset", "merge", "--out", s(&merged5)];
    args.extend(five.iter().map(|p| s(p)));
    ok(&args);
    assert_eq!(std::fs::read(&merged5).unwrap(), whole_manifest);

    // Missing shards are listed; shards of two splittings do not mix.
    let out = dir.path().join("bad.json");
    let (success, _, stderr) = magsim(&[
        "dataset",
        "merge",
        "--out",
        s(&out),
        s(&five[0]),
        s(&five[2]),
    ]);
    assert!(
        !success && stderr.contains("missing shards 2, 4, 5 of 5"),
        "{stderr}"
    );
    let (success, _, stderr) = magsim(&[
        "dataset",
        "merge",
        "--out",
        s(&out),
        s(&five[0]),
        s(&shard_manifests[1]),
    ]);
    assert!(!success && stderr.contains("shard count"), "{stderr}");
    // A shard manifest edited to an impossible shard (N = 0 once divided by zero).
    let zero = dir.path().join("zero.json");
    let mut m = manifest(&five[0]);
    m["shard"]["count"] = 0.into();
    std::fs::write(&zero, serde_json::to_string_pretty(&m).unwrap()).unwrap();
    let (success, _, stderr) = magsim(&["dataset", "merge", "--out", s(&out), s(&zero)]);
    assert!(
        !success
            && stderr.contains("zero.json: shard 1/0 is not a shard")
            && !stderr.contains("panicked"),
        "{stderr}"
    );
    // An interrupted shard (a run missing from its manifest) is not merged.
    let mut m = manifest(&shard_manifests[0]);
    m["runs"].as_array_mut().unwrap().pop();
    std::fs::write(
        &shard_manifests[0],
        serde_json::to_string_pretty(&m).unwrap(),
    )
    .unwrap();
    let mut args = vec!["dataset", "merge", "--out", s(&out)];
    args.extend(shard_manifests.iter().map(|p| s(p)));
    let (success, _, stderr) = magsim(&args);
    assert!(
        !success && stderr.contains("shard 1/3") && stderr.contains("1 of 2 runs"),
        "{stderr}"
    );
    assert!(!out.exists());
}

#[test]
fn manifest_checksums_match_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write_spec(dir.path(), SMALL);
    let out = dir.path().join("d");
    let (_, stderr) = ok(&[
        "dataset",
        "--spec",
        s(&spec),
        "--out",
        s(&out),
        "--jobs",
        "2",
    ]);
    assert_eq!(
        stderr
            .lines()
            .filter(|l| l.contains("s simulated in"))
            .count(),
        4,
        "{stderr}"
    );
    assert!(stderr.contains(s(&out.join("manifest.json"))), "{stderr}");
    let m = manifest(&out.join("manifest.json"));
    assert_eq!(m["spec"]["name"], "test-small");
    assert_eq!(
        m["spec"]["sha256"],
        format!("{:x}", Sha256::digest(SMALL.as_bytes()))
    );
    assert_eq!(m["runs_total"], 4);
    assert!(m["shard"].is_null());
    let runs = m["runs"].as_array().unwrap();
    let ids: Vec<&str> = runs.iter().map(|r| r["id"].as_str().unwrap()).collect();
    assert_eq!(
        ids,
        [
            "warehouse-aisles-s0-default-n0.2-d1",
            "warehouse-aisles-s0-identity-n0.2-d1",
            "warehouse-aisles-s1-default-n0.2-d1",
            "warehouse-aisles-s1-identity-n0.2-d1"
        ]
    );
    for (i, run) in runs.iter().enumerate() {
        let bytes = std::fs::read(out.join(run["file"].as_str().unwrap())).unwrap();
        assert_eq!(run["index"], i);
        assert_eq!(run["sha256"], format!("{:x}", Sha256::digest(&bytes)));
        assert_eq!(run["size_bytes"], bytes.len());
        assert_eq!(run["world"]["name"], "warehouse");
        assert_eq!(
            run["world"]["sha256"],
            format!(
                "{:x}",
                Sha256::digest(sim::world::WAREHOUSE_TOML.as_bytes())
            )
        );
        assert_eq!(run["route"], "aisles");
        assert_eq!(run["duration_s"], 1.0);
        assert_eq!(run["summary"]["frames"], 101);
        assert!(run["summary"]["distance_m"].as_f64().unwrap() > 0.1);
    }
    assert_eq!(runs[2]["seed"], 1);
    assert_eq!(runs[1]["distortion"], "identity");
}

#[test]
fn a_resumed_dataset_redoes_nothing_and_a_damaged_file_is_redone() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write_spec(dir.path(), SMALL);
    let out = dir.path().join("d");
    ok(&["dataset", "--spec", s(&spec), "--out", s(&out), "--quiet"]);
    let before = files(&out);
    let stamps = |dir: &Path| -> BTreeMap<String, (u64, i64, i64)> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap())
            .filter(|e| e.file_name().to_string_lossy().ends_with(".mcap"))
            .map(|e| {
                let m = e.metadata().unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    (m.ino(), m.mtime(), m.mtime_nsec()),
                )
            })
            .collect()
    };
    let stamps_before = stamps(&out);

    let (_, stderr) = ok(&["dataset", "--spec", s(&spec), "--out", s(&out)]);
    assert!(stderr.contains("skipped 4 runs already done"), "{stderr}");
    assert!(
        !stderr.contains("s simulated in"),
        "no run redone: {stderr}"
    );
    assert_eq!(stamps(&out), stamps_before, "no file touched");
    assert_eq!(files(&out), before);

    // A damaged file (same size, one byte changed) is redone, the others are not.
    let damaged = "warehouse-aisles-s1-default-n0.2-d1.mcap";
    let mut bytes = before[damaged].clone();
    bytes[5000] ^= 0xff;
    std::fs::write(out.join(damaged), bytes).unwrap();
    let (_, stderr) = ok(&["dataset", "--spec", s(&spec), "--out", s(&out)]);
    assert!(stderr.contains("skipped 3 runs already done"), "{stderr}");
    assert!(
        stderr.contains("[1/1] warehouse-aisles-s1-default-n0.2-d1:"),
        "{stderr}"
    );
    assert_eq!(files(&out), before, "the same bytes again");

    // A file the manifest does not list is redone.
    std::fs::remove_file(out.join("manifest.json")).unwrap();
    let (_, stderr) = ok(&["dataset", "--spec", s(&spec), "--out", s(&out), "--quiet"]);
    assert!(stderr.contains("skipped 0 runs"), "{stderr}");
    assert_eq!(files(&out), before);
}

#[test]
fn the_same_spec_gives_the_same_bytes_with_one_or_two_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write_spec(dir.path(), SMALL);
    let (one, two) = (dir.path().join("one"), dir.path().join("two"));
    ok(&[
        "dataset",
        "--spec",
        s(&spec),
        "--out",
        s(&one),
        "--jobs",
        "1",
        "--quiet",
    ]);
    ok(&[
        "dataset",
        "--spec",
        s(&spec),
        "--out",
        s(&two),
        "--jobs",
        "2",
        "--quiet",
    ]);
    let (a, b) = (files(&one), files(&two));
    assert_eq!(a.len(), 5, "four logs and the manifest: {:?}", a.keys());
    assert_eq!(a, b);
}

#[test]
fn a_run_has_the_bytes_of_magsim_generate() {
    let dir = tempfile::tempdir().unwrap();
    // A world file and a distortion file, both relative to the spec.
    std::fs::write(dir.path().join("hall.toml"), sim::world::WAREHOUSE_TOML).unwrap();
    let distortion = dir.path().join("cal.toml");
    std::fs::write(
        &distortion,
        magsim_msgs::calibration::file_text(
            (0..8)
                .map(magsim_msgs::mag_frame)
                .collect::<Vec<_>>()
                .iter()
                .map(String::as_str)
                .zip(&sim::sensors::default_distortions(8)),
        ),
    )
    .unwrap();
    let spec = write_spec(
        dir.path(),
        r#"
name = "one"
worlds = ["hall.toml"]
routes = ["survey"]
seeds = [3]
distortions = ["cal.toml"]
noise_ut = [0.3]
duration_s = [1.5]
"#,
    );
    let out = dir.path().join("d");
    ok(&["dataset", "--spec", s(&spec), "--out", s(&out)]);
    let single = dir.path().join("single.mcap");
    ok(&[
        "generate",
        "--world",
        s(&dir.path().join("hall.toml")),
        "--route",
        "survey",
        "--seed",
        "3",
        "--distortion",
        s(&distortion),
        "--noise-ut",
        "0.3",
        "--duration",
        "1.5",
        "--quiet",
        "--out",
        s(&single),
    ]);
    let run = out.join("hall-survey-s3-cal-n0.3-d1.5.mcap");
    assert_eq!(
        std::fs::read(&run).unwrap(),
        std::fs::read(&single).unwrap()
    );
    let log = common::read_log(&run);
    assert_eq!(log.metadata["magsim"]["seed"], "3");
    let m = manifest(&out.join("manifest.json"));
    assert_eq!(m["runs"][0]["world"]["file"], "hall.toml");
    assert_eq!(m["runs"][0]["distortion"], "cal.toml");
    assert_eq!(
        m["runs"][0]["distortion_sha256"],
        format!("{:x}", Sha256::digest(std::fs::read(&distortion).unwrap()))
    );
}

#[test]
fn bad_specs_fail_with_one_line_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let base = "name = \"bad\"\nworlds = [\"warehouse\"]\nseeds = [0]\n";
    let cases: &[(&str, &[&str])] = &[
        ("colour = 3\n", &["spec.toml:4", "unknown field `colour`"]),
        ("noise_ut = []\n", &["spec.toml:4", "noise_ut: empty list"]),
        (
            "duration_s = [1.0, 2.0, 1.0]\n",
            &["spec.toml:4", "'1' appears twice"],
        ),
        ("duration_s = [-1.0]\n", &["spec.toml:4", "positive"]),
        ("duration_s = [1e9]\n", &["spec.toml:4", "at most 86400 s"]),
        ("noise_ut = [\"x\"]\n", &["spec.toml:4", "f64"]),
        (
            "routes = [\"nowhere\"]\n",
            &["spec.toml:4", "unknown route 'nowhere'"],
        ),
        (
            "distortions = [\"no-such.toml\"]\n",
            &["spec.toml:4", "no-such.toml"],
        ),
    ];
    for (extra, needles) in cases {
        fails_on(dir.path(), &format!("{base}{extra}"), needles, &out);
    }
    fails_on(
        dir.path(),
        "name = \"bad\"\nworlds = [\"warehouse\", \"gone.toml\"]\nseeds = [0]\n",
        &["spec.toml:2", "gone.toml"],
        &out,
    );
    fails_on(
        dir.path(),
        "name = \"bad\"\nworlds = [\"warehouse\"]\nseeds = [1, -2]\n",
        &["spec.toml:3", "seeds"],
        &out,
    );
    fails_on(
        dir.path(),
        "name = \"bad\"\nworlds = [\"warehouse\"]\nseeds = { first = 0, count = 0 }\n",
        &["spec.toml:3", "count"],
        &out,
    );
    fails_on(
        dir.path(),
        "worlds = [\"warehouse\"]\nseeds = [0]\n",
        &["spec.toml", "name"],
        &out,
    );

    let (success, _, stderr) = magsim(&["dataset", "--spec", "/no/spec.toml", "--out", s(&out)]);
    assert!(!success && stderr.contains("/no/spec.toml"), "{stderr}");
    for bad in ["0/4", "5/4", "2", "a/b"] {
        let (success, _, stderr) =
            magsim(&["dataset", "--spec", "x", "--out", "y", "--shard", bad]);
        assert!(!success && stderr.contains("--shard"), "{bad}: {stderr}");
    }
    assert!(!out.exists(), "nothing written");
}

fn fails_on(dir: &Path, spec_text: &str, needles: &[&str], out: &Path) {
    let spec = write_spec(dir, spec_text);
    let (success, _, stderr) = magsim(&["dataset", "--spec", s(&spec), "--out", s(out)]);
    assert!(!success, "{spec_text} must fail");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let lines: Vec<_> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line: {stderr}");
    assert!(lines[0].starts_with("magsim: error: "), "{stderr}");
    for n in needles {
        assert!(lines[0].contains(n), "'{n}' in: {stderr}");
    }
}

#[test]
fn an_interrupted_dataset_keeps_its_finished_runs() {
    let dir = tempfile::tempdir().unwrap();
    let head = "name = \"long\"\nworlds = [\"warehouse\"]\nseeds = [0]\n";
    let spec = write_spec(dir.path(), &format!("{head}duration_s = [1.0, 80000.0]\n"));
    let out = dir.path().join("d");
    let mut child = Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args([
            "dataset",
            "--spec",
            s(&spec),
            "--out",
            s(&out),
            "--jobs",
            "1",
        ])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Interrupt once the first run is in the manifest and the second one is under way.
    let started = std::time::Instant::now();
    let under_way = || {
        let names: Vec<String> = std::fs::read_dir(&out)
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        names.iter().any(|n| n.contains("d80000.mcap.partial"))
    };
    while !under_way() && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(200));
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    assert!(!child.wait().unwrap().success());
    let left: Vec<String> = files(&out).into_keys().collect();
    assert_eq!(
        left,
        ["manifest.json", "warehouse-aisles-s0-default-n0.2-d1.mcap"]
    );
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains("partial")));
    assert_eq!(
        manifest(&out.join("manifest.json"))["runs"]
            .as_array()
            .unwrap()
            .len(),
        1
    );

    // The finished run serves a changed spec that still lists it.
    let spec = write_spec(dir.path(), &format!("{head}duration_s = [1.0]\n"));
    let (_, stderr) = ok(&["dataset", "--spec", s(&spec), "--out", s(&out)]);
    assert!(
        stderr.contains("skipped 1 run already done, 0 to generate"),
        "{stderr}"
    );
}
