//! The program's contract on bad input: one clear line naming the file (and the
//! line for a parse error), a non-zero exit, no panic, no output file.

mod common;

use std::path::Path;
use std::process::Command;

use common::magsim;

fn world_path() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/warehouse.toml").to_string()
}

/// Run `args`, expect failure with one `magsim: error:` line containing `needles`,
/// and no file at `out`.
fn fails(args: &[&str], needles: &[&str], out: &Path) {
    let (ok, _, stderr) = magsim(args);
    assert!(!ok, "{args:?} must fail");
    assert!(!stderr.contains("panicked"), "no panic: {stderr}");
    let lines: Vec<_> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line: {stderr}");
    assert!(lines[0].starts_with("magsim: error: "), "{stderr}");
    for n in needles {
        assert!(lines[0].contains(n), "'{n}' in: {stderr}");
    }
    assert!(!out.exists(), "no output file");
    let Ok(entries) = std::fs::read_dir(out.parent().unwrap()) else {
        return;
    };
    let leftovers: Vec<_> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "no temporary file left");
}

#[test]
fn bad_inputs_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mcap");
    let out_s = out.to_str().unwrap();
    let world = world_path();

    fails(
        &["generate", "--world", "/no/such/world.toml", "--out", out_s],
        &["/no/such/world.toml"],
        &out,
    );

    let malformed = dir.path().join("malformed.toml");
    std::fs::write(
        &malformed,
        "name = \"x\"\nsize_m = [45.0, 40.0]\n[earth]\nfield_ut = [1.0, oops]\n",
    )
    .unwrap();
    fails(
        &[
            "generate",
            "--world",
            malformed.to_str().unwrap(),
            "--out",
            out_s,
        ],
        &["malformed.toml:4"],
        &out,
    );

    let unknown_key = dir.path().join("unknown.toml");
    std::fs::write(
        &unknown_key,
        sim::world::WAREHOUSE_TOML
            .replace("wall_height_m = 3.0", "wall_height_m = 3.0\nwal_colour = 2"),
    )
    .unwrap();
    fails(
        &[
            "generate",
            "--world",
            unknown_key.to_str().unwrap(),
            "--out",
            out_s,
        ],
        &["unknown.toml:", "wal_colour"],
        &out,
    );

    let blocked = dir.path().join("blocked.toml");
    std::fs::write(&blocked, sim::world::WAREHOUSE_TOML.replace("[[routes]]\n# Through every aisle", "[[routes]]\nname = \"bad\"\nkind = \"localization\"\nwaypoints_m = [[4.0, 9.6], [4.0, 7.0], [20.0, 7.0]]\n\n[[routes]]\n# Through every aisle")).unwrap();
    fails(
        &[
            "generate",
            "--world",
            blocked.to_str().unwrap(),
            "--out",
            out_s,
        ],
        &["blocked.toml", "route 'bad'"],
        &out,
    );

    let urdf = dir.path().join("robot.urdf");
    std::fs::write(&urdf, "<robot name='x'><link name='base_link'>").unwrap();
    fails(
        &[
            "generate",
            "--world",
            &world,
            "--robot",
            urdf.to_str().unwrap(),
            "--out",
            out_s,
        ],
        &["robot.urdf:1"],
        &out,
    );
    fails(
        &[
            "generate",
            "--world",
            &world,
            "--robot",
            "/no/robot.urdf",
            "--out",
            out_s,
        ],
        &["/no/robot.urdf"],
        &out,
    );

    fails(
        &[
            "generate", "--world", &world, "--route", "nowhere", "--out", out_s,
        ],
        &["unknown route 'nowhere'", "aisles", "survey"],
        &out,
    );
    fails(
        &[
            "generate",
            "--world",
            &world,
            "--duration",
            "-5",
            "--out",
            out_s,
        ],
        &["--duration", "-5"],
        &out,
    );
    fails(
        &[
            "generate",
            "--world",
            &world,
            "--noise-ut",
            "-0.1",
            "--out",
            out_s,
        ],
        &["--noise-ut"],
        &out,
    );
    fails(
        &[
            "generate",
            "--world",
            &world,
            "--distortion",
            "/no/distortion.toml",
            "--duration",
            "1",
            "--out",
            out_s,
        ],
        &["/no/distortion.toml"],
        &out,
    );

    let unwritable = dir.path().join("missing-folder").join("out.mcap");
    fails(
        &[
            "generate",
            "--world",
            &world,
            "--out",
            unwritable.to_str().unwrap(),
        ],
        &["missing-folder"],
        &unwritable,
    );

    fails(
        &["sources", "--world", malformed.to_str().unwrap()],
        &["malformed.toml:4"],
        &out,
    );

    // No map draw is no suite: refused before anything is surveyed or written.
    let suite = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/suite.toml");
    let json = dir.path().join("suite.json");
    let json_s = json.to_str().unwrap();
    fails(
        &[
            "compare",
            "--suite",
            suite,
            "--map-draws",
            "0",
            "--json",
            json_s,
        ],
        &["--map-draws must be between 1 and 100, got 0"],
        &json,
    );
    // Draws are of a survey's pose noise: the true field has one map.
    fails(
        &[
            "compare",
            "--suite",
            suite,
            "--map-model",
            "truth",
            "--map-draws",
            "2",
            "--json",
            json_s,
        ],
        &["a truth map (--map-model truth) has none"],
        &json,
    );
}

