//! Checks of a parsed world, one function per part of the file, run in the file's
//! order; the first failure is returned as [`Error::Invalid`] naming the part, its
//! name and the field.
//!
//! Every number is checked for being finite and in a stated range (the limits
//! below), and every count for what it multiplies into ([`MAX_DIPOLES`]) before the
//! routes' clearance check builds the obstacles: a value that passes here cannot make
//! the steel expansion, the physics or the route follower panic, loop or allocate
//! without bound (the fuzz `world` harness holds them to that).

use std::collections::{BTreeMap, BTreeSet};

use super::{
    Conveyor, FloorMesh, Material, Obstacle, ObstacleKind, Pillars, RackBlock, Route, SteelMember,
    World, ROUTE_CLEARANCE_M, ROUTE_MAX_SPEED_MPS,
};
use crate::error::{Error, Result};
use crate::steel::{dipole_bound, MAX_DIPOLES};

/// Largest coordinate or length anywhere in a world, m: 10 km, more than any
/// building, small enough that products of lengths stay far from overflow.
pub const MAX_EXTENT_M: f64 = 1e4;
/// Largest Earth's-field component, µT (Earth's is at most 65 µT).
pub const MAX_EARTH_UT: f64 = 1e3;
/// Largest susceptibility χ (mu-metal reaches 10⁵).
pub const MAX_SUSCEPTIBILITY: f64 = 1e6;
/// Largest remanent magnetization, A/m (a neodymium magnet has about 10⁶).
pub const MAX_REMANENCE_A_PER_M: f64 = 1e7;
/// Largest σ of the remanence's logarithm.
pub const MAX_REMANENCE_LOG_SIGMA: f64 = 10.0;
/// Largest steel cross-section, cm² (1 m²).
pub const MAX_SECTION_CM2: f64 = 1e4;
/// Largest bar diameter, mm.
pub const MAX_BAR_DIAMETER_MM: f64 = 1e3;
/// Largest motor dipole moment, A·m².
pub const MAX_MOMENT_AM2: f64 = 1e6;
/// Largest growth of the dipole spacing per metre from the sensor plane.
pub const MAX_SPACING_GROWTH: f64 = 100.0;

/// Most cells one floor mesh may be lumped into: each is a dipole, so a slip in
/// `cell_m` must be an error, not a run that never finishes building the field.
const MAX_FLOOR_MESH_CELLS: f64 = 4e6;
/// Most obstacle boxes a world may have (rack rows, pillars, conveyors): each
/// route segment is checked against each, and physics holds one collider each.
pub const MAX_OBSTACLES: usize = 10_000;

impl World {
    pub(crate) fn validate(&self) -> Result<()> {
        check_floor(self)?;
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
        for m in &self.steel {
            check_steel(m, &self.materials)?;
        }
        check_dipoles(self)?;
        check_obstacle_count(self)?;
        check_routes(self)
    }
}

fn invalid(what: String) -> Result<()> {
    Err(Error::Invalid { what })
}

/// A length: positive and at most [`MAX_EXTENT_M`].
fn positive(name: &str, v: f64) -> Result<()> {
    positive_at_most(name, v, MAX_EXTENT_M)
}

fn positive_at_most(name: &str, v: f64, max: f64) -> Result<()> {
    if v > 0.0 && v <= max {
        Ok(())
    } else {
        invalid(format!(
            "{name} must be a positive number up to {max}, got {v}"
        ))
    }
}

/// A finite number in [min, max] (NaN is in no range).
fn in_range(name: &str, v: f64, min: f64, max: f64) -> Result<()> {
    if (min..=max).contains(&v) {
        Ok(())
    } else {
        invalid(format!("{name} must be in [{min}, {max}], got {v}"))
    }
}

/// A coordinate, m: within ±[`MAX_EXTENT_M`].
fn coordinate(name: &str, v: f64) -> Result<()> {
    in_range(name, v, -MAX_EXTENT_M, MAX_EXTENT_M)
}

fn point(name: &str, p: [f64; 2]) -> Result<()> {
    coordinate(&format!("{name}[0]"), p[0])?;
    coordinate(&format!("{name}[1]"), p[1])
}

fn known_material(materials: &BTreeMap<String, Material>, owner: &str, name: &str) -> Result<()> {
    if materials.contains_key(name) {
        Ok(())
    } else {
        invalid(format!("{owner} uses unknown material '{name}'"))
    }
}

fn check_floor(world: &World) -> Result<()> {
    positive("size_m[0]", world.size_m[0])?;
    positive("size_m[1]", world.size_m[1])?;
    in_range("wall_height_m", world.wall_height_m, 0.0, MAX_EXTENT_M)
}

