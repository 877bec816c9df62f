//! Worlds: a TOML description of a building (floor, walls, racks, pillars,
//! conveyors, Earth's field, named routes), loaded as `from_file` → `from_str` →
//! `from_parsed`.
//!
//! A world file describes steel physically (dimensions, cross-sections, material);
//! [`crate::steel`] turns it into dipoles and [`World::obstacles`] into boxes for
//! physics. The remanent magnetization is part of the building, so it is drawn from
//! the world's own `magnetics.seed`, not from a run's seed: a survey and a later
//! localization run see the same field.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

pub mod validate;

/// A whole world file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Floor extent from the origin, m: x in [0, size[0]], y in [0, size[1]].
    pub size_m: [f64; 2],
    /// Perimeter walls (non-magnetic), with this height in m; 0 for none.
    #[serde(default = "default_wall_height")]
    pub wall_height_m: f64,
    pub earth: Earth,
    #[serde(default)]
    pub magnetics: Magnetics,
    #[serde(default)]
    pub materials: std::collections::BTreeMap<String, Material>,
    #[serde(default)]
    pub racks: Vec<RackBlock>,
    #[serde(default)]
    pub pillars: Vec<Pillars>,
    #[serde(default)]
    pub conveyors: Vec<Conveyor>,
    #[serde(default)]
    pub floor_mesh: Vec<FloorMesh>,
    /// Straight steel members at any angle (buried rails, pipes, overhead trusses):
    /// magnetic only, never obstacles.
    #[serde(default)]
    pub steel: Vec<SteelMember>,
    #[serde(default)]
    pub routes: Vec<Route>,
    /// Moving magnetic bodies ([`crate::disturbance`]); none by default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub movers: Vec<crate::disturbance::Mover>,
    /// A mains field ([`crate::disturbance`]); none by default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mains: Option<crate::disturbance::Mains>,
    /// Parts added, removed or moved since the survey ([`crate::changes`]); none by
    /// default.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub changes: Vec<crate::changes::Change>,
}

fn default_wall_height() -> f64 {
    3.0
}

/// Earth's field, a constant vector in `map`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Earth {
    /// µT, map frame (x, y on the floor, z up: negative z in the northern hemisphere).
    pub field_ut: [f64; 3],
}

/// How steel is expanded into dipoles.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Magnetics {
    /// Seed of the building's remanent magnetization. Default 1.
    pub seed: u64,
    /// Dipole spacing along a member near the sensor plane, m. Default 0.1.
    pub spacing_m: f64,
    /// Spacing grows by this fraction of the distance from the sensor plane. Default 0.3.
    pub spacing_growth: f64,
    /// Height of the sensor plane the spacing is refined for, m. Default 0.2.
    pub sensor_height_m: f64,
}

impl Default for Magnetics {
    fn default() -> Self {
        Self {
            seed: 1,
            spacing_m: 0.1,
            spacing_growth: 0.3,
            sensor_height_m: 0.2,
        }
    }
}

/// Magnetic properties of a steel grade.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Intrinsic (initial) susceptibility χ, dimensionless. Each member's effective
    /// susceptibility along and across its axis follows from its demagnetizing factors.
    pub susceptibility: f64,
    /// Median magnitude of the remanent magnetization, A/m.
    pub remanence_a_per_m: f64,
    /// Remanence magnitude is log-normal with this σ of its logarithm. Default 0.5.
    #[serde(default = "default_remanence_sigma")]
    pub remanence_log_sigma: f64,
    /// Length over which the remanence is uniform, m; it changes direction and size
    /// between patches, which makes poles along a member, not only at its ends.
    /// Default 1.0.
    #[serde(default = "default_patch")]
    pub remanence_patch_m: f64,
}

fn default_remanence_sigma() -> f64 {
    0.5
}
fn default_patch() -> f64 {
    1.0
}

