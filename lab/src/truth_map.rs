//! A map sampled from the world's true field (exact dipole sum, tiled), to compare
//! estimators with a perfect map or to check a GP map against.

use estimator::map::GridMap;

use crate::recipe::MapSettings;

/// The true field over the whole floor of `world`, at `settings`' grid and heights.
pub fn truth_map(world: &sim::world::World, settings: &MapSettings) -> GridMap {
    truth_map_over(
        world,
        settings,
        [[0.0, world.size_m[0]], [0.0, world.size_m[1]]],
    )
}

/// The true field over the part `[[x0, x1], [y0, y1]]` (m) of the floor.
pub fn truth_map_over(
    world: &sim::world::World,
    settings: &MapSettings,
    [[x0, x1], [y0, y1]]: [[f64; 2]; 2],
) -> GridMap {
    let dipoles = sim::steel::world_dipoles(world);
    let field = sim::steel::world_field(world, &dipoles);
    let nx = ((x1 - x0) / settings.resolution_m).floor() as usize + 1;
    let ny = ((y1 - y0) / settings.resolution_m).floor() as usize + 1;
    GridMap::sample(
        [x0, y0],
        settings.resolution_m,
        nx,
        ny,
        settings.heights_m.clone(),
        "truth",
        |p| field.field(p).map(|b| b * 1e6),
    )
}
