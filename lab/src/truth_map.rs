//! A map sampled from the world's true field (exact dipole sum, tiled), to compare
//! estimators with a perfect map or to check a GP map against.

use estimator::map::GridMap;

use crate::recipe::MapSettings;

/// The true field over the whole floor of `world`, at `settings`' grid and heights.
pub fn truth_map(world: &sim::world::World, settings: &MapSettings) -> GridMap {
    let dipoles = sim::steel::world_dipoles(world);
    let field = sim::steel::world_field(world, &dipoles);
    let nx = (world.size_m[0] / settings.resolution_m).floor() as usize + 1;
    let ny = (world.size_m[1] / settings.resolution_m).floor() as usize + 1;
    GridMap::sample(
        [0.0, 0.0],
        settings.resolution_m,
        nx,
        ny,
        settings.heights_m.clone(),
        "truth",
        |p| field.field(p).map(|b| b * 1e6),
    )
}