/// Earth's field and the dipole spacing.
fn check_magnetics(world: &World) -> Result<()> {
    if !world
        .earth
        .field_ut
        .iter()
        .all(|v| (-MAX_EARTH_UT..=MAX_EARTH_UT).contains(v))
    {
        return invalid(format!(
            "earth.field_ut must be finite, each component within ±{MAX_EARTH_UT} µT"
        ));
    }
    let m = &world.magnetics;
    positive("magnetics.spacing_m", m.spacing_m)?;
    in_range(
        "magnetics.spacing_growth",
        m.spacing_growth,
        0.0,
        MAX_SPACING_GROWTH,
    )?;
    coordinate("magnetics.sensor_height_m", m.sensor_height_m)
}

fn check_materials(materials: &BTreeMap<String, Material>) -> Result<()> {
    for (name, m) in materials {
        let field = |k: &str| format!("material '{name}' {k}");
        in_range(
            &field("susceptibility"),
            m.susceptibility,
            0.0,
            MAX_SUSCEPTIBILITY,
        )?;
        in_range(
            &field("remanence_a_per_m"),
            m.remanence_a_per_m,
            0.0,
            MAX_REMANENCE_A_PER_M,
        )?;
        in_range(
            &field("remanence_log_sigma"),
            m.remanence_log_sigma,
            0.0,
            MAX_REMANENCE_LOG_SIGMA,
        )?;
        positive(&field("remanence_patch_m"), m.remanence_patch_m)?;
    }
    Ok(())
}

/// The steel's counts and lengths multiplied out, before anything is built.
fn check_dipoles(world: &World) -> Result<()> {
    let bound = dipole_bound(world);
    if bound <= MAX_DIPOLES as f64 {
        Ok(())
    } else {
        invalid(format!(
            "the steel would expand into up to {bound:.3e} dipoles, more than the {MAX_DIPOLES} a world may hold; use a coarser magnetics.spacing_m or fewer members"
        ))
    }
}

