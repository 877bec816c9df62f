//! Procedural worlds (`magsim world generate`, `sim::worldgen`): 20 seeds load and
//! keep their routes clear; a few drive both routes without touching anything;
//! the same seed gives the same bytes; the checked-in suite is its regeneration;
//! `compare --suite` runs every seed of every cell and resumes by cell; bad
//! parameters are one line each.

mod common;

use std::path::Path;

use common::magsim;
use sim::run::RunConfig;
use sim::world::{ObstacleKind, World, ROUTE_CLEARANCE_M};
use sim::worldgen::{generate, Params};

/// The least distance from any route segment (sampled every ≤ 5 cm) to any
/// obstacle box, m: checked here without the validator's own code.
fn least_clearance_m(world: &World) -> f64 {
    let boxes: Vec<_> = world
        .obstacles()
        .into_iter()
        .filter(|o| o.kind != ObstacleKind::Wall)
        .collect();
    let mut least = f64::INFINITY;
    for route in &world.routes {
        let mut pts = route.waypoints_m.clone();
        if route.closed {
            pts.extend(route.waypoints_m.first().copied());
        }
        for w in pts.windows(2) {
            let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            let n = (len / 0.05).ceil().max(1.0) as usize;
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let p = [
                    w[0][0] + t * (w[1][0] - w[0][0]),
                    w[0][1] + t * (w[1][1] - w[0][1]),
                ];
                for o in &boxes {
                    let d = (0..2)
                        .map(|i| ((p[i] - o.center_m[i]).abs() - o.half_extents_m[i]).max(0.0))
                        .fold(0.0f64, f64::hypot);
                    least = least.min(d);
                }
                let [sx, sy] = world.size_m;
                least = least.min(p[0]).min(p[1]).min(sx - p[0]).min(sy - p[1]);
            }
        }
    }
    least
}

#[test]
fn twenty_seeds_load_keep_clearance_and_repeat_their_bytes() {
    for seed in 0..20 {
        let g = generate(&Params {
            seed,
            ..Default::default()
        })
        .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let world = World::from_str(&g.text).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(world.routes.len(), 2);
        let clearance = least_clearance_m(&world);
        assert!(
            clearance >= ROUTE_CLEARANCE_M,
            "seed {seed}: a route passes {clearance:.3} m from an obstacle or wall"
        );
        if seed < 2 {
            let again = generate(&Params {
                seed,
                ..Default::default()
            })
            .unwrap();
            assert_eq!(g.text, again.text, "seed {seed}: same seed, same bytes");
        }
    }
}

/// Both routes of two generated worlds (the suite's smallest and a 20 m plant),
/// driven in the physics for 40 s each: no step touches an obstacle.
#[test]
fn generated_routes_drive_without_contact() {
    let dir = tempfile::tempdir().unwrap();
    let plant = generate(&Params {
        seed: 7,
        kind: Some(sim::worldgen::Kind::Plant),
        size_m: Some([20.0, 16.0]),
        ..Default::default()
    })
    .unwrap();
    let plant_path = dir.path().join("plant.toml");
    std::fs::write(&plant_path, &plant.text).unwrap();
    let lab = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/suite/real-lab.toml");
    for path in [plant_path.as_path(), lab.as_path()] {
        let scene = lab::recipe::Scene::load(Some(path), None).unwrap();
        for route in ["survey", "loop"] {
            let summary = scene
                .generate(
                    &RunConfig {
                        route: Some(route.into()),
                        duration_s: Some(40.0),
                        ..Default::default()
                    },
                    &dir.path().join(format!("{route}.mcap")),
                )
                .unwrap();
            assert_eq!(summary.contact_steps, 0, "{}: {route}", path.display());
            assert!(summary.distance_m > 15.0, "{route}: {summary:?}");
        }
    }
}

#[test]
fn the_suite_is_its_regeneration() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/suite.toml");
    let suite = lab::suite::Suite::from_file(&path).unwrap();
    assert!(suite.entries.len() >= 6);
    for entry in &suite.entries {
        let file = std::fs::read_to_string(suite.path_of(entry)).unwrap();
        let g = generate(&entry.params().unwrap()).unwrap();
        assert!(
            g.text == file,
            "{} differs from its regeneration",
            entry.file
        );
    }
}

