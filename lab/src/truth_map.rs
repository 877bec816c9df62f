//! A map sampled from the world's true field (exact dipole sum, tiled), to compare
//! estimators with a perfect map or to check a GP map against.

use estimator::map::{GridMap, MAX_MAP_FIELD_UT};

use crate::recipe::MapSettings;

/// The true field over the whole floor of `world`, at `settings`' grid and heights:
/// Earth's and the building's, as surveyed (movers, mains and changes since the
/// survey are not in it).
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
        |p| within_map_range(field.field(p).map(|b| b * 1e6)),
    )
}

/// A node a few millimetres from one of the world's point dipoles reads more than a
/// map may hold (±[`MAX_MAP_FIELD_UT`], 1 T; the default warehouse at 0.1 m has
/// such a node, and `estimate` refused its truth map). It lies inside the steel the
/// dipole stands for, where no sensor can be and the point model means nothing, so
/// its field is scaled down to that magnitude, direction kept.
fn within_map_range(b_ut: [f64; 3]) -> [f64; 3] {
    let norm = b_ut.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm <= MAX_MAP_FIELD_UT {
        return b_ut;
    }
    let scale = MAX_MAP_FIELD_UT / norm;
    b_ut.map(|v| (v * scale).clamp(-MAX_MAP_FIELD_UT, MAX_MAP_FIELD_UT))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_field_beyond_the_map_range_keeps_its_direction_at_the_limit() {
        let inside = [3.0, -4.0, 12.0];
        assert_eq!(within_map_range(inside), inside);
        let b = within_map_range([3e6, -4e6, 12e6]);
        let norm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(
            (norm - MAX_MAP_FIELD_UT).abs() < 1e-6 * MAX_MAP_FIELD_UT,
            "{norm}"
        );
        assert!((b[1] / b[0] + 4.0 / 3.0).abs() < 1e-12 && (b[2] / b[0] - 4.0).abs() < 1e-12);
    }

    /// `magsim map --truth` with its defaults on the embedded warehouse: a node of
    /// the 0.1 m grid lies millimetres from a dipole, and `estimate` refused the map
    /// ("grid value … is -1.0022e6").
    #[test]
    fn the_default_warehouse_truth_map_can_be_read_back() {
        let world = sim::world::World::warehouse();
        let map = truth_map(&world, &MapSettings::default());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("truth.mcap");
        map.write(&path, Default::default()).unwrap();
        let read = GridMap::read(&path).expect("the truth map reads back");
        let largest = read
            .values_ut
            .iter()
            .flatten()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(largest <= MAX_MAP_FIELD_UT, "{largest}");
    }
}
