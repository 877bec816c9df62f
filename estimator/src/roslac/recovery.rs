//! Relocalizing a lost RoSLAC from readings and odometry alone: a particle set
//! seeded around the odometry-propagated pose, weighted by the readings calibrated
//! with the frozen long-run θ (the PF's likelihood, [`crate::pf::log_likelihoods`]),
//! handed back to RoSLAC's window once it has narrowed to within the window's
//! reach. No ground truth is involved. RoSLAC's frames while lost
//! (`Roslac::search_step`) are here too.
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
//! - Weighed with each reading's σ widened by the field change of half the
//!   particles' spacing in heading, (|B| · δψ/2)² with δψ the cube root of the
//!   searched volume per particle (7.9 cm × 7.9 cm × 4.5° at the default density):
//!   with the sensor's own σ alone (0.14 µT for an RM3100) the particle nearest
//!   the truth, a couple of degrees off, misfits by 1–2 µT and loses to any pose
//!   where a wrong map happens to fit, so the set collapsed onto wrong places
//!   (warehouse, RM3100 readouts, seed 1: handed over 3.2 m off, ATE 4.96 m;
//!   widened, 0.034 m).
//! - Each reading weighed with a Gaussian-outlier mixture (`outlier_chi2`,
//!   [`crate::particles::outlier_mixture`]): readings no pose explains (an
//!   object the map lacks) cost every particle the same instead of drawing the
//!   set to a place that happens to fit them (the realism ablation's changes
//!   since the survey, seed 1: handed over 1.6 m off, 1.81 m; now 0.51 m).
//! - Handed over only if the found pose explains the search's readings as the
//!   model predicts and better than dead reckoning: both trajectories (the found
//!   pose carried back by odometry, and the dead-reckoned one) are scored over
//!   every frame the search weighed, with Huber's loss (k = 2). The found one must
//!   be consistent (mean z² per component at most RoSLAC's `degraded_q`) and beat
//!   dead reckoning by ln N for N particles (the best of N wrong poses gains about
//!   that much from being chosen; a floor, not a significance level). A loss
//!   declared where the readings carry a field the map lacks (the robot's motor
//!   currents, a forklift) leaves no pose consistent; the particle set, which
//!   must collapse onto some pose, would otherwise move a nearly right estimate
//!   to the least wrong place. RoSLAC then resumes from dead reckoning and takes
//!   the residuals into its reading scale ([`super::health::Health::accept_scale`]).
//!   Warehouse, 180 s, seeds 1 / 2: the robot's own field 1.64 / 3.66 m → 0.083 /
//!   0.078 m, the busy floor's forklift 5.14 / 1.51 → 0.052 / 0.055 m.
//! - A hand-over is on probation for `confirm_m` of travel, and undone if the pose
//!   it replaced explains the readings after it better ([`super::probation`]).