/// `compare --suite` with seeds, on a one-world suite of an 8 m floor and 3 s runs:
/// every (distortion, seed) cell runs every method on both inputs; a second call
/// resumes (nothing is run again), a call with more seeds runs only the new cells,
/// the rows of a work dir from before seeds were counted read as seed 1's, and
/// `MapSource::Truth` runs the cells on the true field's map instead.
#[test]
fn the_suite_runs_every_seed_and_resumes_by_cell() {
    use lab::suite::{compare_suite, Suite, SuiteRow};
    let dir = tempfile::tempdir().unwrap();
    let params = Params {
        seed: 7,
        size_m: Some([8.0, 8.0]),
        ..Default::default()
    };
    std::fs::write(dir.path().join("w.toml"), generate(&params).unwrap().text).unwrap();
    let suite_path = dir.path().join("suite.toml");
    std::fs::write(
        &suite_path,
        "name = \"tiny\"\n[[worlds]]\nfile = \"w.toml\"\nseed = 7\nsize_m = [8.0, 8.0]\n",
    )
    .unwrap();
    let suite = Suite::from_file(&suite_path).unwrap();
    let work = dir.path().join("work");
    let messages = std::sync::Mutex::new(Vec::<String>::new());
    let run_on = |seeds: u64, map_draws: u64, map_source| -> Vec<SuiteRow> {
        messages.lock().unwrap().clear();
        let log = |line: &str| messages.lock().unwrap().push(line.to_string());
        let plan = lab::suite::SuitePlan {
            seeds,
            map_draws,
            duration_s: Some(3.0),
            shard: None,
            map_source,
        };
        compare_suite(&suite, &plan, &work, &log).unwrap()
    };
    let run_draws = |seeds, map_draws| run_on(seeds, map_draws, lab::recipe::MapSource::DEFAULT);
    let run = |seeds: u64| run_draws(seeds, 1);
    let count = |needle: &str| {
        let m = messages.lock().unwrap();
        m.iter().filter(|l| l.contains(needle)).count()
    };
    let key = |r: &SuiteRow| {
        (
            r.distortion.clone(),
            r.seed,
            r.method.clone(),
            r.input.clone(),
        )
    };

    let first = run(2);
    // Two distortions × two seeds × three methods × two inputs, none failed.
    assert_eq!(first.len(), 24);
    assert!(
        first.iter().all(|r| r.error.is_none() && r.ate_m.is_some()),
        "{first:?}"
    );
    assert_eq!(count("calibration drive and run"), 4);
    assert_eq!(count("done before"), 0);
    for d in ["default", "random"] {
        for seed in [1, 2] {
            let cell = first.iter().filter(|r| r.distortion == d && r.seed == seed);
            assert_eq!(cell.count(), 6, "{d} seed {seed}");
        }
    }
    // Seed 2 is another run, not seed 1's again.
    let ate = |rows: &[SuiteRow], seed: u64| -> Vec<f64> {
        rows.iter()
            .filter(|r| r.seed == seed)
            .filter_map(|r| r.ate_m)
            .collect()
    };
    assert_ne!(ate(&first, 1), ate(&first, 2));

    // Again: every cell is read back, none run.
    let again = run(2);
    assert_eq!(count("done before, skipped"), 4);
    assert_eq!(count("calibration drive and run"), 0);
    assert_eq!(
        serde_json::to_string(&again).unwrap(),
        serde_json::to_string(&first).unwrap()
    );

    // One seed more: only its two cells run; the old ones are kept as they were.
    let more = run(3);
    assert_eq!(more.len(), 36);
    assert_eq!(count("done before, skipped"), 4);
    assert_eq!(count("seed 3: calibration drive and run"), 2);
    assert_eq!(count("calibration drive and run"), 2);
    let mut old: Vec<_> = first.iter().map(key).collect();
    let mut kept: Vec<_> = more.iter().filter(|r| r.seed < 3).map(key).collect();
    old.sort();
    kept.sort();
    assert_eq!(old, kept);

    // A seed-1 cell saved before seeds were counted (no `seed` in its rows).
    let world_dir = std::fs::read_dir(&work)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.is_dir())
        .unwrap();
    let cell = world_dir.join("default").join("rows.json");
    let mut rows: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&cell).unwrap()).unwrap();
    for row in rows.as_array_mut().unwrap() {
        row.as_object_mut().unwrap().remove("seed").unwrap();
    }
    std::fs::write(&cell, serde_json::to_vec(&rows).unwrap()).unwrap();
    let resumed = run(1);
    assert_eq!(count("calibration drive and run"), 0);
    assert_eq!(resumed.len(), 12);
    assert!(resumed.iter().all(|r| r.seed == 1 && r.map_seed == 0));

    // A second map draw: draw 0's cells are read back, draw 1's run on a map
    // of its own (another draw of the survey's pose noise), in its own folder.
    let drawn = run_draws(1, 2);
    assert_eq!(count("done before, skipped"), 2);
    assert_eq!(
        count("map seed 1 default seed 1: calibration drive and run"),
        1
    );
    assert_eq!(count("calibration drive and run"), 2);
    assert_eq!(drawn.len(), 24);
    let on = |draw: u64| -> Vec<SuiteRow> {
        drawn
            .iter()
            .filter(|r| r.map_seed == draw)
            .cloned()
            .collect()
    };
    assert_eq!(
        serde_json::to_string(&on(0)).unwrap(),
        serde_json::to_string(&resumed).unwrap()
    );
    assert!(on(1).iter().all(|r| r.error.is_none() && r.ate_m.is_some()));
    let map_0 = std::fs::read(world_dir.join("map.mcap")).unwrap();
    let map_1 = std::fs::read(world_dir.join("map-seed-1").join("map.mcap")).unwrap();
    assert_ne!(map_0, map_1);
    // The survey and the run logs do not depend on the map: draw 1 has none of
    // its own, only its map, p-cals and rows, and its map names draw 0's survey.
    for file in [
        "survey.mcap",
        "default/run.mcap",
        "default/calibration.mcap",
    ] {
        assert!(world_dir.join(file).exists(), "{file}");
        assert!(!world_dir.join("map-seed-1").join(file).exists(), "{file}");
    }
    for file in ["default/pcal.toml", "default/rows.json", "random/pcal.toml"] {
        assert!(world_dir.join("map-seed-1").join(file).exists(), "{file}");
    }
    assert_ne!(
        std::fs::read(world_dir.join("default/pcal.toml")).unwrap(),
        std::fs::read(world_dir.join("map-seed-1/default/pcal.toml")).unwrap()
    );
    // (An MCAP's metadata records are stored uncompressed.)
    let names = |map: &[u8], survey: &[u8]| map.windows(survey.len()).any(|w| w == survey);
    assert!(names(&map_1, b"../survey.mcap"));
    assert!(!names(&map_0, b"../survey.mcap") && names(&map_0, b"survey.mcap"));
    let tables = lab::suite::tables(&drawn);
    assert!(tables.contains("| world | distortion | seed | map seed | method |"));
    assert!(tables.contains("| roslac | raw | 1 | 2 | 0 |"), "{tables}");
    assert!(!lab::suite::tables(&resumed).contains("map seed"));

    // On the true field's map: a folder of its own, no survey, every cell run on
    // that map (so other figures than the GP map's from the same run logs).
    let on_truth = run_on(1, 1, lab::recipe::MapSource::Truth);
    assert_eq!(count("the true field's map"), 1);
    assert_eq!(count("survey"), 0);
    assert_eq!(on_truth.len(), 12);
    assert!(on_truth
        .iter()
        .all(|r| r.error.is_none() && r.ate_m.is_some()));
    let truth_dir = world_dir.with_file_name(
        world_dir
            .file_name()
            .unwrap()
            .to_string_lossy()
            .replace("-curl-free", "-truth"),
    );
    assert!(truth_dir.join("map.mcap").exists() && !truth_dir.join("survey.mcap").exists());
    assert_ne!(
        on_truth.iter().map(|r| r.ate_m).collect::<Vec<_>>(),
        resumed.iter().map(|r| r.ate_m).collect::<Vec<_>>()
    );
}

