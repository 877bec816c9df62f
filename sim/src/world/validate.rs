//! Checks of a parsed world, one function per part of the file, run in the file's
//! order; the first failure is returned as [`Error::Invalid`] naming the part, its
//! name and the field.

use std::collections::{BTreeMap, BTreeSet};

use super::{
    Conveyor, FloorMesh, Material, Obstacle, ObstacleKind, Pillars, RackBlock, Route, World,
    ROUTE_CLEARANCE_M, ROUTE_MAX_SPEED_MPS,
};
use crate::error::{Error, Result};

/// Most cells one floor mesh may be lumped into: each is a dipole, so a slip in
/// `cell_m` must be an error, not a run that never finishes building the field.
const MAX_FLOOR_MESH_CELLS: f64 = 4e6;
/// Spacing of the samples along a route segment in the clearance check, m, and the
/// most samples per segment.
const CLEARANCE_SAMPLE_M: f64 = 0.02;
const MAX_CLEARANCE_SAMPLES: usize = 10_000;

impl World {
    pub(super) fn validate(&self) -> Result<()> {
        check_floor(self.size_m)?;
        check_magnetics(self)?;
        check_materials(&self.materials)?;
        for r in &self.racks {
            check_racks(r, &self.materials)?;
        }
        for p in &self.pillars {
            check_pillars(p, &self.materials)?;
        }
        for c in &self.conveyors {
            check_conveyor(c, &self.materials)?;
        }
        for f in &self.floor_mesh {
            check_floor_mesh(f, &self.materials)?;
        }
        check_routes(self)
    }
}

fn invalid(what: String) -> Result<()> {
    Err(Error::Invalid { what })
}

fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        invalid(format!("{name} must be a positive number, got {v}"))
    }
}

fn known_material(materials: &BTreeMap<String, Material>, owner: &str, name: &str) -> Result<()> {
    if materials.contains_key(name) {
        Ok(())
    } else {
        invalid(format!("{owner} uses unknown material '{name}'"))
    }
}

fn check_floor(size_m: [f64; 2]) -> Result<()> {
    positive("size_m[0]", size_m[0])?;
    positive("size_m[1]", size_m[1])
}

/// Earth's field and the dipole spacing.
fn check_magnetics(world: &World) -> Result<()> {
    if !world.earth.field_ut.iter().all(|v| v.is_finite()) {
        return invalid("earth.field_ut must be finite".into());
    }
    positive("magnetics.spacing_m", world.magnetics.spacing_m)?;
    let growth = world.magnetics.spacing_growth;
    if growth.is_nan() || growth < 0.0 {
        return invalid("magnetics.spacing_growth must be ≥ 0".into());
    }
    Ok(())
}

fn check_materials(materials: &BTreeMap<String, Material>) -> Result<()> {
    for (name, m) in materials {
        if !(m.susceptibility >= 0.0 && m.remanence_a_per_m >= 0.0 && m.remanence_log_sigma >= 0.0)
        {
            return invalid(format!(
                "material '{name}': susceptibility and remanence must be ≥ 0"
            ));
        }
        positive(
            &format!("material '{name}' remanence_patch_m"),
            m.remanence_patch_m,
        )?;
    }
    Ok(())
}

fn check_racks(r: &RackBlock, materials: &BTreeMap<String, Material>) -> Result<()> {
    known_material(materials, &format!("racks '{}'", r.name), &r.material)?;
    for (k, v) in [
        ("row_pitch_m", r.row_pitch_m),
        ("bay_length_m", r.bay_length_m),
        ("depth_m", r.depth_m),
        ("height_m", r.height_m),
        ("upright_section_cm2", r.upright_section_cm2),
        ("upright_width_m", r.upright_width_m),
        ("beam_section_cm2", r.beam_section_cm2),
        ("beam_width_m", r.beam_width_m),
    ] {
        positive(&format!("racks '{}' {k}", r.name), v)?;
    }
    if r.rows == 0 || r.bays == 0 {
        return invalid(format!(
            "racks '{}' needs at least one row and one bay",
            r.name
        ));
    }
    Ok(())
}

fn check_pillars(p: &Pillars, materials: &BTreeMap<String, Material>) -> Result<()> {
    known_material(materials, &format!("pillars '{}'", p.name), &p.material)?;
    for (k, v) in [
        ("size_m", p.size_m),
        ("height_m", p.height_m),
        ("bar_diameter_mm", p.bar_diameter_mm),
    ] {
        positive(&format!("pillars '{}' {k}", p.name), v)?;
    }
    if p.bars < 4 || 2.0 * p.cover_m >= p.size_m || p.rebar_base_z_m >= p.height_m {
        return invalid(format!(
            "pillars '{}': need ≥ 4 bars, cover < size/2, rebar base below the top",
            p.name
        ));
    }
    Ok(())
}

fn check_conveyor(c: &Conveyor, materials: &BTreeMap<String, Material>) -> Result<()> {
    known_material(materials, &format!("conveyor '{}'", c.name), &c.material)?;
    for (k, v) in [
        ("width_m", c.width_m),
        ("height_m", c.height_m),
        ("rail_section_cm2", c.rail_section_cm2),
        ("rail_width_m", c.rail_width_m),
        ("leg_spacing_m", c.leg_spacing_m),
        ("leg_section_cm2", c.leg_section_cm2),
        ("leg_width_m", c.leg_width_m),
    ] {
        positive(&format!("conveyor '{}' {k}", c.name), v)?;
    }
    let (dx, dy) = (c.end_m[0] - c.start_m[0], c.end_m[1] - c.start_m[1]);
    if (dx != 0.0) == (dy != 0.0) {
        return invalid(format!("conveyor '{}' must run along x or along y", c.name));
    }
    if c.motors
        .iter()
        .any(|m| !(0.0..=1.0).contains(&m.at) || !m.moment_am2.is_finite())
    {
        return invalid(format!(
            "conveyor '{}': motor 'at' must be in [0, 1]",
            c.name
        ));
    }
    Ok(())
}

