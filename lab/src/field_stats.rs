//! Field statistics of a world or of a log, as a table and JSON, and a picture of a
//! world (`world.png`): the numbers come from `sim::field_stats`.
//!
//! A log's statistics use its first magnetometer's (`mag_0`'s) raw readings, as
//! logged (with the sensor's distortion and noise), placed at the logged
//! ground-truth positions of the sensor: what a real survey with a motion-capture
//! system gives. Only |B| and the along-route gradient exist for a log.

use std::path::Path;

use sim::field::FieldModel;
use sim::field_stats::{along_path, world_stats, FieldStats, Spread, EMPTY};
use sim::world::World;

use crate::error::{Error, Result};
use crate::plot;

/// The world's true field model.
pub fn field_model(world: &World) -> FieldModel {
    FieldModel::new(world.earth_field_t(), &sim::steel::world_dipoles(world))
}

/// A world's statistics at `height_m`.
pub fn of_world(world: &World, height_m: f64) -> FieldStats {
    world_stats(world, &field_model(world), height_m)
}

/// A log's statistics from its first sensor's raw readings along the route.
pub fn of_log(path: &Path) -> Result<FieldStats> {
    let input = estimator::log::read_robot_input(path)?;
    let truth = estimator::log::read_truth(path)?;
    let sensor = input.sensors.first().ok_or_else(|| {
        Error::invalid(format!("{}: the log has no magnetometer", path.display()))
    })?;
    let mut xy = Vec::new();
    let mut b_ut = Vec::new();
    let mut heights = Vec::new();
    for frame in &input.frames {
        // The pose at the reading's own stamp (interpolated between truth poses),
        // not the last one before it: at 1 m/s and 100 Hz truth that is up to 1 cm.
        let (Some(Some(r)), Some(pose)) = (frame.readings_ut.first(), truth.pose_at(frame.t_ns))
        else {
            continue;
        };
        let p = pose.transform_point(&nalgebra::Point3::from(
            sensor.base_from_sensor.translation.vector,
        ));
        xy.push([p.x, p.y]);
        heights.push(p.z);
        b_ut.push(r.norm());
    }
    let b = Spread::of(&b_ut).ok_or_else(|| {
        Error::invalid(format!(
            "{}: no reading of {} within the ground truth's time span",
            path.display(),
            sensor.frame_id
        ))
    })?;
    let height_m = Spread::of(&heights).map_or(f64::NAN, |s| s.mean);
    Ok(FieldStats {
        source: format!("{} ({} raw readings)", path.display(), sensor.frame_id),
        height_m,
        grid_step_m: None,
        b_ut: b,
        gradient_ut_per_m: None,
        flat_fraction: None,
        route_b_ut: Some(b),
        along_route_ut_per_m: Spread::of(&along_path(&xy, &b_ut, sim::field_stats::ROUTE_STEP_M)),
    })
}

/// One row per source: |B| mean/std/min/max, ‖∇|B|‖ median/p90, the fraction of
/// floor under 1 µT/m, the along-route gradient median/p90.
pub fn table(rows: &[FieldStats]) -> String {
    let f = |v: Option<f64>, d: usize| {
        v.filter(|v| v.is_finite())
            .map_or("—".to_string(), |v| format!("{v:.d$}"))
    };
    let mut out = String::from(
        "| source | h (m) | |B| mean (µT) | |B| std (µT) | |B| min–max (µT) | ‖∇|B|‖ median (µT/m) | ‖∇|B|‖ p90 (µT/m) | floor < 1 µT/m | route |B| std (µT) | route |B| min–max (µT) | along-route median (µT/m) | along-route p90 (µT/m) |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in rows {
        let g = r.gradient_ut_per_m;
        let a = r.along_route_ut_per_m;
        out += &format!(
            "| {} | {:.2} | {} | {} | {}–{} | {} | {} | {} | {} | {}–{} | {} | {} |\n",
            r.source,
            r.height_m,
            f(Some(r.b_ut.mean), 2),
            f(Some(r.b_ut.std), 2),
            f(Some(r.b_ut.min), 1),
            f(Some(r.b_ut.max), 1),
            f(g.map(|g| g.median), 2),
            f(g.map(|g| g.p90), 2),
            r.flat_fraction
                .map_or("—".to_string(), |v| format!("{:.0} %", v * 100.0)),
            f(r.route_b_ut.map(|s| s.std), 2),
            f(r.route_b_ut.map(|s| s.min), 1),
            f(r.route_b_ut.map(|s| s.max), 1),
            f(a.map(|a| a.median), 2),
            f(a.map(|a| a.p90), 2),
        );
    }
    out
}

/// Pretty JSON of the rows.
pub fn json(rows: &[FieldStats]) -> String {
    serde_json::to_string_pretty(rows).unwrap_or_default() + "\n"
}

/// `world.png`: the floor's |B| at `height_m`, the obstacles outlined, the free
/// steel members and both routes drawn over it.
pub fn world_png(world: &World, height_m: f64, path: &Path) -> Result<()> {
    let model = field_model(world);
    let step = sim::field_stats::floor_step_m(world);
    let [sx, sy] = world.size_m;
    let (nx, ny) = ((sx / step).floor() as usize, (sy / step).floor() as usize);
    let points: Vec<[f64; 3]> = (0..ny)
        .flat_map(|j| {
            (0..nx).map(move |i| [(i as f64 + 0.5) * step, (j as f64 + 0.5) * step, height_m])
        })
        .collect();
    let values = sim::field_stats::magnitudes_ut(&model, &points);
    let s = Spread::of(&values).unwrap_or(EMPTY);
    // The colour scale spans the middle of the distribution: a pillar's foot
    // reaches hundreds of µT and would wash out the floor.
    let (lo, hi) = (s.mean - 2.5 * s.std, s.mean + 2.5 * s.std);
    let routes: Vec<(String, Vec<(f64, f64)>)> = world
        .routes
        .iter()
        .map(|r| {
            let mut pts: Vec<(f64, f64)> = r.waypoints_m.iter().map(|p| (p[0], p[1])).collect();
            if r.closed {
                pts.extend(pts.first().copied());
            }
            (format!("{} ({:?})", r.name, r.kind).to_lowercase(), pts)
        })
        .collect();
    let members: Vec<Vec<(f64, f64)>> = world
        .steel
        .iter()
        .map(|m| vec![(m.a_m[0], m.a_m[1]), (m.b_m[0], m.b_m[1])])
        .collect();
    let mut tracks: Vec<plot::Track> = routes
        .iter()
        .enumerate()
        .map(|(k, (label, pts))| plot::Track {
            label,
            colour: plot::PALETTE[[3, 6][k % 2]],
            points: pts,
        })
        .collect();
    for (k, m) in members.iter().enumerate() {
        tracks.push(plot::Track {
            label: if k == 0 { "free steel members" } else { "" },
            colour: plot::PALETTE[7],
            points: m,
        });
    }
    let mut outlines = plot::outlines(world);
    outlines.extend(world.floor_mesh.iter().map(|m| plot::Outline {
        min: [m.region_m[0][0], m.region_m[1][0]],
        max: [m.region_m[0][1], m.region_m[1][1]],
    }));
    plot::heat_map(
        path,
        &format!(
            "{}: |B| at {height_m:.2} m (std {:.1} µT), obstacles and slab meshes outlined",
            world.name, s.std
        ),
        &plot::Grid {
            origin: [0.0, 0.0],
            step,
            nx,
            ny,
            values: &values,
        },
        plot::Scale::Linear { min: lo, max: hi },
        "|B| (µT)",
        &outlines,
        &tracks,
    )
}
