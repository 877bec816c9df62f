//! Steel to dipoles.
//!
//! Every steel member is a straight bar of cross-section A from `a` to `b`. Its
//! magnetization is induced by Earth's field through the member's demagnetizing
//! factors plus a remanent part:
//!
//! ```text
//! M = χ_a (H·â) â + χ_t (H − (H·â) â) + M_rem,   χ_eff = χ / (1 + N χ),   H = B_earth / μ0
//! ```
//!
//! with N_a ≈ (ln 2k − 1) / k² along the axis of a member of aspect ratio k = L / w
//! (a prolate spheroid's limit) and N_t = (1 − N_a) / 2 across it. The remanence is
//! piecewise uniform over patches of `remanence_patch_m`, each with a random
//! direction and a log-normal magnitude, drawn from the world's magnetic seed.
//! Interactions between members are neglected.
//!
//! A uniformly magnetized bar acts outside like poles at its ends, and a chain of
//! dipoles with moment M·A·Δs per piece reproduces it when Δs is fine against the
//! distance to the sensors. The spacing is therefore `spacing_m` near the sensor
//! plane and grows with the distance from it (`spacing_growth`).

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, LogNormal, UnitSphere};

use crate::field::{Dipole, MU0};
use crate::world::{Magnetics, Material, World};

/// One straight steel member.
#[derive(Clone, Copy, Debug)]
pub struct Member {
    pub a: [f64; 3],
    pub b: [f64; 3],
    /// Steel cross-section, m².
    pub section_m2: f64,
    /// Outer width of the profile, m (for the demagnetizing factor).
    pub width_m: f64,
}

impl Member {
    fn length(&self) -> f64 {
        norm(sub(self.b, self.a))
    }
}

/// The world's field (Earth's plus its dipoles), tiled over its floor: what runs
/// sample, and what a true-field map is made of.
pub fn world_field(world: &World, dipoles: &[Dipole]) -> crate::field::TiledField {
    floor_tiled(
        world,
        crate::field::FieldModel::new(world.earth_field_t(), dipoles),
    )
}

/// `exact` tiled over the world's floor with the default tiles.
pub fn floor_tiled(world: &World, exact: crate::field::FieldModel) -> crate::field::TiledField {
    crate::field::TiledField::new(
        exact,
        [[0.0, world.size_m[0]], [0.0, world.size_m[1]]],
        Default::default(),
    )
}

/// Most dipoles a world may expand into: 5·10⁶ (240 MB, a hundred times the
/// warehouse's 41 000). Every field sample sums over them, so a world past it is a
/// slip in a spacing or a count, refused by validation before anything is built.
pub const MAX_DIPOLES: usize = 5_000_000;

/// An upper bound on the dipoles [`world_dipoles`] makes, computed from the counts
/// and lengths alone (nothing is allocated): a member of length L expands into at
/// most L / spacing + its remanence patches + 1 pieces. Infinite where the counts
/// or lengths are.
pub fn dipole_bound(world: &World) -> f64 {
    let spacing = world.magnetics.spacing_m;
    let member = |length: f64, material: &str| {
        let patch = world
            .materials
            .get(material)
            .map_or(1.0, |m| m.remanence_patch_m);
        length.abs() / spacing + (length.abs() / patch).ceil().max(1.0) + 1.0
    };
    let mut total = 0.0;
    for b in &world.racks {
        let (rows, bays) = (b.rows as f64, b.bays as f64);
        let uprights = rows * (bays + 1.0) * 3.0;
        let beams = rows * bays * 2.0 * b.beam_levels_m.len() as f64;
        total += uprights * member(b.height_m, &b.material)
            + beams * member(b.bay_length_m, &b.material);
    }
    for p in &world.pillars {
        let bars = p.positions_m.len() as f64 * p.bars as f64;
        total += bars * member(p.height_m - p.rebar_base_z_m, &p.material);
    }
    for c in &world.conveyors {
        let len = (c.end_m[0] - c.start_m[0]).hypot(c.end_m[1] - c.start_m[1]);
        let legs = 2.0 * ((len / c.leg_spacing_m).floor() + 1.0);
        total += 2.0 * member(len, &c.material)
            + legs * member(c.height_m, &c.material)
            + c.motors.len() as f64;
    }
    for m in &world.floor_mesh {
        let [[x0, x1], [y0, y1]] = m.region_m;
        let cells = |a: f64, b: f64| ((b - a) / m.cell_m).round().max(1.0);
        total += cells(x0, x1) * cells(y0, y1);
    }
    for s in &world.steel {
        total += member(norm(sub(s.b_m, s.a_m)), &s.material);
    }
    if total.is_nan() {
        f64::INFINITY
    } else {
        total
    }
}