/// `estimate`'s settings files are read (and refused) before the log: a bad one is
/// one line naming the file and its line, a file for another method is refused
/// rather than ignored, and nothing is written.
#[test]
fn estimate_refuses_bad_or_mismatched_settings_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("est.mcap");
    let out_s = out.to_str().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let est = |method: &str, flag: &str, file: &str| {
        [
            "estimate",
            "--log",
            "/no/log.mcap",
            "--map",
            "/no/map.mcap",
            "--method",
            method,
            flag,
            file,
            "--out",
            out_s,
        ]
        .map(String::from)
    };
    let run = |args: [String; 11], needles: &[&str]| {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        fails(&args, needles, &out);
    };
    // A key of the particle set outside RBPF's [particles] table, on line 2.
    let misplaced = write("misplaced.toml", "prior_c = 0.1\nupdate_rad = 0.2\n");
    run(
        est("rbpf", "--rbpf-config", &misplaced),
        &["misplaced.toml:2", "update_rad"],
    );
    // A start offset needs three finite numbers.
    for bad in ["1,2", "1,2,nan", "1,x,3"] {
        run(
            est("roslac", "--start-offset", bad),
            &["--start-offset", "DX,DY,DYAW_DEG"],
        );
    }
    // The seed is the session's (--seed), never a file's.
    let seeded = write("seeded.toml", "seed = 4\n");
    run(
        est("pf", "--pf-config", &seeded),
        &["seeded.toml:1", "seed"],
    );
    let empty = write("empty.toml", "[particles]\nparticles = 0\n");
    run(
        est("rbpf", "--rbpf-config", &empty),
        &["empty.toml", "particles must be at least 1"],
    );
    let negative = write("negative.toml", "reading_sigma_ut = -1.0\n");
    run(
        est("pf", "--pf-config", &negative),
        &["negative.toml", "reading_sigma_ut"],
    );
    // Valid settings for RBPF, given to PF: refused, not silently unused.
    let valid = write("rbpf.toml", "[particles]\nupdate_rad = 0.2\n");
    run(
        est("pf", "--rbpf-config", &valid),
        &["rbpf.toml", "--rbpf-config", "the method is pf"],
    );
    let roslac = write("roslac.toml", "window_m = 0.6\n");
    run(
        est("rbpf", "--roslac-config", &roslac),
        &["roslac.toml", "the method is rbpf"],
    );
    // RoSLAC's impossible settings: a window of no length, a forgetting factor
    // above 1, a NaN rate, RBPF's consistency thresholds out of order.
    for (name, text, needle) in [
        ("window.toml", "window_m = -1.0\n", "window_m"),
        (
            "forget.toml",
            "rls_forgetting = 2.0\n",
            "rls_forgetting must be at most 1",
        ),
        ("rate.toml", "learning_rate = nan\n", "learning_rate"),
        (
            "search.toml",
            "[recovery]\nmax_particles = 0\n",
            "recovery.max_particles",
        ),
    ] {
        let file = write(name, text);
        run(est("roslac", "--roslac-config", &file), &[name, needle]);
    }
    let order = write("order.toml", "[health]\nlost_q = 1.0\n");
    run(
        est("rbpf", "--rbpf-config", &order),
        &["order.toml", "health.lost_q"],
    );
    // Good settings pass the check and the run fails on the missing log, named.
    run(est("rbpf", "--rbpf-config", &valid), &["/no/log.mcap"]);
    run(est("roslac", "--roslac-config", &roslac), &["/no/log.mcap"]);
}

#[test]
fn generate_writes_a_log_and_sources_prints_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.mcap");
    let (ok, _, stderr) = magsim(&[
        "generate",
        "--world",
        &world_path(),
        "--duration",
        "2",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("wrote") && stderr.contains("run.mcap"),
        "{stderr}"
    );
    assert!(std::fs::metadata(&out).unwrap().len() > 10_000);

    let (ok, stdout, stderr) = magsim(&["sources", "--world", &world_path()]);
    assert!(ok, "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let earth = json["earth_field"].as_array().unwrap();
    assert!(
        (earth[2].as_f64().unwrap() + 43.9e-6).abs() < 1e-12,
        "tesla"
    );
    let dipoles = json["dipoles"].as_array().unwrap();
    assert_eq!(
        dipoles.len(),
        sim::steel::world_dipoles(&sim::world::World::warehouse()).len()
    );
    assert_eq!(dipoles[0]["position"].as_array().unwrap().len(), 3);
    assert_eq!(dipoles[0]["moment"].as_array().unwrap().len(), 3);
}

#[test]
fn an_interrupted_run_leaves_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("long.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args([
            "generate",
            "--duration",
            "80000",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the temporary log exists, then interrupt.
    let started = std::time::Instant::now();
    while std::fs::read_dir(dir.path()).unwrap().count() == 0 && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // The run was under way (a refused run would leave nothing to find either).
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "the temporary log appeared"
    );
    std::thread::sleep(std::time::Duration::from_millis(300));
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let exit = child.wait().unwrap();
    assert_eq!(exit.code(), Some(130), "stopped by the interrupt");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "no file, temporary or final"
    );
}