/// Rows of back-to-back pallet racks, along x (the default) or along y.
///
/// Along x, a row's length (`bays × bay_length_m`) runs along x from `origin_m` and
/// successive rows step north by `row_pitch_m`; along y the same block is turned a
/// quarter: rows run north from `origin_m` and step east. `depth_m` is always across
/// the row.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RackBlock {
    pub name: String,
    /// South-west corner of the first row's footprint, m.
    pub origin_m: [f64; 2],
    /// The axis the rows run along. Default `x`.
    #[serde(default)]
    pub along: Axis,
    pub rows: usize,
    /// Distance between the south edges of successive rows, m.
    pub row_pitch_m: f64,
    pub bays: usize,
    pub bay_length_m: f64,
    /// Footprint depth of one (double) row, m.
    pub depth_m: f64,
    pub height_m: f64,
    /// Heights of the beam levels, m.
    pub beam_levels_m: Vec<f64>,
    /// Steel cross-section of one upright, cm².
    pub upright_section_cm2: f64,
    /// Outer width of an upright's profile, m (sets its demagnetizing factor).
    pub upright_width_m: f64,
    /// Steel cross-section of one beam, cm².
    pub beam_section_cm2: f64,
    /// Outer height of a beam's profile, m.
    pub beam_width_m: f64,
    pub material: String,
}

/// Reinforced-concrete pillars; their rebar cages are the steel.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pillars {
    pub name: String,
    /// Pillar centres, m.
    pub positions_m: Vec<[f64; 2]>,
    /// Side of the square section, m.
    pub size_m: f64,
    pub height_m: f64,
    /// Bottom of the rebar (it continues into the footing below the floor), m.
    pub rebar_base_z_m: f64,
    /// Number of vertical bars, spread evenly round the cage (4 at the corners first).
    pub bars: usize,
    pub bar_diameter_mm: f64,
    /// Concrete cover to the bars' centres, m.
    pub cover_m: f64,
    pub material: String,
}

/// A belt conveyor on a steel frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Conveyor {
    pub name: String,
    pub start_m: [f64; 2],
    pub end_m: [f64; 2],
    pub width_m: f64,
    pub height_m: f64,
    /// Cross-section of each of the two side rails, cm².
    pub rail_section_cm2: f64,
    pub rail_width_m: f64,
    pub leg_spacing_m: f64,
    pub leg_section_cm2: f64,
    pub leg_width_m: f64,
    pub material: String,
    /// Drive motors: permanent-magnet dipoles.
    #[serde(default)]
    pub motors: Vec<Motor>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motor {
    /// Position along the conveyor, 0 at `start_m` to 1 at `end_m`.
    pub at: f64,
    /// Height of the motor's centre, m.
    pub z_m: f64,
    /// Dipole moment magnitude, A·m² (its direction is drawn from the world seed).
    pub moment_am2: f64,
}

/// The reinforcing mesh of a concrete floor slab: two layers of bars (along x and
/// along y) just below the surface. Its steel is lumped into one dipole per square
/// cell; its remanence varies smoothly (bilinear between random vectors on a lattice
/// of the material's `remanence_patch_m`), and where it varies the mesh makes the
/// floor's anomalies, the richest signal under a ground robot.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorMesh {
    pub name: String,
    /// [[x0, x1], [y0, y1]], m.
    pub region_m: [[f64; 2]; 2],
    /// Depth of the mesh below the floor surface, m.
    pub depth_m: f64,
    /// Side of the cells the steel is lumped into, m.
    pub cell_m: f64,
    pub bar_diameter_mm: f64,
    /// Bar spacing in each layer, m.
    pub bar_pitch_m: f64,
    pub material: String,
}

/// A floor axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    #[default]
    X,
    Y,
}

impl RackBlock {
    /// `origin_m` as (along the rows, across them).
    pub fn origin_uv(&self) -> (f64, f64) {
        let [x, y] = self.origin_m;
        match self.along {
            Axis::X => (x, y),
            Axis::Y => (y, x),
        }
    }

    /// A point given as (along the rows, across them) in map x, y. Callers add
    /// offsets to [`Self::origin_uv`] themselves, in the order the x-only code did,
    /// so a block along x gives the same floating-point coordinates as before.
    pub fn uv_to_map(&self, u: f64, v: f64) -> [f64; 2] {
        match self.along {
            Axis::X => [u, v],
            Axis::Y => [v, u],
        }
    }
}

