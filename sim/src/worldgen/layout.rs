//! The floor plan of a generated world, drawn in the (u, v) frame of its main axis:
//! u along the rows (x or y of the map), v across them.
//!
//! ```text
//!  v ↑  wall ─────────────────────────────────────────────── wall
//!       │ cross │ aisle (free)                        │ cross │
//!       │ path  │ band: rack row / pillar line /      │ path  │
//!       │ (free)│       conveyor / open bay           │ (free)│
//!       │       │ aisle (free)  …                     │       │
//!       └───────┴─────────────────────────────────────┴───────┴──→ u
//!       0       c                                     L_u − c   L_u
//! ```
//!
//! Obstacle bands span only u ∈ [c, L_u − c], so the two cross paths and the aisles
//! between the bands are free rectangles: a route segment kept inside one of them,
//! [`CLEARANCE_M`] from its edges, is clear by construction (routes.rs).

use rand::Rng;

use crate::world::{Axis, Conveyor, Motor, Pillars, RackBlock};

/// Distance routes keep from obstacle bands, m: the world's 0.6 m clearance plus
/// 5 cm for rounding every coordinate to the centimetre in the file.
pub const CLEARANCE_M: f64 = crate::world::ROUTE_CLEARANCE_M + 0.05;
/// Distance routes keep from the walls, m (the validator wants 0.6 m).
pub const WALL_MARGIN_M: f64 = 0.75;

/// What occupies one band across the floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BandKind {
    Rack,
    Pillars,
    Conveyor,
    /// No obstacle: the aisles either side merge into an open bay.
    Open,
}

#[derive(Clone, Copy, Debug)]
pub struct Band {
    pub kind: BandKind,
    pub v0: f64,
    pub v1: f64,
}

/// A floor plan: the main axis, the extents along and across it, the cross paths'
/// width and the bands in order of v.
#[derive(Clone, Debug)]
pub struct Plan {
    pub axis: Axis,
    pub len_u: f64,
    pub len_v: f64,
    pub cross_m: f64,
    pub bands: Vec<Band>,
}

/// Relative weights of the band kinds, and the aisle widths (m), of one building kind.
pub struct Mix {
    pub rack: f64,
    pub pillars: f64,
    pub conveyor: f64,
    pub open: f64,
    pub aisle_m: [f64; 2],
}

