//! Relocalizing a lost RoSLAC from readings and odometry alone: a particle set
//! seeded around the odometry-propagated pose, weighted by the readings calibrated
//! with the frozen long-run θ (the PF's likelihood, [`crate::pf::log_likelihoods`]),
//! handed back to RoSLAC's window once it has narrowed to within the window's
//! reach. No ground truth is involved.
//!
//! Choices, documented:
//! - The first search spreads `spread_m` (σ per axis) and `spread_rad`; each
//!   further loss within `attempt_memory_m` of the last doubles both, up to
//!   four doublings, since a pose lost again straight after a hand-over was not
//!   found the first time. A search that has not narrowed after `give_up_m` of
//!   travel starts over with the doubled spread.
//! - Particles grow with the searched volume (the 2σ disc times the 2σ yaw
//!   range) at `particles_per_m2_rad`, between the PF's 3000 and `max_particles`:
//!   a pose must be matched in position and heading at once.
//! - Converged: after at least [`SEARCH_WINDOWS`] windows of travel, the weighted
//!   position spread is below half the window length and the yaw spread below half
//!   the window's turning bound. RoSLAC's Gauss–Newton, started there, has the
//!   whole window's field to pull the pose in.

use magsim_msgs::Calibration;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::localizer::Planar;
use crate::particles::{ParticleConfig, ParticleSet};
use crate::pf::{log_likelihoods, Placement};

/// Windows of travel a search sees before it may hand over: one window's
/// readings fit many places of a floor (that is how RoSLAC got lost); four
/// windows of a path with turns fit few.
pub const SEARCH_WINDOWS: f64 = 4.0;

/// Settings of the relocalization.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecoveryConfig {
    /// σ of the first search per axis, m, and in yaw, rad. Defaults 1.0 and 0.5:
    /// a pose is declared lost only after a whole window failed, so it is off by
    /// more than the window's own reach (tenths of a metre) already.
    pub spread_m: f64,
    pub spread_rad: f64,
    /// A loss within this much travel of the last hand-over doubles the spread, m.
    /// Default 5.
    pub attempt_memory_m: f64,
    /// A search not narrowed after this much travel starts over, wider, m.
    /// Default 10.
    pub give_up_m: f64,
    /// Particles per m²·rad of searched volume, and the most. Defaults 2000 (one
    /// per 7 cm × 7 cm × 6° cell, finer than the tenths-of-a-metre scale of an
    /// indoor field's anomalies) and 50 000.
    pub particles_per_m2_rad: f64,
    pub max_particles: usize,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        Self {
            spread_m: 1.0,
            spread_rad: 0.5,
            attempt_memory_m: 5.0,
            give_up_m: 10.0,
            particles_per_m2_rad: 2000.0,
            max_particles: 50_000,
        }
    }
}

/// What a search step concluded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Search {
    Searching,
    /// Narrowed to this pose.
    Found(Planar),
    /// Searched `give_up_m` without narrowing.
    GaveUp,
}

/// A running search.
pub struct Relocalizer {
    set: ParticleSet,
    travelled_m: f64,
    /// The doublings this search used.
    pub attempt: u32,
}

impl Relocalizer {
    /// A search around `around` at doubling `attempt`, with the filter's own seed.
    pub fn start(config: &RecoveryConfig, around: Planar, attempt: u32, seed: u64) -> Self {
        let k = 2f64.powi(attempt.min(4) as i32);
        let (sxy, syaw) = (
            config.spread_m * k,
            (config.spread_rad * k).min(std::f64::consts::PI),
        );
        // The searched volume: the 2σ disc times the 2σ yaw range.
        let volume =
            std::f64::consts::PI * (2.0 * sxy).powi(2) * (4.0 * syaw).min(std::f64::consts::TAU);
        let particles = ((volume * config.particles_per_m2_rad) as usize).clamp(
            ParticleConfig::default().particles,
            config.max_particles.max(1),
        );
        let set = ParticleSet::new(
            ParticleConfig {
                particles,
                init_xy: sxy,
                init_yaw: syaw,
                seed: seed.wrapping_add(u64::from(attempt)),
                ..Default::default()
            },
            around,
        );
        Self {
            set,
            travelled_m: 0.0,
            attempt,
        }
    }

    /// One frame: move and weigh the particles, and say whether the set has
    /// narrowed to `converge` (m, rad; the position bound is half the window's
    /// length) or has searched `give_up_m` in vain.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        config: &RecoveryConfig,
        odom: Planar,
        readings: &[Option<Vector3<f64>>],
        at: &Placement,
        calibration: &[Calibration],
        sigma_r_ut: f64,
        converge: (f64, f64),
    ) -> Search {
        let Some(increment) = self.set.advance(odom) else {
            return Search::Searching;
        };
        self.travelled_m += (increment.x.powi(2) + increment.y.powi(2)).sqrt();
        self.set.predict(&increment);
        let log_ls = log_likelihoods(&self.set.poses, at, calibration, readings, sigma_r_ut);
        self.set.reweight(&log_ls);
        self.set.finish_update(&increment);
        let (sxy, syaw) = self.set.spread();
        // A set that has seen little floor may be narrow by chance (a few
        // particles took all the weight), not by evidence.
        let seen_m = 2.0 * converge.0 * SEARCH_WINDOWS;
        if self.travelled_m >= seen_m && sxy < converge.0 && syaw < converge.1 {
            Search::Found(self.set.estimate)
        } else if self.travelled_m > config.give_up_m {
            Search::GaveUp
        } else {
            Search::Searching
        }
    }

    /// Take the frame's odometry without weighing (the first frame of a search).
    pub fn follow(&mut self, odom: Planar) {
        self.set.advance(odom);
    }
}
