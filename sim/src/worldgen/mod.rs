//! Procedural worlds: one seed → one ordinary world file (TOML), byte for byte.
//!
//! ```text
//! seed ─> ChaCha8 ─> kind, size, axis ─> layout::Plan (bands: racks / pillars /
//!                    conveyors / open bays) ─> layout::parts, slab meshes, free
//!                    steel members ─> routes (survey, localization loop)
//!                 ─> Earth's field (dipole Earth at a latitude)
//!                 ─> steel density scaled to an anomaly target ─> World ─> TOML
//! ```
//!
//! Every value is drawn from the seed in a fixed order, then replaced by any the
//! caller gives, so `--latitude-deg` or `--anomaly-ut` change nothing else. The file
//! is the truth: the generator serializes the world, parses its own text back and
//! measures that, so what it reports is what every other command will load.

mod earth;
mod layout;
mod routes;
mod steel;

use std::str::FromStr;

use rand::{Rng, SeedableRng};

use crate::error::{Error, Result};
use crate::world::{Axis, Magnetics, World};

pub use earth::{dipole_earth_ut, B0_UT};
pub use steel::{anomaly_std_ut, MAX_DENSITY_SCALE};

/// The building kinds the generator draws from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Rack rows with aisles, a few pillar lines and conveyors, a full slab mesh.
    Warehouse,
    /// Wide open bays between pillar lines, a partial mesh with steel-free strips,
    /// overhead crane rails.
    Hall,
    /// Conveyor lines, pillars, some racks, patches of mesh and buried pipes at
    /// any angle.
    Plant,
    /// A parking deck: pillar grid, wide lanes, a heavy slab mesh, ramp beams overhead.
    Parking,
}

impl Kind {
    pub const ALL: [Kind; 4] = [Kind::Warehouse, Kind::Hall, Kind::Plant, Kind::Parking];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Warehouse => "warehouse",
            Kind::Hall => "hall",
            Kind::Plant => "plant",
            Kind::Parking => "parking",
        }
    }
}

impl FromStr for Kind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Kind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| Error::Invalid {
                what: format!("unknown world kind '{s}' (known: warehouse, hall, plant, parking)"),
            })
    }
}

/// What the caller fixes; everything left `None` is drawn from the seed.
#[derive(Clone, Debug, Default)]
pub struct Params {
    pub seed: u64,
    pub kind: Option<Kind>,
    /// Magnetic latitude, degrees in [−90, 90]. Drawn in [−70, 70].
    pub latitude_deg: Option<f64>,
    /// Target |B| standard deviation over the floor at the sensor height, µT. Drawn
    /// log-uniform in [1, 15].
    pub anomaly_ut: Option<f64>,
    /// Floor size, m, each side in [[`MIN_SIDE_M`], [`MAX_SIDE_M`]]. Drawn in 20–80 m.
    pub size_m: Option<[f64; 2]>,
    /// Grain of the slab mesh's remanence (its patch size), m, in [0.2, 5]: how fast
    /// the floor's field varies. Drawn per kind in 0.5–2 m.
    pub grain_m: Option<f64>,
}

/// Smallest floor side, m: two aisles and a band across, two cross paths along.
pub const MIN_SIDE_M: f64 = 6.0;
/// Largest floor side, m: the field's cost grows with the area.
pub const MAX_SIDE_M: f64 = 200.0;
/// Largest anomaly target, µT: a |B| spread beyond Earth's whole field is no building.
pub const MAX_ANOMALY_UT: f64 = 50.0;

/// A generated world: its file's text and the world parsed from it.
pub struct Generated {
    pub text: String,
    pub world: World,
    /// The anomaly std measured on the generated file, µT.
    pub anomaly_ut: f64,
}

impl Params {
    /// Each bad parameter is one message naming it.
    pub fn check(&self) -> Result<()> {
        let bad = |what: String| Err(Error::Invalid { what });
        if let Some(l) = self.latitude_deg {
            if !(-90.0..=90.0).contains(&l) {
                return bad(format!("latitude must be in [-90, 90] degrees, got {l}"));
            }
        }
        if let Some(a) = self.anomaly_ut {
            if !(a > 0.0 && a <= MAX_ANOMALY_UT) {
                return bad(format!(
                    "anomaly must be a positive |B| std up to {MAX_ANOMALY_UT} µT, got {a}"
                ));
            }
        }
        if let Some(s) = self.size_m {
            if !s.iter().all(|v| (MIN_SIDE_M..=MAX_SIDE_M).contains(v)) {
                return bad(format!(
                    "size must be two sides of {MIN_SIDE_M}–{MAX_SIDE_M} m, got {s:?}"
                ));
            }
        }
        if let Some(g) = self.grain_m {
            if !(0.2..=5.0).contains(&g) {
                return bad(format!("grain must be in [0.2, 5] m, got {g}"));
            }
        }
        Ok(())
    }