/// One straight steel member between two points, at any angle: what procedural
/// worlds use for steel the other parts do not describe (rails and pipes in the
/// slab, ramp beams, overhead trusses). It is magnetic only: it is never an
/// obstacle, so it belongs below the floor (z ≤ 0), above the robot, or inside
/// another part's footprint.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SteelMember {
    pub name: String,
    /// The member's two ends in map, m (z up; negative below the floor surface).
    pub a_m: [f64; 3],
    pub b_m: [f64; 3],
    /// Steel cross-section, cm².
    pub section_cm2: f64,
    /// Outer width of the profile, m (sets its demagnetizing factor).
    pub width_m: f64,
    pub material: String,
}

/// A named route: a polyline the robot follows.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Route {
    pub name: String,
    /// `survey` (covers the floor for mapping) or `localization`.
    pub kind: RouteKind,
    /// Cruise speed, m/s. Default 1.0.
    #[serde(default = "default_speed")]
    pub speed_mps: f64,
    /// Drive back to the first waypoint and repeat, when the run lasts longer.
    #[serde(default)]
    pub closed: bool,
    pub waypoints_m: Vec<[f64; 2]>,
}

fn default_speed() -> f64 {
    1.0
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RouteKind {
    Survey,
    Localization,
}

/// An axis-aligned box in `map`: a solid obstacle (or the floor) for physics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    pub center_m: [f64; 3],
    pub half_extents_m: [f64; 3],
    pub kind: ObstacleKind,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObstacleKind {
    Rack,
    Pillar,
    Conveyor,
    Wall,
}

impl Route {
    /// Polyline length, m (one pass; a closed route includes the way back).
    pub fn length_m(&self) -> f64 {
        let mut pts = self.waypoints_m.clone();
        if self.closed {
            pts.extend(self.waypoints_m.first().copied());
        }
        pts.windows(2)
            .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
            .sum()
    }
}

/// Clearance a route must keep from every obstacle, m: the Scout Mini's half
/// diagonal (0.43 m) plus a margin for the follower cutting corners.
pub const ROUTE_CLEARANCE_M: f64 = 0.6;

/// Fastest a route may drive, m/s: the Scout Mini's top speed.
pub const ROUTE_MAX_SPEED_MPS: f64 = 3.0;

/// Half the thickness of the perimeter walls' boxes, m (they sit outside the floor,
/// so only their inner faces matter).
const WALL_HALF_THICKNESS_M: f64 = 0.1;

impl World {
    /// Load and validate a world file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        Self::from_str(&text).map_err(|e| e.in_file(path))
    }

    /// Parse and validate a world from TOML text.
    #[allow(clippy::should_implement_trait)]
    pub fn from_str(text: &str) -> Result<Self> {
        let parsed: World = toml::from_str(text).map_err(|e| Error::Parse {
            path: None,
            line: e.span().map(|s| magsim_msgs::error::line_of(text, s.start)),
            message: e.message().to_string(),
        })?;
        // The world first (it bounds the obstacles the movers are checked against),
        // then the disturbances with the text, so that their errors name their line.
        parsed.validate()?;
        crate::disturbance::check(&parsed, text)?;
        crate::changes::check(&parsed, text)?;
        Ok(parsed)
    }

    /// Validate a world built in code.
    pub fn from_parsed(world: World) -> Result<Self> {
        world.validate()?;
        crate::disturbance::check(&world, "")?;
        crate::changes::check(&world, "")?;
        Ok(world)
    }

    /// A world file, or the embedded warehouse without one; with the TOML text, which
    /// a log carries as an attachment.
    pub fn load(path: Option<&Path>) -> Result<(Self, String)> {
        match path {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
                    path: path.into(),
                    source,
                })?;
                Ok((Self::from_str(&text).map_err(|e| e.in_file(path))?, text))
            }
            None => Ok((Self::warehouse(), WAREHOUSE_TOML.to_string())),
        }
    }

    /// The embedded default world (the warehouse).
    pub fn warehouse() -> Self {
        Self::from_str(WAREHOUSE_TOML).expect("the embedded warehouse world is valid")
    }

    pub fn route(&self, name: &str) -> Result<&Route> {
        self.routes
            .iter()
            .find(|r| r.name == name)
            .ok_or_else(|| Error::UnknownRoute {
                name: name.into(),
                available: self.routes.iter().map(|r| r.name.clone()).collect(),
            })
    }

    /// The route a run drives when none is named: the first localization route.
    pub fn default_route(&self) -> Result<&Route> {
        self.routes
            .iter()
            .find(|r| r.kind == RouteKind::Localization)
            .ok_or_else(|| Error::Invalid {
                what: format!("world '{}' has no localization route", self.name),
            })
    }

    /// The route a map is surveyed on: the first survey route.
    pub fn survey_route(&self) -> Result<&Route> {
        self.routes
            .iter()
            .find(|r| r.kind == RouteKind::Survey)
            .ok_or_else(|| Error::Invalid {
                what: format!("world '{}' has no survey route", self.name),
            })
    }

    /// Earth's field, T.
    pub fn earth_field_t(&self) -> [f64; 3] {
        self.earth.field_ut.map(|v| v * 1e-6)
    }

    /// Every solid obstacle as a box (racks as whole row footprints).
    pub fn obstacles(&self) -> Vec<Obstacle> {
        let mut out = Vec::new();
        for block in &self.racks {
            out.extend(rack_obstacles(block));
        }
        for pillars in &self.pillars {
            for p in &pillars.positions_m {
                out.push(Obstacle {
                    center_m: [p[0], p[1], pillars.height_m / 2.0],
                    half_extents_m: [
                        pillars.size_m / 2.0,
                        pillars.size_m / 2.0,
                        pillars.height_m / 2.0,
                    ],
                    kind: ObstacleKind::Pillar,
                });
            }
        }
        for c in &self.conveyors {
            out.push(conveyor_obstacle(c));
        }
        if self.wall_height_m > 0.0 {
            let [sx, sy] = self.size_m;
            let (t, h) = (WALL_HALF_THICKNESS_M, self.wall_height_m / 2.0);
            for (c, e) in [
                ([sx / 2.0, -t, h], [sx / 2.0 + 2.0 * t, t, h]),
                ([sx / 2.0, sy + t, h], [sx / 2.0 + 2.0 * t, t, h]),
                ([-t, sy / 2.0, h], [t, sy / 2.0, h]),
                ([sx + t, sy / 2.0, h], [t, sy / 2.0, h]),
            ] {
                out.push(Obstacle {
                    center_m: c,
                    half_extents_m: e,
                    kind: ObstacleKind::Wall,
                });
            }
        }
        out
    }
}