fn check_racks(r: &RackBlock, materials: &BTreeMap<String, Material>) -> Result<()> {
    known_material(materials, &format!("racks '{}'", r.name), &r.material)?;
    let field = |k: &str| format!("racks '{}' {k}", r.name);
    point(&field("origin_m"), r.origin_m)?;
    for (k, v) in [
        ("row_pitch_m", r.row_pitch_m),
        ("bay_length_m", r.bay_length_m),
        ("depth_m", r.depth_m),
        ("height_m", r.height_m),
        ("upright_width_m", r.upright_width_m),
        ("beam_width_m", r.beam_width_m),
    ] {
        positive(&field(k), v)?;
    }
    for (k, v) in [
        ("upright_section_cm2", r.upright_section_cm2),
        ("beam_section_cm2", r.beam_section_cm2),
    ] {
        positive_at_most(&field(k), v, MAX_SECTION_CM2)?;
    }
    for &z in &r.beam_levels_m {
        coordinate(&field("beam_levels_m"), z)?;
    }
    // The blocks' far corner must stay in range too.
    let (u0, v0) = r.origin_uv();
    let far = r.uv_to_map(
        u0 + r.bays as f64 * r.bay_length_m,
        v0 + r.rows as f64 * r.row_pitch_m,
    );
    coordinate(
        &field("far corner x (origin, bays × bay_length_m, rows × row_pitch_m)"),
        far[0],
    )?;
    coordinate(
        &field("far corner y (origin, bays × bay_length_m, rows × row_pitch_m)"),
        far[1],
    )?;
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
    let field = |k: &str| format!("pillars '{}' {k}", p.name);
    for (k, v) in [("size_m", p.size_m), ("height_m", p.height_m)] {
        positive(&field(k), v)?;
    }
    positive_at_most(
        &field("bar_diameter_mm"),
        p.bar_diameter_mm,
        MAX_BAR_DIAMETER_MM,
    )?;
    for &c in &p.positions_m {
        point(&field("positions_m"), c)?;
    }
    coordinate(&field("rebar_base_z_m"), p.rebar_base_z_m)?;
    in_range(&field("cover_m"), p.cover_m, 0.0, MAX_EXTENT_M)?;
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
    let field = |k: &str| format!("conveyor '{}' {k}", c.name);
    point(&field("start_m"), c.start_m)?;
    point(&field("end_m"), c.end_m)?;
    for (k, v) in [
        ("width_m", c.width_m),
        ("height_m", c.height_m),
        ("rail_width_m", c.rail_width_m),
        ("leg_spacing_m", c.leg_spacing_m),
        ("leg_width_m", c.leg_width_m),
    ] {
        positive(&field(k), v)?;
    }
    for (k, v) in [
        ("rail_section_cm2", c.rail_section_cm2),
        ("leg_section_cm2", c.leg_section_cm2),
    ] {
        positive_at_most(&field(k), v, MAX_SECTION_CM2)?;
    }
    for m in &c.motors {
        coordinate(&field("motor z_m"), m.z_m)?;
        in_range(
            &field("motor moment_am2"),
            m.moment_am2,
            -MAX_MOMENT_AM2,
            MAX_MOMENT_AM2,
        )?;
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
    let field = |k: &str| format!("floor_mesh '{}' {k}", f.name);
    for (k, v) in [
        ("depth_m", f.depth_m),
        ("cell_m", f.cell_m),
        ("bar_pitch_m", f.bar_pitch_m),
    ] {
        positive(&field(k), v)?;
    }
    positive_at_most(
        &field("bar_diameter_mm"),
        f.bar_diameter_mm,
        MAX_BAR_DIAMETER_MM,
    )?;
    point(&field("region_m[0]"), f.region_m[0])?;
    point(&field("region_m[1]"), f.region_m[1])?;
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

/// A generic member: known material, finite ends in range, a length, and a section.
/// It is not an obstacle, so nothing checks it against the routes.
fn check_steel(m: &SteelMember, materials: &BTreeMap<String, Material>) -> Result<()> {
    known_material(materials, &format!("steel '{}'", m.name), &m.material)?;
    let field = |k: &str| format!("steel '{}' {k}", m.name);
    for (k, p) in [("a_m", m.a_m), ("b_m", m.b_m)] {
        for (i, v) in p.iter().enumerate() {
            coordinate(&field(&format!("{k}[{i}]")), *v)?;
        }
    }
    positive_at_most(&field("section_cm2"), m.section_cm2, MAX_SECTION_CM2)?;
    positive(&field("width_m"), m.width_m)?;
    if m.a_m == m.b_m {
        return invalid(format!("steel '{}': a_m and b_m coincide", m.name));
    }
    Ok(())
}

fn check_obstacle_count(world: &World) -> Result<()> {
    let count = world.racks.iter().map(|r| r.rows as f64).sum::<f64>()
        + world
            .pillars
            .iter()
            .map(|p| p.positions_m.len() as f64)
            .sum::<f64>()
        + world.conveyors.len() as f64;
    if count <= MAX_OBSTACLES as f64 {
        Ok(())
    } else {
        invalid(format!(
            "the world has {count} obstacles (rack rows, pillars, conveyors), more than the {MAX_OBSTACLES} it may hold"
        ))
    }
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
    // Before the comparisons below, which NaN passes.
    for (i, &w) in route.waypoints_m.iter().enumerate() {
        point(&format!("route '{}' waypoint {i}", route.name), w)?;
    }
    if route.length_m() <= 0.0 {
        return invalid(format!(
            "route '{}' has no length: its waypoints all coincide",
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

/// Shortest distance in the floor plane between a segment and a box's footprint:
/// zero where the segment enters the box, else the least distance from a vertex of
/// one to the other (two disjoint convex shapes are closest at a vertex). Exact and
/// O(1); sampling the segment every 2 cm cost a route of long segments past a
/// thousand obstacles minutes of validation.
pub(crate) fn segment_box_distance(a: [f64; 2], b: [f64; 2], o: &Obstacle) -> f64 {
    let (cx, cy) = (o.center_m[0], o.center_m[1]);
    let (hx, hy) = (o.half_extents_m[0], o.half_extents_m[1]);
    let point_box = |p: [f64; 2]| {
        let dx = ((p[0] - cx).abs() - hx).max(0.0);
        let dy = ((p[1] - cy).abs() - hy).max(0.0);
        dx.hypot(dy)
    };
    if enters_box(a, b, [cx - hx, cx + hx], [cy - hy, cy + hy]) {
        return 0.0;
    }
    let corners = [
        [cx - hx, cy - hy],
        [cx + hx, cy - hy],
        [cx - hx, cy + hy],
        [cx + hx, cy + hy],
    ];
    corners
        .iter()
        .map(|&c| point_segment_distance(c, a, b))
        .chain([point_box(a), point_box(b)])
        .fold(f64::INFINITY, f64::min)
}

/// Whether the segment a → b meets the rectangle [x0, x1] × [y0, y1]
/// (Liang–Barsky clipping).
fn enters_box(a: [f64; 2], b: [f64; 2], xs: [f64; 2], ys: [f64; 2]) -> bool {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, d, [lo, hi]) in [(a[0], b[0] - a[0], xs), (a[1], b[1] - a[1], ys)] {
        if d == 0.0 {
            if p < lo || p > hi {
                return false;
            }
            continue;
        }
        let (mut u, mut v) = ((lo - p) / d, (hi - p) / d);
        if u > v {
            std::mem::swap(&mut u, &mut v);
        }
        t0 = t0.max(u);
        t1 = t1.min(v);
        if t0 > t1 {
            return false;
        }
    }
    true
}

fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - (a[0] + t * dx)).hypot(p[1] - (a[1] + t * dy))
}

#[cfg(test)]
mod tests;