    /// The `magsim world generate` options that reproduce this world.
    pub fn command_line(&self) -> String {
        let mut s = format!("magsim world generate --seed {}", self.seed);
        if let Some(k) = self.kind {
            s += &format!(" --kind {}", k.name());
        }
        if let Some(l) = self.latitude_deg {
            s += &format!(" --latitude-deg {l}");
        }
        if let Some(a) = self.anomaly_ut {
            s += &format!(" --anomaly-ut {a}");
        }
        if let Some([x, y]) = self.size_m {
            s += &format!(" --size-m {x},{y}");
        }
        if let Some(g) = self.grain_m {
            s += &format!(" --grain-m {g}");
        }
        s
    }
}

/// Generate the world of `params`.
pub fn generate(params: &Params) -> Result<Generated> {
    params.check()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(params.seed);
    // Every draw happens, in this order, whether or not the caller fixes it.
    let kind = Kind::ALL[rng.random_range(0..4)];
    let kind = params.kind.unwrap_or(kind);
    let sizes = [
        rng.random_range(20.0..80.0f64),
        rng.random_range(20.0..80.0f64),
    ];
    let size_m = params.size_m.unwrap_or(sizes.map(layout::cm));
    let latitude = rng.random_range(-70.0..70.0f64);
    let latitude_deg = params
        .latitude_deg
        .unwrap_or((latitude * 10.0).round() / 10.0);
    let declination_deg = (rng.random_range(-15.0..15.0f64) * 10.0).round() / 10.0;
    let anomaly = rng.random_range(1.0f64.ln()..15.0f64.ln()).exp();
    let anomaly_ut = params
        .anomaly_ut
        .unwrap_or((anomaly * 100.0).round() / 100.0);
    let grain = steel::grain_m(kind, &mut rng);
    let grain_m = params.grain_m.unwrap_or(grain);
    let axis = if rng.random_bool(0.5) {
        Axis::X
    } else {
        Axis::Y
    };
    let pitch_m = (rng.random_range(0.5..1.5f64) * 20.0).round() / 20.0;
    let loop_speed_mps = (rng.random_range(0.5..1.5f64) * 10.0).round() / 10.0;
    let magnetic_seed: u64 = rng.random();

    let (len_u, len_v) = match axis {
        Axis::X => (size_m[0], size_m[1]),
        Axis::Y => (size_m[1], size_m[0]),
    };
    let plan = layout::Plan::draw(axis, len_u, len_v, &steel::mix(kind), &mut rng);
    if plan.bands.is_empty() {
        return Err(Error::Invalid {
            what: format!("a {size_m:?} m floor is too narrow for two aisles and a band"),
        });
    }
    let parts = layout::parts(&plan, &mut rng);
    let loose = steel::loose_steel(kind, size_m, grain_m, &mut rng);
    let survey = routes::survey(&plan, pitch_m, 1.0);
    let localization = routes::localization(&plan, pitch_m, loop_speed_mps, &mut rng);
    let world = World {
        name: format!("{}-s{}", kind.name(), params.seed),
        description: format!(
            "generated {}: {} m x {} m, rows along {}",
            kind.name(),
            size_m[0],
            size_m[1],
            if axis == Axis::X { "x" } else { "y" }
        ),
        size_m,
        wall_height_m: layout::cm(rng.random_range(4.0..10.0)),
        earth: crate::world::Earth {
            field_ut: dipole_earth_ut(latitude_deg, declination_deg),
        },
        magnetics: Magnetics {
            seed: magnetic_seed,
            ..Default::default()
        },
        materials: loose.materials,
        racks: parts.racks,
        pillars: parts.pillars,
        conveyors: parts.conveyors,
        floor_mesh: loose.floor_mesh,
        steel: loose.members,
        movers: Vec::new(),
        mains: None,
        changes: Vec::new(),
        routes: vec![localization, survey],
    };
    let mut world = world;
    steel::prune_materials(&mut world);
    let unit = World::from_parsed(world)?;
    let scale = steel::density_for(&unit, anomaly_ut)?;
    let scaled = steel::scaled(&unit, scale);
    let body = toml::to_string(&scaled).map_err(|e| Error::Invalid {
        what: format!("cannot write the generated world: {e}"),
    })?;
    let world = World::from_str(&body)?;
    let measured = anomaly_std_ut(&world);
    let header = format!(
        "# Generated by `{}` (magsim {}, sim::worldgen).\n\
         # Kind {}, {} m x {} m, rows along {}; {} bands across the floor.\n\
         # Earth: centred-dipole model (B0 = {B0_UT} µT) at magnetic latitude {latitude_deg}°,\n\
         #   declination {declination_deg}°: B = (H sin D, H cos D, -2 B0 sin lat), H = B0 cos lat.\n\
         # Steel density x{scale:.4} for a |B| std of {anomaly_ut} µT over the floor at {} m;\n\
         #   measured on this file: {measured:.3} µT. Mesh grain {grain_m} m.\n\
         # Survey line pitch {pitch_m} m at 1 m/s; localization loop at {loop_speed_mps} m/s.\n\n",
        params.command_line(),
        env!("CARGO_PKG_VERSION"),
        kind.name(),
        size_m[0],
        size_m[1],
        if axis == Axis::X { "x" } else { "y" },
        plan.bands.len(),
        world.magnetics.sensor_height_m,
    );
    Ok(Generated {
        text: header + &body,
        world,
        anomaly_ut: measured,
    })
}

#[cfg(test)]
mod tests;
