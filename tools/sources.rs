//! `magsim sources`: the world's magnetic sources as JSON, so any tool can
//! recompute the field: `earth_field` (T, map frame) and `dipoles`
//! `[{ "position": [x, y, z] (m), "moment": [mx, my, mz] (A·m²) }]`.

use anyhow::Result;

use crate::args::SourcesArgs;

#[derive(serde::Serialize)]
struct Sources<'a> {
    world: &'a str,
    earth_field: [f64; 3],
    dipoles: Vec<sim::field::Dipole>,
}

pub fn run(args: SourcesArgs) -> Result<()> {
    let (world, _) = sim::world::World::load(args.world.as_deref())?;
    let sources = Sources {
        world: &world.name,
        earth_field: world.earth_field_t(),
        dipoles: sim::steel::world_dipoles(&world),
    };
    let json = serde_json::to_string(&sources)?;
    match &args.out {
        Some(path) => {
            magsim_msgs::atomic::check_writable(path)?;
            magsim_msgs::atomic::write_atomic(path, json.as_bytes())?;
        }
        None => outln!("{json}"),
    }
    Ok(())
}