use magsim_msgs::Calibration;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::probation::Probation;
use crate::localizer::Planar;
use crate::particles::{ParticleConfig, ParticleSet};
use crate::pf::{log_likelihoods, residuals, Placement};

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
    /// The search weighs each reading with a Gaussian-outlier mixture that turns
    /// at this normalised residual ([`crate::particles::outlier_mixture`];
    /// `None`: Gaussian). Default [`crate::particles::OUTLIER_CHI2`], the 99.9 %
    /// point of χ²₃: readings beside an object the map lacks, which no pose
    /// explains, then cost every particle the same instead of drawing the search
    /// to a place that happens to fit them (the realism ablation's changes since
    /// the survey, seed 1: 1.81 → 0.51 m; the suite's 72 runs unchanged).
    pub outlier_chi2: Option<f64>,
    /// Travel a hand-over stays on probation, m ([`super::probation`]). Default 5, the
    /// `attempt_memory_m` within which a new loss counts as this search's
    /// failure: ten 0.5 m windows of readings the search did not choose on.
    pub confirm_m: f64,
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
            outlier_chi2: Some(crate::particles::OUTLIER_CHI2),
            confirm_m: 5.0,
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
    /// Half the particles' spacing in heading, rad (module docs).
    heading_spread_rad: f64,
    /// Each weighed frame's odometry and raw readings, for the hand-over test.
    frames: Vec<(Planar, Vec<Option<Vector3<f64>>>)>,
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
        let heading_spread_rad = (volume / particles as f64).cbrt() / 2.0;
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
            heading_spread_rad,
            frames: Vec::new(),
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
        let log_ls = log_likelihoods(
            &self.set.poses,
            at,
            calibration,
            readings,
            sigma_r_ut,
            self.heading_spread_rad,
            config.outlier_chi2,
        );
        self.set.reweight(&log_ls);
        self.set.finish_update(&increment);
        self.frames.push((odom, readings.to_vec()));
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

    /// Whether to hand over to the pose `found` at odometry `odom` (now) rather
    /// than keep `dead_reckoned` (module docs): the found trajectory must explain
    /// the frames this search weighed as the model predicts (mean z² per component
    /// at most `consistent_q`, RoSLAC's `degraded_q`) and better than dead
    /// reckoning by more than chance among the particles allows. Both
    /// trajectories move as odometry says.
    #[allow(clippy::too_many_arguments)]
    pub fn hands_over(
        &self,
        found: Planar,
        dead_reckoned: Planar,
        odom: Planar,
        at: &Placement,
        calibration: &[Calibration],
        sigma_r_ut: f64,
        consistent_q: f64,
    ) -> bool {
        let fit = |end: Planar| -> TrajectoryFit {
            let mut total = TrajectoryFit::default();
            for (o, readings) in &self.frames {
                let pose = end.compose(&odom.between(o));
                total.add(&robust_fit(&pose, at, calibration, readings, sigma_r_ut));
            }
            total
        };
        let (a, b) = (fit(found), fit(dead_reckoned));
        let chance = self.chance();
        a.readings > 0 && a.mean_q() <= consistent_q && a.log_l > b.log_l + chance
    }

    /// What the best of this search's particles gains from being chosen: ln N.
    pub fn chance(&self) -> f64 {
        (self.set.poses.len().max(1) as f64).ln()
    }

    /// Take the frame's odometry without weighing (the first frame of a search).
    pub fn follow(&mut self, odom: Planar) {
        self.set.advance(odom);
    }
}

impl super::Roslac {
    /// The pose a search starts from: the last tracking pose moved by odometry since.
    pub(super) fn propagated(&self, odom: &Planar) -> Planar {
        match self.good {
            Some((pose, at)) => pose.compose(&at.between(odom)),
            None => self.pose,
        }
    }

    /// Begin a search around the odometry-propagated pose, wider if the last
    /// hand-over was recent.
    pub(super) fn start_search(&mut self, odom: Planar, attempt: u32) {
        let mut search = Relocalizer::start(
            &self.config.recovery,
            self.propagated(&odom),
            attempt,
            self.seed,
        );
        search.follow(odom);
        self.search = Some(search);
        self.slide.reset();
    }

    /// A frame while lost: the pose follows odometry, θ stays frozen, the search
    /// runs; on success RoSLAC takes over from the found pose.
    pub(super) fn search_step(
        &mut self,
        odom: Planar,
        prediction: Planar,
        readings: &[Option<Vector3<f64>>],
    ) {
        self.pose = prediction;
        let converge = (self.config.window_m / 2.0, self.config.window_rad / 2.0);
        let Some(search) = self.search.as_mut() else {
            return;
        };
        let at = Placement {
            map: &self.map,
            extrinsics: &self.extrinsics,
            z0: self.z0,
        };
        let sigma_r = self.health.sigma_r_ut();
        match search.step(
            &self.config.recovery,
            odom,
            readings,
            &at,
            &self.rls,
            sigma_r,
            converge,
        ) {
            Search::Searching => {}
            Search::Found(pose) => {
                self.since_handover = Some((0.0, search.attempt));
                // The found pose replaces dead reckoning only if it explains the
                // search's readings as the model predicts and better than dead
                // reckoning (recovery's module docs): a loss declared from a
                // map's error or a field the map lacks leaves no pose consistent,
                // and a particle search on that map then finds a wrong place as
                // readily as the right one.
                let degraded_q = self.health.config.degraded_q;
                let hand_over =
                    search.hands_over(pose, prediction, odom, &at, &self.rls, sigma_r, degraded_q);
                let chance = search.chance();
                self.search = None;
                if hand_over {
                    self.pose = pose;
                    self.relocalizations += 1;
                    self.probation = Some(Probation::new(prediction, sigma_r, chance));
                } else {
                    // No pose explains the readings better: the residuals are the
                    // floor's, not a wrong pose's, so the reading scale takes them,
                    // at most doubling per search (a disturbance above `lost_q`
                    // times the scale never teaches it, and would keep RoSLAC
                    // lost for good).
                    let window = self.window(&odom);
                    let fit = self.window_fit(&prediction, &window);
                    self.health.accept_scale(&fit);
                }
                self.good = Some((self.pose, odom));
                self.health.reset();
                self.slide.reset();
            }
            Search::GaveUp => {
                let attempt = search.attempt + 1;
                self.start_search(odom, attempt);
            }
        }
    }
}

