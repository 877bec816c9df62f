//! The steel a generated world has besides its bands (slab meshes, free members at
//! any angle), its materials, and the density scaling that sets its anomaly.
//!
//! Scaling every steel volume by s (sections × s, bar diameters × √s, motor
//! moments × s) scales every dipole moment by s and nothing else: positions, the
//! remanence draws and the demagnetizing factors of profiles (set by widths and
//! lengths) are unchanged; a bar's diameter is also its width, but across a bar N
//! is ½ whatever it is, and along a slender bar N χ stays ≪ 1. The anomaly field
//! ΔB is therefore linear in s (to rounding and < 2 %), and the |B|
//! std over the floor, std |B_earth + s ΔB|, is solved for s from one evaluation
//! of ΔB by bisection.

use std::collections::BTreeMap;

use rand::Rng;

use super::layout::{cm, Mix};
use super::Kind;
use crate::error::{Error, Result};
use crate::field::DipoleSet;
use crate::world::{FloorMesh, Material, SteelMember, World};

/// How far the density may be scaled either way (×1/20 … ×20): beyond, a rack
/// upright or a rebar would stop being one (a 5 cm² upright of 100 cm²).
pub const MAX_DENSITY_SCALE: f64 = 20.0;

/// Most floor points the generator measures the anomaly on: enough for a std to
/// ±1 % (the points are correlated over ~1 m, so a 40 m floor has ~1600
/// independent ones), few enough for an 80 m floor in seconds.
const MEASURE_POINTS: f64 = 10_000.0;

/// Band mix and aisle widths of each kind.
pub fn mix(kind: Kind) -> Mix {
    let (rack, pillars, conveyor, open, aisle_m) = match kind {
        Kind::Warehouse => (0.7, 0.15, 0.1, 0.05, [2.6, 3.6]),
        Kind::Hall => (0.0, 0.5, 0.1, 0.4, [3.0, 6.0]),
        Kind::Plant => (0.15, 0.25, 0.45, 0.15, [2.6, 4.5]),
        Kind::Parking => (0.0, 0.85, 0.0, 0.15, [4.0, 6.0]),
    };
    Mix {
        rack,
        pillars,
        conveyor,
        open,
        aisle_m,
    }
}

/// The slab mesh's remanence grain, m, drawn per kind.
pub fn grain_m(kind: Kind, rng: &mut impl Rng) -> f64 {
    let [lo, hi] = match kind {
        Kind::Warehouse => [0.6, 1.5],
        Kind::Hall => [0.8, 2.0],
        Kind::Plant => [0.5, 1.5],
        Kind::Parking => [0.6, 1.2],
    };
    cm(rng.random_range(lo..hi))
}

pub struct Loose {
    pub materials: BTreeMap<String, Material>,
    pub floor_mesh: Vec<FloorMesh>,
    pub members: Vec<SteelMember>,
}