/// All of a world's dipoles, in a fixed order (racks, pillars, conveyors, each in
/// file order, then the generic steel members), so the same world gives the same list on every machine.
pub fn world_dipoles(world: &World) -> Vec<Dipole> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(world.magnetics.seed);
    world_dipoles_with(world, &mut rng)
}

/// [`world_dipoles`] with the remanence drawn from `rng` (an added part of
/// [`crate::changes`] has a stream of its own).
pub fn world_dipoles_with(world: &World, rng: &mut rand_chacha::ChaCha8Rng) -> Vec<Dipole> {
    expand_world(world, rng, &mut |_, _| {})
}

/// Each rack block's, conveyor's and steel member's own dipoles in
/// [`world_dipoles`], by name.
pub fn world_part_dipoles(world: &World) -> Vec<(String, Vec<Dipole>)> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(world.magnetics.seed);
    let mut ranges = Vec::new();
    let all = expand_world(world, &mut rng, &mut |name, range| {
        ranges.push((name.to_string(), range))
    });
    ranges
        .into_iter()
        .map(|(name, range)| (name, all[range].to_vec()))
        .collect()
}

/// The expansion; `part(name, range)` is told where each rack block's, conveyor's
/// and steel member's dipoles are in the list.
fn expand_world(
    world: &World,
    rng: &mut rand_chacha::ChaCha8Rng,
    part: &mut dyn FnMut(&str, std::ops::Range<usize>),
) -> Vec<Dipole> {
    let h_earth = world.earth_field_t().map(|b| b / MU0);
    let mut out = Vec::new();
    let expand = |members: &[Member],
                  material: &Material,
                  rng: &mut rand_chacha::ChaCha8Rng,
                  out: &mut Vec<Dipole>| {
        for m in members {
            expand_member(m, material, h_earth, &world.magnetics, rng, out);
        }
    };
    for block in &world.racks {
        let material = &world.materials[&block.material];
        let start = out.len();
        expand(&rack_members(block), material, rng, &mut out);
        part(&block.name, start..out.len());
    }
    for pillars in &world.pillars {
        let material = &world.materials[&pillars.material];
        for &c in &pillars.positions_m {
            expand(&pillar_members(pillars, c), material, rng, &mut out);
        }
    }
    for conveyor in &world.conveyors {
        let material = &world.materials[&conveyor.material];
        let start = out.len();
        expand(&conveyor_members(conveyor), material, rng, &mut out);
        let (s, e) = (conveyor.start_m, conveyor.end_m);
        for motor in &conveyor.motors {
            let dir: [f64; 3] = UnitSphere.sample(rng);
            out.push(Dipole {
                position: [
                    s[0] + motor.at * (e[0] - s[0]),
                    s[1] + motor.at * (e[1] - s[1]),
                    motor.z_m,
                ],
                moment: dir.map(|d| d * motor.moment_am2),
            });
        }
        part(&conveyor.name, start..out.len());
    }
    for mesh in &world.floor_mesh {
        let material = &world.materials[&mesh.material];
        floor_mesh_dipoles(mesh, material, h_earth, rng, &mut out);
    }
    // Last, so the worlds that have none keep their dipoles (and bytes) unchanged.
    for s in &world.steel {
        let material = &world.materials[&s.material];
        let start = out.len();
        expand(&[steel_member(s)], material, rng, &mut out);
        part(&s.name, start..out.len());
    }
    out
}