#[test]
fn observability_writes_readable_pictures_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/flat_hall.toml");
    let (w, d) = (world.to_str().unwrap(), dir.path());
    let log = d.join("run.mcap");
    let map = d.join("map.mcap");
    let out = d.join("obs");
    for args in [
        vec![
            "generate",
            "--world",
            w,
            "--duration",
            "50",
            "--out",
            log.to_str().unwrap(),
        ],
        vec![
            "map",
            "--truth",
            "--world",
            w,
            "--out",
            map.to_str().unwrap(),
        ],
        vec![
            "observability",
            "--map",
            map.to_str().unwrap(),
            "--world",
            w,
            "--log",
            log.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    ] {
        let (ok, _, err) = magsim(&args);
        assert!(ok, "{args:?}: {err}");
    }
    for name in [
        "localizability.png",
        "route_information.png",
        "calibration_excitation.png",
    ] {
        let bytes = std::fs::read(out.join(name)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name} is a PNG");
        assert!(
            bytes.len() > 20_000,
            "{name} has content: {} bytes",
            bytes.len()
        );
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("observability.json")).unwrap()).unwrap();
    // The bare middle of the flat hall is degenerate, the meshed ends are not.
    let floor = summary["degenerate_floor_fraction"].as_f64().unwrap();
    assert!(
        (0.25..0.5).contains(&floor),
        "degenerate floor fraction {floor}"
    );
    let route = &summary["route"];
    assert_eq!(
        route["uniform_field_unobservable"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
    assert!(route["map_field_unobservable"]
        .as_array()
        .unwrap()
        .is_empty());

    // Bad input: one line naming the file, no panic.
    let not_a_map = d.join("not_a_map.mcap");
    std::fs::write(&not_a_map, b"not an mcap").unwrap();
    let (ok, _, err) = magsim(&[
        "observability",
        "--map",
        not_a_map.to_str().unwrap(),
        "--out",
        d.join("x").to_str().unwrap(),
    ]);
    assert!(
        !ok && err.contains("not_a_map.mcap")
            && err.lines().count() == 1
            && !err.contains("panicked"),
        "{err}"
    );
    let (ok, _, err) = magsim(&[
        "observability",
        "--map",
        map.to_str().unwrap(),
        "--step-m",
        "-1",
        "--out",
        d.join("y").to_str().unwrap(),
    ]);
    assert!(
        !ok && err.contains("--step-m"),
        "negative step refused: {err}"
    );
}

/// A route at 1e-9 m/s made `generate` run on with no end (it would have needed
/// ~10¹¹ s of simulation); a run that cannot finish within `MAX_RUN_S` is now
/// refused before any work, with the estimate in the message, and so is a
/// `--duration` past it.
#[test]
fn a_run_that_cannot_finish_is_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mcap");
    let out_s = out.to_str().unwrap();
    let slow = dir.path().join("slow.toml");
    let text = std::fs::read_to_string(world_path()).unwrap();
    assert!(text.contains("speed_mps = 1.0"));
    std::fs::write(&slow, text.replace("speed_mps = 1.0", "speed_mps = 1e-9")).unwrap();
    let started = std::time::Instant::now();
    fails(
        &[
            "generate",
            "--world",
            slow.to_str().unwrap(),
            "--out",
            out_s,
        ],
        &["route 'aisles'", "to drive once", "at most 86400 s"],
        &out,
    );
    fails(
        &["generate", "--duration", "1e9", "--out", out_s],
        &["1000000000 s is too long", "at most 86400 s"],
        &out,
    );
    // Refused before the field or the physics are built (seconds, not hours).
    assert!(started.elapsed().as_secs() < 30, "{:?}", started.elapsed());
}

/// A reader that stops early (`magsim sources | head`): the program ends quietly
/// with exit code 0, no panic, where `println!` would panic on the closed pipe.
#[test]
fn a_closed_stdout_pipe_ends_the_program_quietly() {
    use std::io::Read;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args(["sources", "--world", &world_path()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = [0u8; 16];
    child.stdout.take().unwrap().read_exact(&mut first).unwrap();
    // The reader is gone (dropped above) while megabytes of JSON remain.
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
}
