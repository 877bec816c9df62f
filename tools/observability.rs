//! `magsim observability`: what the array can observe, as pictures
//! (`lab::observability` draws them, `estimator::observability` computes them).

use anyhow::{Context, Result};
use lab::observability::{read_route, robot_extrinsics, write_pictures, Settings};

use crate::args::ObservabilityArgs;

pub fn run(args: ObservabilityArgs) -> Result<()> {
    let settings = Settings {
        heading_deg: args.heading_deg,
        step_m: args.step_m,
        threshold_ut_per_m: args.threshold,
        sensor: args.sensor,
        out: args.out.clone(),
        map_name: args.map.display().to_string(),
    };
    settings.validate()?;
    let map = estimator::map::GridMap::read(&args.map)?;
    let outlines = match &args.world {
        Some(path) => lab::plot::outlines(&sim::world::World::load(Some(path))?.0),
        None => Vec::new(),
    };
    let route = match &args.log {
        Some(log) => Some(read_route(log)?),
        None => None,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let (extrinsics, z0) = match &route {
        Some(r) => (r.extrinsics.clone(), r.z0),
        None => robot_extrinsics(&sim::robot::Robot::scout_mini()),
    };
    let summary = write_pictures(&settings, &map, &outlines, &extrinsics, z0, route.as_ref())?;
    let json = args.out.join("observability.json");
    magsim_msgs::atomic::write_atomic(
        &json,
        (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
    )?;
    let along = summary
        .route
        .as_ref()
        .map(|r| {
            format!(
                "; {:.1} % of the route's {:.0} m degenerate",
                r.degenerate_fraction * 100.0,
                r.distance_m
            )
        })
        .unwrap_or_default();
    eprintln!(
        "wrote {} pictures and observability.json to {}: {:.1} % of the floor degenerate at heading {}°{along}",
        summary.pictures.len(),
        args.out.display(),
        summary.degenerate_floor_fraction * 100.0,
        args.heading_deg,
    );
    Ok(())
}