/// One dipole per cell of a floor mesh: induced along the bars (half the steel runs
/// along x, half along y; across a bar the demagnetizing factor is 1/2) plus a
/// remanence interpolated bilinearly between random vectors on a lattice.
pub fn floor_mesh_dipoles(
    mesh: &crate::world::FloorMesh,
    material: &Material,
    h_earth: [f64; 3],
    rng: &mut impl Rng,
    out: &mut Vec<Dipole>,
) {
    let [[x0, x1], [y0, y1]] = mesh.region_m;
    let (nx, ny) = (
        ((x1 - x0) / mesh.cell_m).round().max(1.0) as usize,
        ((y1 - y0) / mesh.cell_m).round().max(1.0) as usize,
    );
    let bar_area = std::f64::consts::PI * (mesh.bar_diameter_mm * 1e-3 / 2.0).powi(2);
    // Steel volume per floor area, both layers.
    let steel_per_m2 = 2.0 * bar_area / mesh.bar_pitch_m;
    let cell_volume = steel_per_m2 * mesh.cell_m * mesh.cell_m;
    let chi = material.susceptibility;
    let (n_along, n_across) = (0.0, 0.5);
    let (chi_a, chi_t) = (chi / (1.0 + n_along * chi), chi / (1.0 + n_across * chi));
    // Along x: the x-bars (half the steel) carry χ_a, the y-bars χ_t; same for y; z is
    // across every bar.
    let induced = [
        0.5 * (chi_a + chi_t) * h_earth[0],
        0.5 * (chi_a + chi_t) * h_earth[1],
        chi_t * h_earth[2],
    ];
    let lattice = material.remanence_patch_m;
    let (lx, ly) = (
        ((x1 - x0) / lattice).ceil() as usize + 1,
        ((y1 - y0) / lattice).ceil() as usize + 1,
    );
    let lognormal = LogNormal::new(
        material.remanence_a_per_m.max(1e-30).ln(),
        material.remanence_log_sigma,
    )
    .unwrap_or_else(|_| LogNormal::new(0.0, 0.0).expect("valid parameters"));
    let knots: Vec<[f64; 3]> = (0..lx * ly)
        .map(|_| {
            let dir: [f64; 3] = UnitSphere.sample(rng);
            let mag = if material.remanence_a_per_m > 0.0 {
                lognormal.sample(rng)
            } else {
                0.0
            };
            dir.map(|d| d * mag)
        })
        .collect();
    for j in 0..ny {
        for i in 0..nx {
            let (x, y) = (
                x0 + (i as f64 + 0.5) * mesh.cell_m,
                y0 + (j as f64 + 0.5) * mesh.cell_m,
            );
            let (u, v) = ((x - x0) / lattice, (y - y0) / lattice);
            let (iu, iv) = (
                (u.floor() as usize).min(lx - 2),
                (v.floor() as usize).min(ly - 2),
            );
            let (fu, fv) = (u - iu as f64, v - iv as f64);
            let k = |a: usize, b: usize| knots[b * lx + a];
            let rem: [f64; 3] = std::array::from_fn(|c| {
                (1.0 - fu) * (1.0 - fv) * k(iu, iv)[c]
                    + fu * (1.0 - fv) * k(iu + 1, iv)[c]
                    + (1.0 - fu) * fv * k(iu, iv + 1)[c]
                    + fu * fv * k(iu + 1, iv + 1)[c]
            });
            out.push(Dipole {
                position: [x, y, -mesh.depth_m],
                moment: std::array::from_fn(|c| (induced[c] + rem[c]) * cell_volume),
            });
        }
    }
}

/// Uprights at every frame (front and back of each row) and beams at every level.
pub fn rack_members(block: &crate::world::RackBlock) -> Vec<Member> {
    let mut out = Vec::new();
    let up_a = block.upright_section_cm2 * 1e-4;
    let beam_a = block.beam_section_cm2 * 1e-4;
    let at = |u: f64, v: f64, z: f64| {
        let [x, y] = block.uv_to_map(u, v);
        [x, y, z]
    };
    let (ou, ov) = block.origin_uv();
    // A back-to-back double row has uprights on both faces and along its spine.
    let faces = [0.0, block.depth_m / 2.0, block.depth_m];
    for row in 0..block.rows {
        let v0 = ov + row as f64 * block.row_pitch_m;
        for frame in 0..=block.bays {
            let u = ou + frame as f64 * block.bay_length_m;
            for &fv in &faces {
                out.push(Member {
                    a: at(u, v0 + fv, 0.0),
                    b: at(u, v0 + fv, block.height_m),
                    section_m2: up_a,
                    width_m: block.upright_width_m,
                });
            }
        }
        for bay in 0..block.bays {
            let u0 = ou + bay as f64 * block.bay_length_m;
            for &fv in &[0.0, block.depth_m] {
                for &z in &block.beam_levels_m {
                    out.push(Member {
                        a: at(u0, v0 + fv, z),
                        b: at(u0 + block.bay_length_m, v0 + fv, z),
                        section_m2: beam_a,
                        width_m: block.beam_width_m,
                    });
                }
            }
        }
    }
    out
}

/// A world's generic steel members as [`Member`]s.
pub fn steel_member(s: &crate::world::SteelMember) -> Member {
    Member {
        a: s.a_m,
        b: s.b_m,
        section_m2: s.section_cm2 * 1e-4,
        width_m: s.width_m,
    }
}