fn check_floor_mesh(f: &FloorMesh, materials: &BTreeMap<String, Material>) -> Result<()> {
    known_material(materials, &format!("floor_mesh '{}'", f.name), &f.material)?;
    for (k, v) in [
        ("depth_m", f.depth_m),
        ("cell_m", f.cell_m),
        ("bar_diameter_mm", f.bar_diameter_mm),
        ("bar_pitch_m", f.bar_pitch_m),
    ] {
        positive(&format!("floor_mesh '{}' {k}", f.name), v)?;
    }
    let [[x0, x1], [y0, y1]] = f.region_m;
    let cells = ((x1 - x0) / f.cell_m) * ((y1 - y0) / f.cell_m);
    if !(x1 > x0 && y1 > y0) || cells > MAX_FLOOR_MESH_CELLS {
        return invalid(format!(
            "floor_mesh '{}': region must be non-empty and hold at most {} million cells",
            f.name,
            MAX_FLOOR_MESH_CELLS / 1e6
        ));
    }
    Ok(())
}

/// Unique names, a drivable speed, and every segment clear of the obstacles and
/// the walls.
fn check_routes(world: &World) -> Result<()> {
    let mut names = BTreeSet::new();
    let obstacles = world.obstacles();
    for route in &world.routes {
        if !names.insert(route.name.as_str()) {
            return invalid(format!("route '{}' is defined twice", route.name));
        }
        check_route(route, &obstacles, world.size_m)?;
    }
    Ok(())
}

fn check_route(route: &Route, obstacles: &[Obstacle], size_m: [f64; 2]) -> Result<()> {
    if !(route.speed_mps > 0.0 && route.speed_mps <= ROUTE_MAX_SPEED_MPS) {
        return invalid(format!(
            "route '{}': speed_mps must be in (0, {ROUTE_MAX_SPEED_MPS}] (the Scout Mini's top speed)",
            route.name
        ));
    }
    if route.waypoints_m.len() < 2 {
        return invalid(format!(
            "route '{}' needs at least two waypoints",
            route.name
        ));
    }
    let mut pts = route.waypoints_m.clone();
    if route.closed {
        pts.extend(route.waypoints_m.first().copied());
    }
    for (i, w) in pts.windows(2).enumerate() {
        for o in obstacles.iter().filter(|o| o.kind != ObstacleKind::Wall) {
            let d = segment_box_distance(w[0], w[1], o);
            if d < ROUTE_CLEARANCE_M {
                return invalid(format!(
                    "route '{}' segment {i} ({:?} → {:?}) passes {d:.2} m from a {:?} at ({:.2}, {:.2}); it must keep {ROUTE_CLEARANCE_M} m",
                    route.name, w[0], w[1], o.kind, o.center_m[0], o.center_m[1]
                ));
            }
        }
        for p in [w[0], w[1]] {
            let margin = ROUTE_CLEARANCE_M;
            if p[0] < margin
                || p[1] < margin
                || p[0] > size_m[0] - margin
                || p[1] > size_m[1] - margin
            {
                return invalid(format!(
                    "route '{}' waypoint {p:?} is within {margin} m of the walls",
                    route.name
                ));
            }
        }
    }
    Ok(())
}

/// Shortest distance in the floor plane between a segment and a box's footprint.
fn segment_box_distance(a: [f64; 2], b: [f64; 2], o: &Obstacle) -> f64 {
    let (cx, cy) = (o.center_m[0], o.center_m[1]);
    let (hx, hy) = (o.half_extents_m[0], o.half_extents_m[1]);
    let point_box = |p: [f64; 2]| {
        let dx = ((p[0] - cx).abs() - hx).max(0.0);
        let dy = ((p[1] - cy).abs() - hy).max(0.0);
        (dx * dx + dy * dy).sqrt()
    };
    // The distance along the segment is convex, so a fine sampling plus a golden
    // search would do; samples every 2 cm are exact enough for a clearance check.
    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let n = ((len / CLEARANCE_SAMPLE_M).ceil() as usize).clamp(1, MAX_CLEARANCE_SAMPLES);
    (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            point_box([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])])
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HALL: &str = r#"
        name = "hall"
        size_m = [10.0, 10.0]
        [earth]
        field_ut = [0.0, 20.0, -40.0]
        [materials.steel]
        susceptibility = 100.0
        remanence_a_per_m = 1000.0
    "#;

    fn message(extra: &str) -> String {
        match World::from_str(&format!("{HALL}{extra}")) {
            Err(Error::Invalid { what }) => what,
            other => panic!("expected Error::Invalid, got {other:?}"),
        }
    }

    #[test]
    fn messages_built_from_limits_read_as_before() {
        assert_eq!(
            message(
                "[[routes]]\nname = \"r\"\nkind = \"survey\"\nspeed_mps = 4.0\n\
                 waypoints_m = [[1.0, 1.0], [2.0, 1.0]]\n"
            ),
            "route 'r': speed_mps must be in (0, 3] (the Scout Mini's top speed)"
        );
        assert_eq!(
            message(
                "[[floor_mesh]]\nname = \"f\"\nregion_m = [[0.0, 10.0], [0.0, 10.0]]\n\
                 depth_m = 0.05\ncell_m = 0.001\nbar_diameter_mm = 8.0\nbar_pitch_m = 0.15\n\
                 material = \"steel\"\n"
            ),
            "floor_mesh 'f': region must be non-empty and hold at most 4 million cells"
        );
    }
}
