//! A building that changed since its survey (`[[changes]]` in the world file): a
//! rack block, a conveyor line or a steel member (a pallet of steel goods, a
//! parked machine) removed or moved, a rack block or a steel member added, at a
//! time of the run.
//!
//! ```toml
//! [[changes]]
//! at_s = 0.0                  # s into the run; 0: before it starts (after the survey)
//! remove = "north line"       # a rack block, conveyor or [[steel]] member, by name
//!
//! [[changes]]
//! at_s = 30.0
//! move = "west block"         # ... moved by by_m (a translation: the steel keeps
//! by_m = [0.0, 0.4]           #     its magnetization, induced and remanent)
//!
//! [[changes]]
//! at_s = 10.0
//! [changes.add_steel]         # or [changes.add_rack], a whole [[racks]] table
//! name = "pallet of rebar"
//! a_m = [20.0, 12.2, 0.1]
//! b_m = [21.2, 12.2, 0.1]
//! section_cm2 = 40.0
//! width_m = 0.8
//! material = "rebar"
//! ```
//!
//! Both sides follow a change at the first physics step at or after `at_s`: the
//! magnetic sources (the sensors read them; `/truth/disturbance/<i>` carries their
//! field with the movers' and the mains', `/truth/mag/<i>` stays the surveyed
//! building's) and, for racks and conveyors, the physics (their boxes are removed
//! from or inserted into rapier; steel members are never obstacles). A change's field is
//! that of signed dipoles: a removed part's own dipoles negated, a moved part's
//! negated plus the same translated, an added part's from the steel expansion of
//! its table (its remanence drawn from the world's magnetic seed on stream k + 1,
//! k the change's index), so the world after a change reads exactly as the world
//! with the other parts' dipoles unchanged and that part's removed, moved or added.
//! A change of many dipoles (a rack block, a conveyor) is read through far-field
//! tiles of its own, as the building is ([`crate::field::TiledField`], within
//! 1e-10 T of the exact sum); a small one (a pallet) is summed exactly.
//! The routes must keep their clearance in the world with every change applied.

use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::field::{Dipole, DipoleSet, FieldModel, TiledField};
use crate::world::{Conveyor, Obstacle, RackBlock, SteelMember, World};

/// A change at `at_s` happens at the first step whose time (a sum of steps) is
/// within this of `at_s` or after it, s.
const CHANGE_TOLERANCE_S: f64 = 1e-9;

/// A change of at least this many dipoles is read through tiles of its own. Over
/// 60 s of the warehouse's aisles (48 000 readings; 26 fine and 8 coarse tiles
/// visited, 196 and 256 nodes each) a change of N dipoles costs 48 000 · N · t_d
/// summed exactly, t_d the kernel's time a dipole (1.2 ns AVX-512, 2.5 ns AVX2:
/// the field bench), and through tiles 48 000 · 0.36 µs (the interpolant, from
/// `perf` of a run) plus 7 100 · N · t_d for the builds. Tiles win from N ≈ 350
/// (AVX-512) or 170 (AVX2); the near sum they keep puts it somewhat higher.
const TILED_CHANGE_MIN_DIPOLES: usize = 512;

/// One change of the building.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Change {
    /// When it happens, s into the run (0: before the run starts).
    #[serde(default)]
    pub at_s: f64,
    /// Remove this rack block, conveyor or steel member (by name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remove: Option<String>,
    /// Move this rack block, conveyor or steel member (by name) by `by_m`.
    #[serde(default, rename = "move", skip_serializing_if = "Option::is_none")]
    pub move_part: Option<String>,
    /// The translation of a move, m (x, y).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub by_m: Option<[f64; 2]>,
    /// Add this rack block.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub add_rack: Option<RackBlock>,
    /// Add this steel member.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub add_steel: Option<SteelMember>,
}