/// Rounded to the centimetre, as every length in a generated file is.
pub fn cm(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

impl Plan {
    /// Draw the bands across `len_v` and the cross paths' width. The first band is
    /// never open, so there are always at least two free intervals (aisles).
    pub fn draw(axis: Axis, len_u: f64, len_v: f64, mix: &Mix, rng: &mut impl Rng) -> Self {
        let cross_m = cm(rng.random_range(3.0..5.0f64).min(0.25 * len_u).max(1.5));
        let aisle =
            |rng: &mut dyn rand::RngCore| cm(rng.random_range(mix.aisle_m[0]..mix.aisle_m[1]));
        let mut bands = Vec::new();
        let mut v = aisle(rng);
        loop {
            let total = mix.rack + mix.pillars + mix.conveyor + mix.open;
            let mut pick = rng.random_range(0.0..total);
            let mut kind = BandKind::Open;
            for (k, w) in [
                (BandKind::Rack, mix.rack),
                (BandKind::Pillars, mix.pillars),
                (BandKind::Conveyor, mix.conveyor),
            ] {
                if pick < w {
                    kind = k;
                    break;
                }
                pick -= w;
            }
            if bands.is_empty() && kind == BandKind::Open {
                kind = BandKind::Pillars;
            }
            let width = cm(match kind {
                BandKind::Rack => {
                    if rng.random_bool(0.7) {
                        rng.random_range(2.0..2.4)
                    } else {
                        rng.random_range(1.0..1.2)
                    }
                }
                BandKind::Pillars => rng.random_range(0.4..0.8),
                BandKind::Conveyor => rng.random_range(0.6..1.0),
                BandKind::Open => rng.random_range(3.0..8.0),
            });
            let next = aisle(rng);
            if v + width + next > len_v {
                // A small floor gets at least one line of slim pillars if it fits.
                let slim = 0.4;
                if bands.is_empty() && v + slim + mix.aisle_m[0] <= len_v {
                    bands.push(Band {
                        kind: BandKind::Pillars,
                        v0: cm(v),
                        v1: cm(v + slim),
                    });
                }
                break;
            }
            bands.push(Band {
                kind,
                v0: cm(v),
                v1: cm(v + width),
            });
            v += width + next;
        }
        Self {
            axis,
            len_u,
            len_v,
            cross_m,
            bands,
        }
    }

    /// A (u, v) point in map x, y.
    pub fn to_map(&self, u: f64, v: f64) -> [f64; 2] {
        match self.axis {
            Axis::X => [cm(u), cm(v)],
            Axis::Y => [cm(v), cm(u)],
        }
    }

    /// The obstacle-free intervals of v between the bands (open bays merged), each
    /// narrowed to where a route may run: [`CLEARANCE_M`] from a band,
    /// [`WALL_MARGIN_M`] from a wall.
    pub fn free_intervals(&self) -> Vec<[f64; 2]> {
        let mut out = Vec::new();
        let mut lo = WALL_MARGIN_M;
        for b in self.bands.iter().filter(|b| b.kind != BandKind::Open) {
            out.push([lo, b.v0 - CLEARANCE_M]);
            lo = b.v1 + CLEARANCE_M;
        }
        out.push([lo, self.len_v - WALL_MARGIN_M]);
        out
    }

    /// Where a route may run inside each cross path, as u intervals (low end, high end).
    pub fn cross_paths(&self) -> [[f64; 2]; 2] {
        [
            [WALL_MARGIN_M, self.cross_m - CLEARANCE_M],
            [
                self.len_u - self.cross_m + CLEARANCE_M,
                self.len_u - WALL_MARGIN_M,
            ],
        ]
    }

    /// The u span of the bands.
    fn band_span(&self) -> [f64; 2] {
        [self.cross_m, self.len_u - self.cross_m]
    }
}

/// The obstacles of the bands, as world parts.
#[derive(Default)]
pub struct Parts {
    pub racks: Vec<RackBlock>,
    pub pillars: Vec<Pillars>,
    pub conveyors: Vec<Conveyor>,
}

/// Fill each band with its steel: rack rows (bays of 1.8–3.0 m, uprights of
/// 3–8 cm²), pillar lines (4–9 m apart, rebar cages of 8–16 bars), conveyors
/// (with 1–3 drive motors). A rack band too short for one bay becomes a pillar line.
pub fn parts(plan: &Plan, rng: &mut impl Rng) -> Parts {
    let mut out = Parts::default();
    let [u0, u1] = plan.band_span();
    for (i, band) in plan.bands.iter().enumerate() {
        let width = band.v1 - band.v0;
        let mut kind = band.kind;
        let bay = cm(rng.random_range(1.8..3.0));
        let bays = ((u1 - u0) / bay).floor() as usize;
        if kind == BandKind::Rack && bays == 0 {
            kind = BandKind::Pillars;
        }
        match kind {
            BandKind::Rack => {
                let start = u0 + ((u1 - u0) - bays as f64 * bay) / 2.0;
                let height = cm(rng.random_range(3.0..8.0));
                let levels = ((height - 0.15) / 1.5).floor() as usize + 1;
                out.racks.push(RackBlock {
                    name: format!("rack row {}", i + 1),
                    origin_m: plan.to_map(start, band.v0),
                    along: plan.axis,
                    rows: 1,
                    row_pitch_m: cm(width + 1.0),
                    bays,
                    bay_length_m: bay,
                    depth_m: cm(width),
                    height_m: height,
                    beam_levels_m: (0..levels).map(|k| cm(0.15 + 1.5 * k as f64)).collect(),
                    upright_section_cm2: cm(rng.random_range(3.0..8.0)),
                    upright_width_m: cm(rng.random_range(0.07..0.11)),
                    beam_section_cm2: cm(rng.random_range(3.0..6.0)),
                    beam_width_m: cm(rng.random_range(0.1..0.13)),
                    material: "rack_steel".into(),
                });
            }
            BandKind::Pillars => {
                let size = cm(width.min(0.8));
                let spacing = rng.random_range(4.0..9.0);
                let n = (((u1 - u0 - size) / spacing).floor() as usize + 1).max(1);
                let step = if n > 1 {
                    (u1 - u0 - size) / (n - 1) as f64
                } else {
                    0.0
                };
                let first = if n > 1 {
                    u0 + size / 2.0
                } else {
                    (u0 + u1) / 2.0
                };
                let v = (band.v0 + band.v1) / 2.0;
                out.pillars.push(Pillars {
                    name: format!("pillar line {}", i + 1),
                    positions_m: (0..n)
                        .map(|k| plan.to_map(first + k as f64 * step, v))
                        .collect(),
                    size_m: size,
                    height_m: cm(rng.random_range(4.0..10.0)),
                    rebar_base_z_m: cm(-rng.random_range(0.3..1.0)),
                    bars: 4 * rng.random_range(2..=4),
                    bar_diameter_mm: cm(rng.random_range(16.0..32.0)),
                    cover_m: 0.05,
                    material: "rebar".into(),
                });
            }
            BandKind::Conveyor => {
                let v = (band.v0 + band.v1) / 2.0;
                let motors = rng.random_range(1..=3);
                out.conveyors.push(Conveyor {
                    name: format!("conveyor {}", i + 1),
                    start_m: plan.to_map(u0, v),
                    end_m: plan.to_map(u1, v),
                    width_m: cm(width),
                    height_m: cm(rng.random_range(0.6..1.0)),
                    rail_section_cm2: cm(rng.random_range(6.0..10.0)),
                    rail_width_m: 0.12,
                    leg_spacing_m: cm(rng.random_range(1.2..2.0)),
                    leg_section_cm2: cm(rng.random_range(3.0..5.0)),
                    leg_width_m: 0.06,
                    material: "frame_steel".into(),
                    motors: (0..motors)
                        .map(|k| Motor {
                            at: cm((k as f64 + 0.5) / motors as f64),
                            z_m: 0.5,
                            moment_am2: cm(rng.random_range(0.5..3.0)),
                        })
                        .collect(),
                });
            }
            BandKind::Open => {}
        }
    }
    out
}
