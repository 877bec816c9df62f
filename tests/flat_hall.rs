//! The flat-field stress world: RoSLAC's degeneracy flag against the true flat
//! region, error growth inside it against odometry drift, and recovery after it.
//!
//! The true flat region is where the true field gradient, ‖∇B‖ (Frobenius, from
//! the exact dipole sum), is below `FLAT_UT_PER_M` at every sensor of the array.
//! The estimator knows nothing of this: it flags frames from its map's gradient
//! over its window (`degenerate_gradient_ut_per_m`, 1 µT/m). Two maps: the true
//! field sampled on the recipe's grid (`lab::truth_map`, as `magsim map --truth`),
//! and the recipe's GP map from the world's `survey` route, whose noise must not
//! invent gradients on the flat floor. The run has the default distortions,
//! estimated from C = I, b = 0, by the library's session (as `magsim estimate`).

use std::path::Path;

use nalgebra::{Isometry3, Vector3};

/// A frame is inside the true flat region when every sensor sees ‖∇B‖ below this.
const FLAT_UT_PER_M: f64 = 1.0;
/// After leaving the flat region the error must be back under 0.15 m within this
/// distance of travel.
const RECOVERY_M: f64 = 1.0;

fn planar(p: &Isometry3<f64>) -> (f64, f64, f64) {
    let t = p.translation.vector;
    (t.x, t.y, p.rotation.euler_angles().2)
}

#[test]
fn degeneracy_flag_error_growth_and_recovery_on_the_flat_hall_true_map() {
    flat_hall(false);
}

#[test]
fn degeneracy_flag_error_growth_and_recovery_on_the_flat_hall_gp_map() {
    flat_hall(true);
}

