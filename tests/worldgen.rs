//! Procedural worlds (`magsim world generate`, `sim::worldgen`): 20 seeds load and
//! keep their routes clear; a few drive both routes without touching anything;
//! the same seed gives the same bytes; the checked-in suite is its regeneration;
//! bad parameters are one line each.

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
