//! A changing building: moving magnetic bodies on routes of their own (`[[movers]]`
//! in the world file), a mains field (`[mains]`) and parts changed since the survey
//! (`[[changes]]`, [`crate::changes`]). Their field at a sensor is added to what it
//! reads and written alone to `/truth/disturbance/<i>` (in `mag_<i>`);
//! `/truth/mag/<i>` stays the surveyed building's, as a survey maps it.
//!
//! ```toml
//! [[movers]]
//! name = "forklift"
//! route_m = [[6.0, 2.0], [40.0, 2.0]]  # a polyline, driven there and back from start_s
//! speed_mps = 1.5
//! start_s = 20.0                       # parked at the first point until then
//! height_m = 0.6                       # its dipole's height above the floor
//! moment_per_field_am2_per_ut = 0.7    # steel magnetised by Earth's field: m = k · B_earth
//! motor_moment_am2 = [0.0, 0.0, 2.0]   # its motor and battery, fixed in map
//! size_m = [2.2, 1.05, 2.1]            # optional: a solid body (length, width, height)
//!
//! [mains]
//! amplitude_ut = 0.1                   # peak
//! frequency_hz = 50.0
//! phase_rad = 0.3
//! direction = [0.0, 0.0, 1.0]          # a uniform field along this ...
//! # cable_xy_m = [20.0, 10.0]          # ... or a vertical cable: azimuthal, amplitude at 1 m, ∝ 1/r
//! ```
//!
//! A steel sphere of volume V in a field B has m = 3 V B / µ₀ (χ ≫ 1): a forklift's
//! 0.3 m³ of steel gives k ≈ 0.7 A·m² per µT, about 35 A·m² in a 50 µT field.

use serde::{Deserialize, Serialize};

use crate::changes::Effect;
use crate::drive::Polyline;
use crate::error::{Error, Result};
use crate::field::{dipole_field, Dipole};
use crate::world::validate::{MAX_EXTENT_M, MAX_MOMENT_AM2};
use crate::world::World;

mod body;
use body::body_collision;

/// Most movers a world may hold: each one's field is summed at every sensor on
/// every step, outside the building's tiles (a thousand movers cost as much as
/// the near-field sum of the warehouse's steel).
pub const MAX_MOVERS: usize = 1000;

/// `/truth/disturbance/<i>`: the movers' and the mains' field at sensor i, in `mag_<i>`.
pub fn truth_topic(index: usize) -> String {
    format!("/truth/disturbance/{index}")
}

/// A moving magnetic body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mover {
    pub name: String,
    pub route_m: Vec<[f64; 2]>,
    pub speed_mps: f64,
    #[serde(default)]
    pub start_s: f64,
    pub height_m: f64,
    /// Induced moment per µT of Earth's field, A·m²/µT.
    #[serde(default)]
    pub moment_per_field_am2_per_ut: f64,
    #[serde(default)]
    pub motor_moment_am2: [f64; 3],
    /// Its body, m: length along its route, width, height. With a size it is a
    /// solid box in physics, driven along its route (forwards out, in reverse
    /// back, turning in place at a corner), which the robot cannot pass through; its
    /// route must keep the whole box clear of the building. Without one it is
    /// magnetic only, a point for the route check.
    #[serde(default)]
    pub size_m: Option<[f64; 3]>,
}

/// A mains (AC) field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mains {
    /// Peak amplitude, µT (uniform), or at 1 m from the cable.
    pub amplitude_ut: f64,
    pub frequency_hz: f64,
    #[serde(default)]
    pub phase_rad: f64,
    /// The uniform field's direction (normalised here); ignored with a cable.
    #[serde(default = "vertical")]
    pub direction: [f64; 3],
    /// A vertical cable at this floor position instead of a uniform field.
    #[serde(default)]
    pub cable_xy_m: Option<[f64; 2]>,
}

fn vertical() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

impl Mover {
    pub fn path(&self) -> Polyline {
        Polyline::new(self.route_m.clone())
    }

    /// Where the mover is at `t_s`, m: parked at the route's start until `start_s`,
    /// then back and forth along it at `speed_mps`.
    pub fn position_m(&self, t_s: f64) -> [f64; 3] {
        self.position_on(&self.path(), t_s)
    }

    fn position_on(&self, path: &Polyline, t_s: f64) -> [f64; 3] {
        let [x, y] = path.point_at(self.arc_at(path, t_s));
        [x, y, self.height_m]
    }