/// Vertical bars of a pillar's rebar cage: four at the corners, the rest spread
/// along the sides.
pub fn pillar_members(p: &crate::world::Pillars, center: [f64; 2]) -> Vec<Member> {
    let half = p.size_m / 2.0 - p.cover_m;
    let area = std::f64::consts::PI * (p.bar_diameter_mm * 1e-3 / 2.0).powi(2);
    // Walk the cage's perimeter (length 8·half) and place bars evenly from a corner.
    (0..p.bars)
        .map(|k| {
            let s = k as f64 / p.bars as f64 * 8.0 * half;
            let (side, t) = (
                (s / (2.0 * half)).floor() as usize % 4,
                s % (2.0 * half) - half,
            );
            let (dx, dy) = match side {
                0 => (-half + (t + half), -half),
                1 => (half, -half + (t + half)),
                2 => (half - (t + half), half),
                _ => (-half, half - (t + half)),
            };
            Member {
                a: [center[0] + dx, center[1] + dy, p.rebar_base_z_m],
                b: [center[0] + dx, center[1] + dy, p.height_m],
                section_m2: area,
                width_m: p.bar_diameter_mm * 1e-3,
            }
        })
        .collect()
}

/// Two side rails at the belt's height and legs down to the floor.
pub fn conveyor_members(c: &crate::world::Conveyor) -> Vec<Member> {
    let (s, e) = (c.start_m, c.end_m);
    let len = ((e[0] - s[0]).powi(2) + (e[1] - s[1]).powi(2)).sqrt();
    let (ux, uy) = ((e[0] - s[0]) / len, (e[1] - s[1]) / len);
    let (nx, ny) = (-uy * c.width_m / 2.0, ux * c.width_m / 2.0);
    let mut out = Vec::new();
    for side in [-1.0, 1.0] {
        let (ox, oy) = (side * nx, side * ny);
        out.push(Member {
            a: [s[0] + ox, s[1] + oy, c.height_m],
            b: [e[0] + ox, e[1] + oy, c.height_m],
            section_m2: c.rail_section_cm2 * 1e-4,
            width_m: c.rail_width_m,
        });
        let legs = (len / c.leg_spacing_m).floor() as usize;
        for k in 0..=legs {
            let t = (k as f64 * c.leg_spacing_m).min(len);
            let (x, y) = (s[0] + ux * t + ox, s[1] + uy * t + oy);
            out.push(Member {
                a: [x, y, 0.0],
                b: [x, y, c.height_m],
                section_m2: c.leg_section_cm2 * 1e-4,
                width_m: c.leg_width_m,
            });
        }
    }
    out
}

/// Demagnetizing factors (along, across) of a member of aspect ratio k = L / w.
pub fn demagnetizing_factors(length: f64, width: f64) -> (f64, f64) {
    let k = (length / width).max(1.0);
    // The prolate-spheroid expression, exact for k → ∞ and 1/3 at k = 1 only
    // approximately; clamp into its physical range.
    let along = if k > 1.5 {
        ((2.0 * k).ln() - 1.0) / (k * k)
    } else {
        1.0 / 3.0
    };
    let along = along.clamp(0.0, 1.0 / 3.0);
    (along, (1.0 - along) / 2.0)
}