fn flat_hall(gp_map: bool) {
    let dir = tempfile::tempdir().unwrap();
    let world_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/flat_hall.toml");
    let scene = lab::recipe::Scene::load(Some(&world_path), None).unwrap();
    let recipe = lab::recipe::Recipe::default();
    let log = dir.path().join("run.mcap");
    scene.generate(&recipe.run_config(5, None), &log).unwrap();
    let map = if gp_map {
        let survey = dir.path().join("survey.mcap");
        recipe.survey(&scene, &survey).unwrap();
        recipe.survey_map(&survey).unwrap().0
    } else {
        lab::truth_map::truth_map(&scene.world, &recipe.map)
    };
    let input = estimator::log::read_robot_input(&log).unwrap();
    let (_, first) = estimator::log::read_first_pose(&log).unwrap();
    let outcome = estimator::session::estimate(input, map, &first, &Default::default()).unwrap();

    // The truth (scoring side only): poses, extrinsics, the exact field.
    let truth = estimator::log::read_truth(&log).unwrap();
    let sensors = &outcome.input.sensors;
    let world = &scene.world;
    let field =
        sim::field::FieldModel::new(world.earth_field_t(), &sim::steel::world_dipoles(world));
    let odometry = &outcome.input.odometry;

    struct Row {
        flat: bool,
        degenerate: bool,
        error_m: f64,
        travelled_m: f64,
        truth: (f64, f64, f64),
        estimate: estimator::localizer::Planar,
        odom: estimator::localizer::Planar,
    }
    let mut rows: Vec<Row> = Vec::new();
    let mut travelled = 0.0;
    let mut last: Option<(f64, f64)> = None;
    for (t, e) in outcome.run.t_ns.iter().zip(&outcome.run.estimates) {
        let truth_pose = truth.poses[t];
        let flat = sensors.iter().all(|s| {
            let p = truth_pose * nalgebra::Point3::from(s.base_from_sensor.translation.vector);
            let g = field.field_and_gradient([p.x, p.y, p.z]).grad;
            let norm = g.iter().flatten().map(|v| v * v).sum::<f64>().sqrt() * 1e6;
            norm < FLAT_UT_PER_M
        });
        let (x, y, yaw) = planar(&truth_pose);
        if let Some((lx, ly)) = last {
            travelled += ((x - lx).powi(2) + (y - ly).powi(2)).sqrt();
        }
        last = Some((x, y));
        rows.push(Row {
            flat,
            degenerate: e.degeneracy.is_some_and(|d| d.degenerate()),
            error_m: (Vector3::new(e.pose.x, e.pose.y, 0.0) - Vector3::new(x, y, 0.0)).norm(),
            travelled_m: travelled,
            truth: (x, y, yaw),
            estimate: e.pose,
            odom: estimator::localizer::odometry_at(odometry, *t),
        });
    }
    let flat: Vec<&Row> = rows.iter().filter(|r| r.flat).collect();
    let other: Vec<&Row> = rows.iter().filter(|r| !r.flat).collect();
    assert!(
        flat.len() > 1000 && other.len() > 1000,
        "both regions crossed: {} flat and {} other frames",
        flat.len(),
        other.len()
    );
    let hit = flat.iter().filter(|r| r.degenerate).count() as f64 / flat.len() as f64;
    let false_alarm = other.iter().filter(|r| r.degenerate).count() as f64 / other.len() as f64;
    eprintln!(
        "flat hall ({} map): {} flat frames, flagged {:.1} %; {} other frames, flagged {:.1} %",
        if gp_map { "GP" } else { "true" },
        flat.len(),
        hit * 100.0,
        other.len(),
        false_alarm * 100.0
    );
    assert!(
        hit >= 0.9,
        "flag raised in {:.1} % of flat frames",
        hit * 100.0
    );
    assert!(
        false_alarm <= 0.1,
        "flag raised in {:.1} % of the other frames",
        false_alarm * 100.0
    );

    // Inside each flat stretch the error may grow only as odometry's does: the
    // estimate stays within 2 cm of dead reckoning from the estimate at the
    // stretch's entry, whose own error is the entry error plus odometry's drift.
    let mut k = 0;
    let mut stretches = 0;
    let mut worst_excess = f64::NEG_INFINITY;
    while k < rows.len() {
        if !rows[k].flat {
            k += 1;
            continue;
        }
        let entry = k;
        while k < rows.len() && rows[k].flat {
            k += 1;
        }
        stretches += 1;
        for r in &rows[entry..k] {
            let dead = rows[entry]
                .estimate
                .compose(&rows[entry].odom.between(&r.odom));
            let (x, y, _) = r.truth;
            let dead_error = ((dead.x - x).powi(2) + (dead.y - y).powi(2)).sqrt();
            let excess = r.error_m - dead_error;
            worst_excess = worst_excess.max(excess);
            assert!(
                excess <= 0.02,
                "error {:.3} m at {:.1} m exceeds dead reckoning's {dead_error:.3} m from the entry estimate (entry error {:.3} m)",
                r.error_m,
                r.travelled_m,
                rows[entry].error_m,
            );
        }
        // Recovery after the stretch.
        if k < rows.len() {
            let exit_at = rows[k].travelled_m;
            let back = rows[k..]
                .iter()
                .take_while(|r| r.travelled_m - exit_at <= RECOVERY_M)
                .any(|r| r.error_m < 0.15);
            let peak = rows[entry..k].iter().map(|r| r.error_m).fold(0.0, f64::max);
            eprintln!(
                "stretch {stretches}: {:.1} m flat, peak error {peak:.3} m, error {:.3} m at exit",
                rows[k - 1].travelled_m - rows[entry].travelled_m,
                rows[k].error_m
            );
            assert!(
                back,
                "error back under 0.15 m within {RECOVERY_M} m of leaving"
            );
            // And it stays there on the structured floor that follows.
            let settled = rows[k..]
                .iter()
                .skip_while(|r| r.travelled_m - exit_at <= RECOVERY_M)
                .take_while(|r| !r.flat)
                .map(|r| r.error_m)
                .fold(0.0, f64::max);
            assert!(settled < 0.15, "error {settled:.3} m after recovery");
        }
    }
    assert!(
        stretches >= 2,
        "the route crosses the flat region both ways"
    );
    eprintln!("worst excess over dead reckoning from the entry estimate: {worst_excess:.3} m");
}