/// Materials, slab meshes and free members of a kind. Meshes: full floor
/// (warehouse, parking — heavier bars), strips with steel-free gaps (hall), a few
/// partial patches (plant). Members: buried drains (warehouse), overhead crane
/// rails (hall), buried pipes at any angle (plant), ramp beams overhead (parking).
/// Buried members lie 0.5–1.2 m down with thin walls (5–20 cm², a rail 20–40):
/// across its axis a member magnetizes to about 2 H (N = ½), so 30 cm² of steel
/// 0.35 m under the sensor gives ~300 µT and would swamp every other source.
pub fn loose_steel(kind: Kind, size_m: [f64; 2], grain_m: f64, rng: &mut impl Rng) -> Loose {
    let [sx, sy] = size_m;
    let mut materials = BTreeMap::new();
    let mut material = |name: &str, chi: f64, rem: f64, patch: f64| {
        materials.insert(
            name.to_string(),
            Material {
                susceptibility: chi,
                remanence_a_per_m: rem,
                remanence_log_sigma: 0.6,
                remanence_patch_m: patch,
            },
        );
    };
    material(
        "rack_steel",
        cm(rng.random_range(100.0..300.0)),
        cm(rng.random_range(1000.0..4000.0)),
        1.0,
    );
    material("rebar", 100.0, cm(rng.random_range(1000.0..4000.0)), 1.5);
    material(
        "frame_steel",
        200.0,
        cm(rng.random_range(1000.0..3000.0)),
        1.0,
    );
    material(
        "mesh_steel",
        100.0,
        cm(rng.random_range(2000.0..8000.0)),
        grain_m,
    );
    material(
        "member_steel",
        150.0,
        cm(rng.random_range(1000.0..5000.0)),
        1.0,
    );

    let cell_m = cm((grain_m / 3.0).min(0.25));
    let mesh = |region_m: [[f64; 2]; 2], bar_mm: f64, k: usize| FloorMesh {
        name: format!("slab mesh {k}"),
        region_m: region_m.map(|r| r.map(cm)),
        depth_m: 0.06,
        cell_m,
        bar_diameter_mm: bar_mm,
        bar_pitch_m: 0.2,
        material: "mesh_steel".into(),
    };
    let mut floor_mesh = Vec::new();
    match kind {
        Kind::Warehouse => floor_mesh.push(mesh([[0.0, sx], [0.0, sy]], 10.0, 1)),
        Kind::Parking => floor_mesh.push(mesh([[0.0, sx], [0.0, sy]], 14.0, 1)),
        Kind::Hall => {
            // Strips along x, 4–12 m wide, half of the joints a 1–3 m steel-free strip.
            let mut y = 0.0;
            while y < sy - 1.0 {
                let end = (y + rng.random_range(4.0..12.0)).min(sy);
                floor_mesh.push(mesh([[0.0, sx], [y, end]], 10.0, floor_mesh.len() + 1));
                y = end
                    + if rng.random_bool(0.5) {
                        rng.random_range(1.0..3.0)
                    } else {
                        0.0
                    };
            }
        }
        Kind::Plant => {
            for k in 0..rng.random_range(2..=4) {
                let (w, h) = (
                    sx * rng.random_range(0.3..0.7),
                    sy * rng.random_range(0.3..0.7),
                );
                let (x0, y0) = (rng.random_range(0.0..sx - w), rng.random_range(0.0..sy - h));
                floor_mesh.push(mesh([[x0, x0 + w], [y0, y0 + h]], 12.0, k + 1));
            }
        }
    }
    let point = |rng: &mut dyn rand::RngCore| {
        [
            cm(rng.random_range(0.5..sx - 0.5)),
            cm(rng.random_range(0.5..sy - 0.5)),
        ]
    };
    let mut members = Vec::new();
    let mut member =
        |name: String, a: [f64; 2], za: f64, b: [f64; 2], zb: f64, section: f64, width: f64| {
            members.push(SteelMember {
                name,
                a_m: [a[0], a[1], cm(za)],
                b_m: [b[0], b[1], cm(zb)],
                section_cm2: cm(section),
                width_m: cm(width),
                material: "member_steel".into(),
            });
        };
    match kind {
        Kind::Warehouse => {
            for k in 0..rng.random_range(0..=2) {
                let (a, b) = (point(rng), point(rng));
                member(
                    format!("drain {}", k + 1),
                    a,
                    -0.5,
                    b,
                    -0.5,
                    rng.random_range(5.0..12.0),
                    0.2,
                );
            }
        }
        Kind::Hall => {
            let z = rng.random_range(6.0..8.0);
            for (k, f) in [0.3, 0.7].into_iter().enumerate() {
                member(
                    format!("crane rail {}", k + 1),
                    [0.5, cm(f * sy)],
                    z,
                    [cm(sx - 0.5), cm(f * sy)],
                    z,
                    rng.random_range(60.0..100.0),
                    0.3,
                );
            }
            if rng.random_bool(0.5) {
                let (a, b) = (point(rng), point(rng));
                member(
                    "buried rail".into(),
                    a,
                    -0.6,
                    b,
                    -0.6,
                    rng.random_range(20.0..40.0),
                    0.15,
                );
            }
        }
        Kind::Plant => {
            for k in 0..rng.random_range(2..=6) {
                let (a, b) = (point(rng), point(rng));
                let z = -rng.random_range(0.6..1.2);
                member(
                    format!("pipe {}", k + 1),
                    a,
                    z,
                    b,
                    z,
                    rng.random_range(5.0..20.0),
                    rng.random_range(0.1..0.3),
                );
            }
        }
        Kind::Parking => {
            for k in 0..rng.random_range(2..=4) {
                let (a, b) = (point(rng), point(rng));
                member(
                    format!("ramp beam {}", k + 1),
                    a,
                    2.6,
                    b,
                    3.0,
                    rng.random_range(40.0..80.0),
                    0.3,
                );
            }
        }
    }
    Loose {
        materials,
        floor_mesh,
        members,
    }
}