fn expand_member(
    m: &Member,
    material: &Material,
    h_earth: [f64; 3],
    magnetics: &Magnetics,
    rng: &mut impl Rng,
    out: &mut Vec<Dipole>,
) {
    let length = m.length();
    if length <= 0.0 {
        return;
    }
    let axis = sub(m.b, m.a).map(|v| v / length);
    let (n_along, n_across) = demagnetizing_factors(length, m.width_m);
    let chi = material.susceptibility;
    let (chi_a, chi_t) = (chi / (1.0 + n_along * chi), chi / (1.0 + n_across * chi));
    let h_along = dot(h_earth, axis);
    let induced: [f64; 3] = std::array::from_fn(|i| {
        chi_a * h_along * axis[i] + chi_t * (h_earth[i] - h_along * axis[i])
    });
    let lognormal = LogNormal::new(
        material.remanence_a_per_m.max(1e-30).ln(),
        material.remanence_log_sigma,
    )
    .unwrap_or_else(|_| LogNormal::new(0.0, 0.0).expect("valid parameters"));
    let patches = (length / material.remanence_patch_m).ceil().max(1.0) as usize;
    let remanence: Vec<[f64; 3]> = (0..patches)
        .map(|_| {
            let dir: [f64; 3] = UnitSphere.sample(rng);
            let mag = if material.remanence_a_per_m > 0.0 {
                lognormal.sample(rng)
            } else {
                0.0
            };
            dir.map(|d| d * mag)
        })
        .collect();
    let patch_len = length / patches as f64;
    // Walk along the member with a spacing refined near the sensor plane; pieces
    // never straddle a remanence patch boundary.
    let mut t = 0.0;
    while t < length - 1e-9 {
        let z = m.a[2] + axis[2] * t;
        let spacing = (magnetics.spacing_m
            + magnetics.spacing_growth * (z - magnetics.sensor_height_m).abs())
        .max(magnetics.spacing_m);
        let patch = ((t / patch_len + 1e-9).floor() as usize).min(patches - 1);
        let patch_end = ((patch + 1) as f64 * patch_len).min(length);
        let step = spacing.min(patch_end - t);
        let mid = t + step / 2.0;
        let volume = m.section_m2 * step;
        let mag: [f64; 3] = std::array::from_fn(|i| induced[i] + remanence[patch][i]);
        out.push(Dipole {
            position: std::array::from_fn(|i| m.a[i] + axis[i] * mid),
            moment: std::array::from_fn(|i| mag[i] * volume),
        });
        t += step;
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldModel;

    #[test]
    fn demagnetizing_factors_sum_to_one() {
        for (l, w) in [(5.0, 0.09), (1.0, 1.0), (8.0, 0.025)] {
            let (a, t) = demagnetizing_factors(l, w);
            assert!((a + 2.0 * t - 1.0).abs() < 1e-12);
            assert!(a <= t);
        }
    }

    #[test]
    fn a_dipole_chain_acts_like_poles_at_its_ends() {
        // A vertical bar magnetized along its axis (induced by a vertical H, no
        // remanence): outside, B ≈ μ0/4π · q (r̂₊/r₊² − r̂₋/r₋²), q = M A.
        let m = Member {
            a: [0.0, 0.0, 0.0],
            b: [0.0, 0.0, 5.0],
            section_m2: 5e-4,
            width_m: 0.09,
        };
        let material = Material {
            susceptibility: 100.0,
            remanence_a_per_m: 0.0,
            remanence_log_sigma: 0.0,
            remanence_patch_m: 100.0,
        };
        let magnetics = Magnetics {
            seed: 0,
            spacing_m: 0.02,
            spacing_growth: 0.0,
            sensor_height_m: 0.2,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut dipoles = Vec::new();
        expand_member(
            &m,
            &material,
            [0.0, 0.0, 40.0],
            &magnetics,
            &mut rng,
            &mut dipoles,
        );
        let (n_along, _) = demagnetizing_factors(5.0, 0.09);
        let m_z = 100.0 / (1.0 + n_along * 100.0) * 40.0;
        let total_z: f64 = dipoles.iter().map(|d| d.moment[2]).sum();
        assert!(
            (total_z / (5e-4 * 5.0) - m_z).abs() < 1e-9 * m_z,
            "the chain carries M·V"
        );
        let q = m_z * 5e-4;
        let model = FieldModel::new([0.0; 3], &dipoles);
        for p in [[0.5, 0.0, 0.2], [0.3, 0.4, -0.3], [1.0, 0.0, 2.5]] {
            let pole = |at: [f64; 3], q: f64| {
                let r = sub(p, at);
                let n = norm(r);
                r.map(|v| 1e-7 * q * v / n.powi(3))
            };
            let (top, foot) = (pole([0.0, 0.0, 5.0], q), pole([0.0, 0.0, 0.0], -q));
            let b = model.field(p);
            let expected: [f64; 3] = std::array::from_fn(|i| top[i] + foot[i]);
            let err = norm(sub(b, expected));
            assert!(
                err < 0.01 * norm(expected),
                "at {p:?}: {b:?} vs {expected:?}"
            );
        }
    }

    #[test]
    fn rack_upright_foot_gives_about_a_microtesla_at_half_a_metre() {
        // docs/architecture.md's rough figure ("Field notes") for the induced part of a 5 cm² upright.
        let m = Member {
            a: [0.0, 0.0, 0.0],
            b: [0.0, 0.0, 5.0],
            section_m2: 5e-4,
            width_m: 0.09,
        };
        let material = Material {
            susceptibility: 200.0,
            remanence_a_per_m: 0.0,
            remanence_log_sigma: 0.0,
            remanence_patch_m: 1.0,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut dipoles = Vec::new();
        let h = [0.0, 20e-6 / MU0, -44e-6 / MU0];
        expand_member(
            &m,
            &material,
            h,
            &Magnetics::default(),
            &mut rng,
            &mut dipoles,
        );
        let b = FieldModel::new([0.0; 3], &dipoles).field([0.5, 0.0, 0.0]);
        let ut = norm(b) * 1e6;
        assert!((0.5..2.0).contains(&ut), "{ut} µT");
    }
}