    /// Where its body is at `t_s`: the floor position (m) and the heading of the
    /// segment it is on (rad). Out and back it keeps the segment's forward heading,
    /// as a forklift reverses without turning round.
    pub fn floor_pose_on(&self, path: &Polyline, t_s: f64) -> ([f64; 2], f64) {
        let s = self.arc_at(path, t_s);
        (path.point_at(s), path.heading_at(s))
    }

    /// How far along its route it is at `t_s`, m.
    fn arc_at(&self, path: &Polyline, t_s: f64) -> f64 {
        let length = path.length_m();
        let travelled = (t_s - self.start_s).max(0.0) * self.speed_mps;
        let mut s = if length > 0.0 {
            travelled % (2.0 * length)
        } else {
            0.0
        };
        if s > length {
            s = 2.0 * length - s;
        }
        s
    }

    /// The mover's moment, A·m²: induced by Earth's field plus its motor's.
    pub fn moment_am2(&self, earth_ut: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|k| {
            self.moment_per_field_am2_per_ut * earth_ut[k] + self.motor_moment_am2[k]
        })
    }
}

impl Mains {
    /// The mains field at `p_in_map_m` and `t_s`, T in `map`.
    pub fn field_t(&self, p_in_map_m: [f64; 3], t_s: f64) -> [f64; 3] {
        let wave = (std::f64::consts::TAU * self.frequency_hz * t_s + self.phase_rad).sin()
            * self.amplitude_ut
            * 1e-6;
        match self.cable_xy_m {
            // Biot–Savart of a long straight current: azimuthal, ∝ 1/r.
            Some([cx, cy]) => {
                let (dx, dy) = (p_in_map_m[0] - cx, p_in_map_m[1] - cy);
                let r2 = (dx * dx + dy * dy).max(1e-6);
                [-dy / r2 * wave, dx / r2 * wave, 0.0]
            }
            None => {
                let d = self.direction;
                let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                d.map(|c| c / n * wave)
            }
        }
    }
}

/// A run's disturbances, set up once: the movers' paths and moments, the changes'
/// signed dipoles ([`crate::changes`]) and the mains field.
pub struct Sources<'a> {
    mains: Option<&'a Mains>,
    movers: Vec<(&'a Mover, Polyline, [f64; 3])>,
    changes: &'a [Effect],
}

/// The disturbances at one instant: the movers placed, the changes that happened.
pub struct Instant<'a> {
    sources: &'a Sources<'a>,
    t_s: f64,
    movers: Vec<Dipole>,
}

impl<'a> Sources<'a> {
    /// `None` for a world without movers, mains or changes.
    pub fn new(world: &'a World, changes: &'a [Effect]) -> Option<Self> {
        any(world).then(|| Self {
            mains: world.mains.as_ref(),
            movers: world
                .movers
                .iter()
                .map(|m| (m, m.path(), m.moment_am2(world.earth.field_ut)))
                .collect(),
            changes,
        })
    }

    pub fn at(&self, t_s: f64) -> Instant<'_> {
        Instant {
            sources: self,
            t_s,
            movers: self
                .movers
                .iter()
                .map(|(mover, path, moment)| Dipole {
                    position: mover.position_on(path, t_s),
                    moment: *moment,
                })
                .collect(),
        }
    }
}

impl Instant<'_> {
    /// The mains field alone at `p_in_map_m`, `lag_s` before this instant, T in
    /// `map`; `None` for a world without mains. A sensor that converts its axes one
    /// after another reads each at its own instant (the readout's
    /// [`crate::sensor_model::Readout::read_lagged`]).
    pub fn mains_t(&self, p_in_map_m: [f64; 3], lag_s: f64) -> Option<[f64; 3]> {
        self.sources
            .mains
            .map(|m| m.field_t(p_in_map_m, self.t_s - lag_s))
    }

    /// Their field at `p_in_map_m`, T in `map`: the mains', the movers', the
    /// changes' in that order.
    pub fn field_t(&self, p_in_map_m: [f64; 3]) -> [f64; 3] {
        let mut b = self
            .sources
            .mains
            .map(|m| m.field_t(p_in_map_m, self.t_s))
            .unwrap_or([0.0; 3]);
        for d in &self.movers {
            let f = dipole_field(d, p_in_map_m);
            for k in 0..3 {
                b[k] += f[k];
            }
        }
        for change in self.sources.changes {
            if change.happened(self.t_s) {
                let f = change.field_t(p_in_map_m);
                for k in 0..3 {
                    b[k] += f[k];
                }
            }
        }
        b
    }
}