/// A rack block's rows as boxes (whole row footprints).
pub fn rack_obstacles(block: &RackBlock) -> Vec<Obstacle> {
    let length = block.bays as f64 * block.bay_length_m;
    let (u0, v0) = block.origin_uv();
    (0..block.rows)
        .map(|row| {
            let v = v0 + row as f64 * block.row_pitch_m;
            let [cx, cy] = block.uv_to_map(u0 + length / 2.0, v + block.depth_m / 2.0);
            let (hx, hy) = match block.along {
                Axis::X => (length / 2.0, block.depth_m / 2.0),
                Axis::Y => (block.depth_m / 2.0, length / 2.0),
            };
            Obstacle {
                center_m: [cx, cy, block.height_m / 2.0],
                half_extents_m: [hx, hy, block.height_m / 2.0],
                kind: ObstacleKind::Rack,
            }
        })
        .collect()
}

/// A conveyor's box.
pub fn conveyor_obstacle(c: &Conveyor) -> Obstacle {
    let (dx, dy) = (c.end_m[0] - c.start_m[0], c.end_m[1] - c.start_m[1]);
    // Conveyors run along x or y (validated), so their box is axis-aligned.
    let (hx, hy) = if dx.abs() > dy.abs() {
        (dx.abs() / 2.0, c.width_m / 2.0)
    } else {
        (c.width_m / 2.0, dy.abs() / 2.0)
    };
    Obstacle {
        center_m: [
            (c.start_m[0] + c.end_m[0]) / 2.0,
            (c.start_m[1] + c.end_m[1]) / 2.0,
            c.height_m / 2.0,
        ],
        half_extents_m: [hx, hy, c.height_m / 2.0],
        kind: ObstacleKind::Conveyor,
    }
}

/// The warehouse world, embedded so `magsim demo` needs no files.
pub const WAREHOUSE_TOML: &str = include_str!("../../worlds/warehouse.toml");