/// Huber's k for the hand-over test: residuals beyond k σ count linearly.
const HANDOVER_HUBER_K: f64 = 2.0;

/// A trajectory's fit to its readings: Huber log-likelihood, and the sum of
/// squared normalised residuals for the consistency test.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct TrajectoryFit {
    pub(super) log_l: f64,
    z2: f64,
    readings: usize,
}

impl TrajectoryFit {
    pub(super) fn add(&mut self, other: &TrajectoryFit) {
        self.log_l += other.log_l;
        self.z2 += other.z2;
        self.readings += other.readings;
    }

    /// Mean z² per component, as RoSLAC's q.
    fn mean_q(&self) -> f64 {
        self.z2 / (3.0 * self.readings.max(1) as f64)
    }
}

/// One frame's fit at `pose` with Huber's loss: a few readings the map
/// or an unmodelled field (the robot's currents, a forklift) misses by several σ
/// count linearly, so they cannot decide between two trajectories alone.
pub(super) fn robust_fit(
    pose: &Planar,
    at: &Placement,
    calibration: &[Calibration],
    readings: &[Option<Vector3<f64>>],
    sigma_r_ut: f64,
) -> TrajectoryFit {
    let mut fit = TrajectoryFit::default();
    for (r2, var) in residuals(pose, at, calibration, readings, sigma_r_ut, 0.0) {
        let z2 = r2 / var;
        let z = z2.sqrt();
        let k = HANDOVER_HUBER_K;
        let loss = if z <= k {
            0.5 * z2
        } else {
            k * z - 0.5 * k * k
        };
        fit.log_l -= loss + 1.5 * var.ln();
        fit.z2 += z2;
        fit.readings += 1;
    }
    fit
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::GridMap;
    use crate::sensor_model::{field_only, Mounting};

    /// A floor with a field that varies over a metre, four sensors on a 0.2 m
    /// circle, and a search whose frames are 2.5 m of straight driving read at
    /// `truth` (the end pose) plus `offset_ut` on every reading.
    fn scene(truth: Planar, offset_ut: f64) -> (GridMap, Vec<Mounting>, Relocalizer, Planar) {
        let map = GridMap::sample(
            [0.0, 0.0],
            0.05,
            200,
            200,
            vec![0.1, 0.2, 0.3],
            "test",
            |p| {
                [
                    20.0 + 6.0 * (2.0 * p[0]).sin(),
                    4.0 * (1.5 * p[1]).cos() + 3.0 * (p[0] + p[1]).sin(),
                    -40.0 + 5.0 * (1.3 * p[0] - 0.7 * p[1]).cos(),
                ]
            },
        );
        let extrinsics = crate::sensor_model::ring_of_four();
        let mut search = Relocalizer::start(&RecoveryConfig::default(), truth, 0, 1);
        let now = Planar::new(2.5, 0.0, 0.0);
        for k in 0..=50 {
            let odom = Planar::new(0.05 * k as f64, 0.0, 0.0);
            let pose = truth.compose(&now.between(&odom));
            let readings = extrinsics
                .iter()
                .map(|m| Some(field_only(&map, &pose, 0.0, m).0.add_scalar(offset_ut)))
                .collect();
            search.frames.push((odom, readings));
        }
        (map, extrinsics, search, now)
    }

    #[test]
    fn a_search_hands_over_only_to_a_consistent_and_better_pose() {
        let truth = Planar::new(5.0, 5.0, 0.4);
        let off = truth.compose(&Planar::new(0.0, 0.6, 0.05));
        let calibration = vec![Calibration::identity(); 4];
        let hands_over = |offset_ut: f64, found: Planar, dead: Planar| {
            let (map, extrinsics, search, now) = scene(truth, offset_ut);
            let at = Placement {
                map: &map,
                extrinsics: &extrinsics,
                z0: 0.0,
            };
            search.hands_over(found, dead, now, &at, &calibration, 0.3, 4.0)
        };
        // The truth against a dead reckoning 0.6 m and 3° off: hand over.
        assert!(hands_over(0.0, truth, off));
        // A wrong place against the truth: keep dead reckoning.
        assert!(!hands_over(0.0, off, truth));
        // Every reading 3 µT off (a field the map lacks, 10 σ): the truth is
        // still the better trajectory, but not a consistent one, so no pose
        // is taken from this search.
        assert!(!hands_over(3.0, truth, off));
    }
}