/// Whether a world has any disturbance.
pub fn any(world: &World) -> bool {
    world.mains.is_some() || !world.movers.is_empty() || !world.changes.is_empty()
}

/// Check the movers and the mains; `text` (the world file, when there is one)
/// places the error on the line of the mover's `name`.
pub fn check(world: &World, text: &str) -> Result<()> {
    if world.movers.len() > MAX_MOVERS {
        let line = text
            .lines()
            .enumerate()
            .filter(|(_, l)| l.trim() == "[[movers]]")
            .nth(MAX_MOVERS)
            .map(|(i, _)| i + 1);
        return Err(Error::Parse {
            path: None,
            line,
            message: format!(
                "the world has {} movers, more than the {MAX_MOVERS} it may hold",
                world.movers.len()
            ),
        });
    }
    let obstacles = if world.movers.is_empty() {
        Vec::new()
    } else {
        world.obstacles()
    };
    for mover in &world.movers {
        let at = |what: String| {
            let needle = format!("\"{}\"", mover.name);
            let line = text
                .lines()
                .position(|l| l.trim_start().starts_with("name") && l.contains(&needle))
                .map(|i| i + 1);
            Error::Parse {
                path: None,
                line,
                message: format!("mover '{}': {what}", mover.name),
            }
        };
        let finite = mover.route_m.iter().flatten().all(|v| v.is_finite())
            && [
                mover.speed_mps,
                mover.start_s,
                mover.height_m,
                mover.moment_per_field_am2_per_ut,
            ]
            .iter()
            .chain(&mover.motor_moment_am2)
            .all(|v| v.is_finite());
        if !finite || mover.route_m.len() < 2 || mover.speed_mps <= 0.0 || mover.start_s < 0.0 {
            return Err(at(
                "needs two or more finite route points, speed_mps > 0, start_s ≥ 0 and finite moments"
                    .into(),
            ));
        }
        let moment = mover.moment_am2(world.earth.field_ut);
        let moment = moment.iter().map(|m| m * m).sum::<f64>().sqrt();
        if moment > MAX_MOMENT_AM2 {
            return Err(at(format!(
                "its moment is {moment:.3e} A·m², more than {MAX_MOMENT_AM2:e} (a loaded 40 t lorry has about 10³)"
            )));
        }
        if mover
            .size_m
            .is_some_and(|s| s.iter().any(|v| *v > MAX_EXTENT_M))
        {
            return Err(at(format!("size_m is larger than {MAX_EXTENT_M} m")));
        }
        let solid = || {
            obstacles
                .iter()
                .filter(|o| o.kind != crate::world::ObstacleKind::Wall)
        };
        match mover.size_m {
            None => {
                for (i, w) in mover.route_m.windows(2).enumerate() {
                    for o in solid() {
                        if crate::world::validate::segment_box_distance(w[0], w[1], o) <= 0.0 {
                            return Err(at(format!(
                                "route segment {i} ({:?} → {:?}) crosses a {:?} at ({:.2}, {:.2})",
                                w[0], w[1], o.kind, o.center_m[0], o.center_m[1]
                            )));
                        }
                    }
                }
            }
            Some(size) => {
                if !size.iter().all(|v| v.is_finite() && *v > 0.0) {
                    return Err(at(format!(
                        "size_m (length, width, height) must be positive and finite, got {size:?}"
                    )));
                }
                if let Some(what) = body_collision(&mover.route_m, size, solid(), world.size_m) {
                    return Err(at(what));
                }
            }
        }
    }
    if let Some(m) = &world.mains {
        let d = m.direction;
        let ok = m.amplitude_ut.is_finite()
            && m.amplitude_ut >= 0.0
            && m.frequency_hz.is_finite()
            && m.frequency_hz > 0.0
            && m.phase_rad.is_finite()
            && d.iter().all(|v| v.is_finite())
            && d.iter().map(|v| v * v).sum::<f64>() > 0.0
            && m.cable_xy_m.is_none_or(|c| c.iter().all(|v| v.is_finite()));
        if !ok {
            let line = text
                .lines()
                .position(|l| l.trim() == "[mains]")
                .map(|i| i + 1);
            return Err(Error::Parse {
                path: None,
                line,
                message:
                    "[mains]: amplitude_ut ≥ 0, frequency_hz > 0, a non-zero direction, all finite"
                        .into(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn forklift() -> Mover {
        Mover {
            name: "forklift".into(),
            route_m: vec![[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]],
            speed_mps: 2.0,
            start_s: 3.0,
            height_m: 0.5,
            moment_per_field_am2_per_ut: 0.5,
            motor_moment_am2: [0.0, 0.0, 1.0],
            size_m: None,
        }
    }

    #[test]
    fn a_mover_parks_then_drives_there_and_back() {
        let m = forklift();
        assert_eq!(m.position_m(0.0), [0.0, 0.0, 0.5]);
        assert_eq!(m.position_m(5.0), [4.0, 0.0, 0.5]);
        assert_eq!(m.position_m(3.0 + 6.0), [10.0, 2.0, 0.5]);
        // 15 m of route: at 20 m travelled it is 5 m back from the end.
        assert_eq!(m.position_m(13.0), [10.0, 0.0, 0.5]);
        assert_eq!(m.moment_am2([20.0, 0.0, -40.0]), [10.0, 0.0, -19.0]);
    }

    #[test]
    fn mains_is_a_sine_and_a_cable_falls_as_one_over_r() {
        let uniform = Mains {
            amplitude_ut: 0.1,
            frequency_hz: 50.0,
            phase_rad: std::f64::consts::FRAC_PI_2,
            direction: [0.0, 3.0, 4.0],
            cable_xy_m: None,
        };
        let b = uniform.field_t([1.0, 2.0, 3.0], 0.0);
        assert!((b[1] - 0.06e-6).abs() < 1e-18 && (b[2] - 0.08e-6).abs() < 1e-18);
        let cable = Mains {
            cable_xy_m: Some([0.0, 0.0]),
            ..uniform
        };
        let near = cable.field_t([1.0, 0.0, 0.0], 0.0);
        let far = cable.field_t([0.0, 2.0, 0.0], 0.0);
        assert!((near[1] - 0.1e-6).abs() < 1e-18, "{near:?}");
        assert!(
            (far[0] + 0.05e-6).abs() < 1e-18,
            "{far:?}: azimuthal, half at 2 m"
        );
    }
}

#[cfg(test)]
mod limit_tests {
    use super::*;

    fn with_movers(block: &str, n: usize) -> (String, Result<World>) {
        let text = format!("{}{}", crate::world::WAREHOUSE_TOML, block.repeat(n));
        let world = World::from_str(&text);
        (text, world)
    }

    #[test]
    fn more_movers_than_a_world_may_hold_are_refused_at_the_first_too_many() {
        let block = "\n[[movers]]\nname = \"cart\"\nroute_m = [[4.0, 9.6], [10.0, 9.6]]\n\
                     speed_mps = 1.0\nheight_m = 0.3\n";
        let (text, world) = with_movers(block, MAX_MOVERS + 1);
        let err = world.unwrap_err().to_string();
        let line = text
            .lines()
            .enumerate()
            .filter(|(_, l)| *l == "[[movers]]")
            .nth(MAX_MOVERS)
            .unwrap()
            .0
            + 1;
        assert!(
            err.contains(&format!(":{line}: ")) && err.contains("1001 movers, more than the 1000"),
            "{err}"
        );
        assert!(with_movers(block, 2).1.is_ok());
    }

    #[test]
    fn an_impossible_mover_moment_or_size_is_refused() {
        let block = |extra: &str| {
            format!(
                "\n[[movers]]\nname = \"cart\"\nroute_m = [[4.0, 9.6], [10.0, 9.6]]\n\
                 speed_mps = 1.0\nheight_m = 0.3\n{extra}"
            )
        };
        let err = with_movers(&block("motor_moment_am2 = [0.0, 0.0, 1e7]\n"), 1)
            .1
            .unwrap_err()
            .to_string();
        assert!(err.contains("mover 'cart': its moment is 1.000e7"), "{err}");
        let err = with_movers(&block("size_m = [1.0, 0.5, 2e4]\n"), 1)
            .1
            .unwrap_err()
            .to_string();
        assert!(err.contains("size_m is larger than"), "{err}");
        let err = with_movers(&block("size_m = [1.0, 0.0, 1.0]\n"), 1)
            .1
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("size_m (length, width, height) must be positive"),
            "{err}"
        );
    }
}