/// What a change does, resolved against its world.
enum Action<'a> {
    Remove(Part<'a>),
    Move(Part<'a>, [f64; 2]),
    Add(Part<'a>),
}

/// A rack block, a conveyor or a steel member, of the world or of a change.
#[derive(Clone, Copy)]
enum Part<'a> {
    Racks(&'a RackBlock),
    Conveyor(&'a Conveyor),
    Steel(&'a SteelMember),
}

impl Part<'_> {
    fn name(&self) -> &str {
        match self {
            Part::Racks(r) => &r.name,
            Part::Conveyor(c) => &c.name,
            Part::Steel(s) => &s.name,
        }
    }
}

impl Change {
    /// Whether the change has happened at the step at `t_s` (the first step at or
    /// after `at_s`; the tolerance absorbs the sum of steps).
    pub fn happened(&self, t_s: f64) -> bool {
        t_s + CHANGE_TOLERANCE_S >= self.at_s
    }

    fn action<'a>(&'a self, world: &'a World) -> std::result::Result<Action<'a>, String> {
        let find = |name: &str| {
            find(world, name)
                .ok_or_else(|| format!("no rack block, conveyor or steel member named '{name}'"))
        };
        match (
            &self.remove,
            &self.move_part,
            &self.add_rack,
            &self.add_steel,
        ) {
            (Some(name), None, None, None) if self.by_m.is_none() => {
                Ok(Action::Remove(find(name)?))
            }
            (None, Some(name), None, None) => match self.by_m {
                Some(by) if by.iter().all(|v| v.is_finite()) => Ok(Action::Move(find(name)?, by)),
                _ => Err("a move needs a finite by_m = [dx, dy]".into()),
            },
            (None, None, Some(rack), None) if self.by_m.is_none() => {
                Ok(Action::Add(Part::Racks(rack)))
            }
            (None, None, None, Some(steel)) if self.by_m.is_none() => {
                Ok(Action::Add(Part::Steel(steel)))
            }
            _ => Err("needs exactly one of remove, move (with by_m), add_rack, add_steel".into()),
        }
    }
}

/// The world's rack block, conveyor or steel member of this name.
fn find<'a>(world: &'a World, name: &str) -> Option<Part<'a>> {
    world
        .racks
        .iter()
        .find(|r| r.name == name)
        .map(Part::Racks)
        .or_else(|| {
            world
                .conveyors
                .iter()
                .find(|c| c.name == name)
                .map(Part::Conveyor)
        })
        .or_else(|| world.steel.iter().find(|s| s.name == name).map(Part::Steel))
}

/// The building as its survey saw it: without movers, mains field or changes.
pub fn as_surveyed(world: &World) -> World {
    let mut out = world.clone();
    out.movers.clear();
    out.mains = None;
    out.changes.clear();
    out
}

/// The world with the given changes applied (for the route check and tests).
pub fn applied<'a>(world: &World, changes: impl IntoIterator<Item = &'a Change>) -> World {
    let mut out = world.clone();
    out.changes.clear();
    for change in changes {
        let Ok(action) = change.action(world) else {
            continue;
        };
        match action {
            Action::Remove(part) => remove_part(&mut out, part.name()),
            Action::Move(part, by) => {
                if let Some(r) = out.racks.iter_mut().find(|r| r.name == part.name()) {
                    r.origin_m = [r.origin_m[0] + by[0], r.origin_m[1] + by[1]];
                } else if let Some(c) = out.conveyors.iter_mut().find(|c| c.name == part.name()) {
                    for p in [&mut c.start_m, &mut c.end_m] {
                        p[0] += by[0];
                        p[1] += by[1];
                    }
                } else if let Some(s) = out.steel.iter_mut().find(|s| s.name == part.name()) {
                    for p in [&mut s.a_m, &mut s.b_m] {
                        p[0] += by[0];
                        p[1] += by[1];
                    }
                }
            }
            Action::Add(Part::Racks(r)) => out.racks.push(r.clone()),
            Action::Add(Part::Steel(s)) => out.steel.push(s.clone()),
            Action::Add(Part::Conveyor(c)) => out.conveyors.push(c.clone()),
        }
    }
    out
}

fn remove_part(world: &mut World, name: &str) {
    world.racks.retain(|r| r.name != name);
    world.conveyors.retain(|c| c.name != name);
    world.steel.retain(|s| s.name != name);
}

/// One change at work in a run: its signed dipoles and the obstacle boxes it
/// removes and adds.
pub struct Effect {
    pub at_s: f64,
    field: ChangeField,
    pub removed: Vec<Obstacle>,
    pub added: Vec<Obstacle>,
}

/// How a change's field is read.
enum ChangeField {
    /// Summed dipole by dipole.
    Exact(DipoleSet),
    /// Through tiles of its own, for a change of at least
    /// [`TILED_CHANGE_MIN_DIPOLES`] (built when first read).
    Tiled(TiledField),
}

impl Effect {
    /// See [`Change::happened`].
    pub fn happened(&self, t_s: f64) -> bool {
        t_s + CHANGE_TOLERANCE_S >= self.at_s
    }

    /// The change's field at `p_in_map_m`, T: through its tiles when it has them,
    /// else the exact sum.
    pub fn field_t(&self, p_in_map_m: [f64; 3]) -> [f64; 3] {
        match &self.field {
            ChangeField::Tiled(tiled) => tiled.field(p_in_map_m),
            ChangeField::Exact(dipoles) => dipoles.field(p_in_map_m),
        }
    }

    /// The change's signed dipoles.
    pub fn dipoles(&self) -> &DipoleSet {
        match &self.field {
            ChangeField::Tiled(tiled) => &tiled.exact().dipoles,
            ChangeField::Exact(dipoles) => dipoles,
        }
    }
}