/// Drop the materials no part uses.
pub fn prune_materials(world: &mut World) {
    let mut used: Vec<&str> = Vec::new();
    used.extend(world.racks.iter().map(|r| r.material.as_str()));
    used.extend(world.pillars.iter().map(|r| r.material.as_str()));
    used.extend(world.conveyors.iter().map(|r| r.material.as_str()));
    used.extend(world.floor_mesh.iter().map(|r| r.material.as_str()));
    used.extend(world.steel.iter().map(|r| r.material.as_str()));
    let used: Vec<String> = used.into_iter().map(String::from).collect();
    world.materials.retain(|k, _| used.contains(k));
}

/// The floor points the anomaly is measured on: the drivable floor at the sensor
/// height, on a grid of at most [`MEASURE_POINTS`] (0.25 m, coarser on big floors).
fn measure_points(world: &World) -> Vec<[f64; 3]> {
    let area = world.size_m[0] * world.size_m[1];
    let step = crate::field_stats::FLOOR_STEP_M.max((area / MEASURE_POINTS).sqrt());
    crate::field_stats::floor_points(world, world.magnetics.sensor_height_m, step)
}

/// std of |B_earth + s ΔB| over the samples, µT.
fn std_at(earth_t: [f64; 3], delta_t: &[[f64; 3]], s: f64) -> f64 {
    let b: Vec<f64> = delta_t
        .iter()
        .map(|d| {
            let v: [f64; 3] = std::array::from_fn(|i| earth_t[i] + s * d[i]);
            (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() * 1e6
        })
        .collect();
    crate::field_stats::Spread::of(&b).map_or(f64::NAN, |s| s.std)
}

/// The |B| std over the drivable floor at the sensor height (µT), on the
/// generator's measuring grid.
pub fn anomaly_std_ut(world: &World) -> f64 {
    let dipoles = DipoleSet::new(&crate::steel::world_dipoles(world));
    let delta = dipoles.field_many(&measure_points(world));
    std_at(world.earth_field_t(), &delta, 1.0)
}

/// The density scale s that gives a |B| std of `target_ut`, by bisection in log s
/// (the std grows with s); an error when it lies beyond ×[1/20, 20].
pub fn density_for(world: &World, target_ut: f64) -> Result<f64> {
    let dipoles = DipoleSet::new(&crate::steel::world_dipoles(world));
    let delta = dipoles.field_many(&measure_points(world));
    let earth = world.earth_field_t();
    let f = |ln_s: f64| std_at(earth, &delta, ln_s.exp()) - target_ut;
    let (mut lo, mut hi) = (-MAX_DENSITY_SCALE.ln(), MAX_DENSITY_SCALE.ln());
    if !(f(lo) <= 0.0 && f(hi) >= 0.0) {
        return Err(Error::Invalid {
            what: format!(
                "an anomaly of {target_ut} µT is out of reach for this world: its steel gives {:.2}–{:.2} µT at ×1/{MAX_DENSITY_SCALE}–×{MAX_DENSITY_SCALE} density",
                f(lo) + target_ut,
                f(hi) + target_ut
            ),
        });
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok((0.5 * (lo + hi)).exp())
}

/// Four significant digits, as the file writes scaled sizes.
fn sig4(v: f64) -> f64 {
    if v == 0.0 {
        return 0.0;
    }
    let e = 10f64.powi(3 - v.abs().log10().floor() as i32);
    (v * e).round() / e
}

/// The world with every steel volume scaled by `s` (module doc).
pub fn scaled(world: &World, s: f64) -> World {
    let mut w = world.clone();
    let r = s.sqrt();
    for b in &mut w.racks {
        b.upright_section_cm2 = sig4(b.upright_section_cm2 * s);
        b.beam_section_cm2 = sig4(b.beam_section_cm2 * s);
    }
    for p in &mut w.pillars {
        p.bar_diameter_mm = sig4(p.bar_diameter_mm * r);
    }
    for c in &mut w.conveyors {
        c.rail_section_cm2 = sig4(c.rail_section_cm2 * s);
        c.leg_section_cm2 = sig4(c.leg_section_cm2 * s);
        for m in &mut c.motors {
            m.moment_am2 = sig4(m.moment_am2 * s);
        }
    }
    for m in &mut w.floor_mesh {
        m.bar_diameter_mm = sig4(m.bar_diameter_mm * r);
    }
    for m in &mut w.steel {
        m.section_cm2 = sig4(m.section_cm2 * s);
    }
    w
}