#[test]
fn bad_generator_parameters_are_one_line_each() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.toml");
    let out_s = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["--kind", "tower"], "unknown world kind 'tower'"),
        (
            vec!["--latitude-deg", "91"],
            "latitude must be in [-90, 90]",
        ),
        (
            vec!["--latitude-deg", "nan"],
            "latitude must be in [-90, 90]",
        ),
        (vec!["--anomaly-ut", "-2"], "anomaly must be a positive"),
        (vec!["--anomaly-ut", "1e9"], "anomaly must be a positive"),
        (vec!["--size-m", "30"], "--size-m must be X,Y"),
        (
            vec!["--size-m", "3,30"],
            "size must be two sides of 6–200 m",
        ),
    ] {
        let mut all = vec!["world", "generate", "--seed", "1", "--out", out_s];
        all.extend(args);
        let (ok, _, stderr) = magsim(&all);
        assert!(!ok, "{all:?}");
        let lines: Vec<_> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{stderr}");
        assert!(
            lines[0].starts_with("magsim: error: ") && lines[0].contains(needle),
            "{stderr}"
        );
        assert!(!out.exists());
    }
    // An anomaly no density scaling reaches (the world's steel at 1/20 density
    // gives 0.12 µT) is refused with what the world can give.
    let (ok, _, stderr) = magsim(&[
        "world",
        "generate",
        "--seed",
        "1",
        "--size-m",
        "10,10",
        "--anomaly-ut",
        "0.01",
        "--out",
        out_s,
    ]);
    assert!(!ok && stderr.lines().count() == 1, "{stderr}");
    assert!(stderr.contains("out of reach"), "{stderr}");
}