/// The effects of a world's changes, in file order.
pub fn effects(world: &World) -> Vec<Effect> {
    if world.changes.is_empty() {
        return Vec::new();
    }
    let parts = crate::steel::world_part_dipoles(world);
    let own = |name: &str| -> Vec<Dipole> {
        parts
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, d)| d.clone())
            .unwrap_or_default()
    };
    let negated = |d: &[Dipole]| -> Vec<Dipole> {
        d.iter()
            .map(|d| Dipole {
                position: d.position,
                moment: d.moment.map(|m| -m),
            })
            .collect()
    };
    world
        .changes
        .iter()
        .enumerate()
        .filter_map(|(k, change)| {
            let action = change.action(world).ok()?;
            let (dipoles, removed, added) = match action {
                Action::Remove(part) => (negated(&own(part.name())), boxes(part), Vec::new()),
                Action::Move(part, by) => {
                    let old = own(part.name());
                    let mut d = negated(&old);
                    d.extend(old.iter().map(|d| Dipole {
                        position: [d.position[0] + by[0], d.position[1] + by[1], d.position[2]],
                        moment: d.moment,
                    }));
                    let moved: Vec<Obstacle> = boxes(part)
                        .into_iter()
                        .map(|mut o| {
                            o.center_m[0] += by[0];
                            o.center_m[1] += by[1];
                            o
                        })
                        .collect();
                    (d, boxes(part), moved)
                }
                Action::Add(part) => (added_dipoles(world, part, k), Vec::new(), boxes(part)),
            };
            // Tiles over the building's floor, as the building's own field has
            // (without the Earth's field: the change adds only its own).
            let field = if dipoles.len() >= TILED_CHANGE_MIN_DIPOLES {
                ChangeField::Tiled(crate::steel::floor_tiled(
                    world,
                    FieldModel::new([0.0; 3], &dipoles),
                ))
            } else {
                ChangeField::Exact(DipoleSet::new(&dipoles))
            };
            Some(Effect {
                at_s: change.at_s,
                field,
                removed,
                added,
            })
        })
        .collect()
}

/// A part's obstacle boxes (steel members have none).
fn boxes(part: Part) -> Vec<Obstacle> {
    match part {
        Part::Racks(r) => crate::world::rack_obstacles(r),
        Part::Conveyor(c) => vec![crate::world::conveyor_obstacle(c)],
        Part::Steel(_) => Vec::new(),
    }
}

/// An added part's dipoles: the steel expansion of a world holding only it, its
/// remanence from the world's magnetic seed on stream `k + 1`.
fn added_dipoles(world: &World, part: Part, k: usize) -> Vec<Dipole> {
    let mut alone = world.clone();
    alone.racks.clear();
    alone.pillars.clear();
    alone.conveyors.clear();
    alone.floor_mesh.clear();
    alone.steel.clear();
    alone.changes.clear();
    match part {
        Part::Racks(r) => alone.racks.push(r.clone()),
        Part::Conveyor(c) => alone.conveyors.push(c.clone()),
        Part::Steel(s) => alone.steel.push(s.clone()),
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(world.magnetics.seed);
    rng.set_stream(k as u64 + 1);
    crate::steel::world_dipoles_with(&alone, &mut rng)
}

/// Most changes a world may hold: each that has happened is read at every sensor on
/// every step (through its own tiles, or its dipoles summed exactly).
pub const MAX_CHANGES: usize = 1000;

/// Check the changes; `text` (the world file) places an error on the line of the
/// change's `[[changes]]` header.
pub fn check(world: &World, text: &str) -> Result<()> {
    let header_line = |k: usize| {
        text.lines()
            .enumerate()
            .filter(|(_, l)| l.trim() == "[[changes]]")
            .nth(k)
            .map(|(i, _)| i + 1)
    };
    if world.changes.len() > MAX_CHANGES {
        return Err(Error::Parse {
            path: None,
            line: header_line(MAX_CHANGES),
            message: format!(
                "the world has {} changes, more than the {MAX_CHANGES} it may hold",
                world.changes.len()
            ),
        });
    }
    let mut changed = std::collections::BTreeSet::new();
    for (k, change) in world.changes.iter().enumerate() {
        let at = |what: String| Error::Parse {
            path: None,
            line: header_line(k),
            message: format!("change {k}: {what}"),
        };
        if !(change.at_s.is_finite() && change.at_s >= 0.0) {
            return Err(at(format!(
                "at_s must be a finite time ≥ 0 s, got {}",
                change.at_s
            )));
        }
        let action = change.action(world).map_err(&at)?;
        let part = match &action {
            Action::Remove(p) | Action::Move(p, _) | Action::Add(p) => *p,
        };
        if !changed.insert(part.name().to_string()) {
            return Err(at(format!("'{}' is changed twice", part.name())));
        }
        if let Action::Add(_) = action {
            if find(world, part.name()).is_some() {
                return Err(at(format!("'{}' is already in the world", part.name())));
            }
        }
    }
    if world.changes.is_empty() {
        return Ok(());
    }
    // Every part's own checks and the routes' clearance, in the world as it ends up.
    applied(world, &world.changes).validate().map_err(|e| {
        let what = match e {
            Error::Invalid { what } => what,
            other => other.to_string(),
        };
        Error::Parse {
            path: None,
            line: text
                .lines()
                .position(|l| l.trim() == "[[changes]]")
                .map(|i| i + 1),
            message: format!("with the changes applied: {what}"),
        }
    })
}

#[cfg(test)]
mod tests;
