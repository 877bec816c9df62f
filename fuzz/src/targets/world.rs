//! World TOML: parse and validate, then what a run does with a world before it
//! drives: obstacles for physics, steel expanded into dipoles, a route follower
//! stepped from the start pose.

use sim::drive::{Follower, FollowerConfig};
use sim::world::World;

use super::{kind_of, text, Outcome};

/// Most dipoles the harness expands per input: a world under the validator's limit
/// can hold far more (a legitimate, slow world), which would read as a hang.
const HARNESS_MAX_DIPOLES: f64 = 200_000.0;

pub const DICTIONARY: &[&str] = &[
    "name",
    "description",
    "size_m",
    "wall_height_m",
    "[earth]",
    "field_ut",
    "[magnetics]",
    "seed",
    "spacing_m",
    "spacing_growth",
    "sensor_height_m",
    "[materials.steel]",
    "steel",
    "susceptibility",
    "remanence_a_per_m",
    "remanence_log_sigma",
    "remanence_patch_m",
    "[[racks]]",
    "origin_m",
    "rows",
    "row_pitch_m",
    "bays",
    "bay_length_m",
    "depth_m",
    "height_m",
    "beam_levels_m",
    "upright_section_cm2",
    "upright_width_m",
    "beam_section_cm2",
    "beam_width_m",
    "material",
    "[[pillars]]",
    "positions_m",
    "rebar_base_z_m",
    "bars",
    "bar_diameter_mm",
    "cover_m",
    "[[conveyors]]",
    "start_m",
    "end_m",
    "width_m",
    "rail_section_cm2",
    "rail_width_m",
    "leg_spacing_m",
    "leg_section_cm2",
    "leg_width_m",
    "[[conveyors.motors]]",
    "motors",
    "at",
    "z_m",
    "moment_am2",
    "[[floor_mesh]]",
    "region_m",
    "cell_m",
    "bar_pitch_m",
    "[[routes]]",
    "kind",
    "survey",
    "localization",
    "speed_mps",
    "closed",
    "true",
    "false",
    "waypoints_m",
    " = ",
    "\n",
    "[",
    "]",
    ",",
    "\"",
    "[[1.0, 1.0], [2.0, 1.0]]",
    "[0.0, 0.0]",
];

pub fn run(data: &[u8]) -> Outcome {
    let Some(text) = text(data) else {
        return "not UTF-8".into();
    };
    let world = match World::from_str(text) {
        Ok(w) => w,
        Err(e) => return kind_of(&e),
    };
    for o in world.obstacles() {
        assert!(
            o.center_m
                .iter()
                .chain(&o.half_extents_m)
                .all(|v| v.is_finite()),
            "a valid world has finite obstacles: {o:?}"
        );
    }
    let bound = sim::steel::dipole_bound(&world);
    assert!(
        bound <= sim::steel::MAX_DIPOLES as f64,
        "validated: {bound}"
    );
    if bound <= HARNESS_MAX_DIPOLES {
        let dipoles = sim::steel::world_dipoles(&world);
        assert!(
            dipoles.len() as f64 <= bound,
            "the bound holds: {} dipoles, bound {bound}",
            dipoles.len()
        );
        for d in &dipoles {
            assert!(
                d.position.iter().chain(&d.moment).all(|v| v.is_finite()),
                "a valid world has finite dipoles: {d:?}"
            );
        }
    }
    for route in &world.routes {
        follow(route);
    }
    "Ok".into()
}

/// A few follower steps from the route's start, and points along it.
fn follow(route: &sim::world::Route) {
    let mut follower = Follower::new(route, FollowerConfig::default(), route.closed);
    let lap = follower.lap_length_m();
    assert!(
        lap.is_finite() && lap > 0.0,
        "a valid route has a length: {lap}"
    );
    for s in [-1.0, 0.0, 0.3 * lap, lap, 2.5 * lap] {
        let p = follower.point_at(s);
        assert!(p.iter().all(|v| v.is_finite()), "point_at({s}) = {p:?}");
    }
    let [mut x, mut y, mut yaw] = follower.start_pose();
    let dt = 0.01;
    for _ in 0..20 {
        let c = follower.command(x, y, yaw, dt);
        assert!(c.v.is_finite() && c.omega.is_finite(), "{c:?}");
        yaw += c.omega * dt;
        x += c.v * yaw.cos() * dt;
        y += c.v * yaw.sin() * dt;
    }
}
