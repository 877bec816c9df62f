//! Relocalizing a lost RoSLAC from readings and odometry alone: a particle set
//! seeded around the odometry-propagated pose, weighted by the readings calibrated
//! with the frozen long-run θ (the PF's likelihood, [`crate::pf::log_likelihoods`]),
//! handed back to RoSLAC's window once it has narrowed to within the window's
//! reach. No ground truth is involved. RoSLAC's frames while lost
//! (`Roslac::search_step`) are in [`super::lost`].
//!
//! Choices, documented:
//! - A search weighs poses with the frozen θ only where that θ tells the
//!   readings: what the RLS does not know of this frame's readings (the
//!   consistency test's θ variance, mean over the sensors) is at most σ_r².
//!   Otherwise, a loss met while θ is still its prior (a wrong start, or a
//!   first informative floor after a long flat one, where the RLS learnt
//!   nothing), every particle misfits by the hard iron, the set ranks θ's error
//!   rather than the poses, and no pose passes the hand-over test: the search
//!   is then joint, an RBPF (`--method rbpf`'s filter and settings, RoSLAC's θ
//!   prior and heading gauge) over the same particles and spread, and the
//!   hand-over test reads each trajectory with the θ the RLS would learn along
//!   it; a hand-over teaches the RLS those frames at the found trajectory. The
//!   suite's arctic plant, seed 8 (a 22 m straight flat start: heading held, θ
//!   unlearnt, the start's 1.7° become 0.53 m by the first informative window):
//!   two pose searches found nothing, the reading scale grew to 5 µT and the
//!   run stayed 1–2 m off for 50 s (1.18 m, e_θ 42 µT); with a joint search,
//!   its found pose refined on its frames (`Roslac::refined`), it is handed
//!   over 6 s after the loss (0.35 m, 3.1 s beyond 1 m). The kidnapping run
//!   with distorted sensors from the identity θ is the unit test (a pose
//!   search never recovers its wrong start).
//! - The start check: while θ is its prior the consistency test expects the
//!   hard iron's tens of µT, so a wrong start is never inconsistent, and the θ
//!   learnt there fits it (the warehouse from 2 m and 30° off, raw readings:
//!   20 m, `tracking`). So where the first frame's readings are not told by
//!   θ, a joint search (at RBPF's own 3000 particles) runs from the start pose
//!   beside the tracking until it narrows, and its pose replaces the tracked
//!   one as a search's would, by the same hand-over test with RoSLAC's pose in
//!   place of dead reckoning; that frame says `lost`, and the RLS starts again
//!   from the prior with the check's frames (`Roslac::check_start`).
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

use magsim_msgs::calibration::{M12, V12};
use magsim_msgs::Calibration;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::window::Sample;
use crate::localizer::{Localizer, Planar};
use crate::particles::{ParticleConfig, ParticleSet, UPDATE_RAD};
use crate::pf::{log_likelihoods, residuals, Placement};
use crate::rbpf::{Rbpf, RbpfConfig};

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

/// Each sensor's RLS information and right-hand side.
pub(super) type RlsSums = (Vec<M12>, Vec<V12>);

/// What weighs a search's particles.
enum Weigher {
    /// Poses, weighed by the readings calibrated with the frozen long-run θ,
    /// each reading's σ widened by half the particles' spacing in heading (rad,
    /// module docs).
    Poses {
        set: Box<ParticleSet>,
        heading_spread_rad: f64,
    },
    /// Poses with a θ each, an RBPF from RoSLAC's prior, while RoSLAC's own θ
    /// is still that prior (module docs), and RoSLAC's RLS sums as they were at
    /// the search's start, to which the θ fitted along a trajectory adds the
    /// search's frames (`Roslac::fitted_along`).
    Joint(Box<Rbpf>, RlsSums),
}

/// A running search.
pub struct Relocalizer {
    weigher: Weigher,
    travelled_m: f64,
    /// Odometry at the last weighed frame (a joint search's RBPF updates on its
    /// own schedule; the frames kept follow the pose search's).
    last_frame: Option<Planar>,
    /// Each weighed frame's odometry and raw readings, for the hand-over test.
    frames: Vec<(Planar, Vec<Option<Vector3<f64>>>)>,
    /// The doublings this search used.
    pub attempt: u32,
}

/// The particle set of a search at doubling `attempt` (module docs), and half
/// its particles' spacing in heading, rad.
fn searched(config: &RecoveryConfig, attempt: u32, seed: u64) -> (ParticleConfig, f64) {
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
    let set = ParticleConfig {
        particles,
        init_xy: sxy,
        init_yaw: syaw,
        seed: seed.wrapping_add(u64::from(attempt)),
        ..Default::default()
    };
    (set, (volume / particles as f64).cbrt() / 2.0)
}

impl Relocalizer {
    /// A search around `around` at doubling `attempt`, with the filter's own seed,
    /// weighing poses with a frozen θ.
    pub fn start(config: &RecoveryConfig, around: Planar, attempt: u32, seed: u64) -> Self {
        let (set, heading_spread_rad) = searched(config, attempt, seed);
        Self::with(
            Weigher::Poses {
                set: Box::new(ParticleSet::new(set, around)),
                heading_spread_rad,
            },
            attempt,
        )
    }

    /// A search as [`Relocalizer::start`]'s whose particles carry a θ each: an
    /// RBPF with `rbpf`'s settings but for the particle set's spread, seed and
    /// size (`particles`, or the search's own).
    #[allow(clippy::too_many_arguments)]
    pub fn start_joint(
        config: &RecoveryConfig,
        around: Planar,
        attempt: u32,
        seed: u64,
        rbpf: RbpfConfig,
        at: &Placement,
        particles: Option<usize>,
        rls: RlsSums,
    ) -> Self {
        let (set, _) = searched(config, attempt, seed);
        let rbpf = RbpfConfig {
            particles: ParticleConfig {
                particles: particles.unwrap_or(set.particles),
                ..set
            },
            ..rbpf
        };
        let filter = Rbpf::new(rbpf, at.map.clone(), at.extrinsics.to_vec(), around, at.z0);
        Self::with(Weigher::Joint(Box::new(filter), rls), attempt)
    }

    fn with(weigher: Weigher, attempt: u32) -> Self {
        Self {
            weigher,
            travelled_m: 0.0,
            last_frame: None,
            frames: Vec::new(),
            attempt,
        }
    }

    /// Whether the particles carry their own θ ([`Relocalizer::start_joint`]).
    pub fn joint(&self) -> bool {
        self.rls_at_start().is_some()
    }

    /// A joint search's RLS sums at its start (`None` for a pose search).
    pub(super) fn rls_at_start(&self) -> Option<&RlsSums> {
        match &self.weigher {
            Weigher::Joint(_, rls) => Some(rls),
            Weigher::Poses { .. } => None,
        }
    }

    /// One frame: move and weigh the particles, and say whether the set has
    /// narrowed to `converge` (m, rad; the position bound is half the window's
    /// length) or has searched `give_up_m` in vain. `calibration` is the frozen
    /// θ a pose search weighs with.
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
        let increment = match &mut self.weigher {
            Weigher::Poses {
                set,
                heading_spread_rad,
            } => {
                let Some(increment) = set.advance(odom) else {
                    return Search::Searching;
                };
                set.predict(&increment);
                let log_ls = log_likelihoods(
                    &set.poses,
                    at,
                    calibration,
                    readings,
                    sigma_r_ut,
                    *heading_spread_rad,
                    config.outlier_chi2,
                );
                set.reweight(&log_ls);
                set.finish_update(&increment);
                increment
            }
            Weigher::Joint(rbpf, _) => {
                rbpf.step(odom, readings);
                let increment = self.last_frame.unwrap_or(odom).between(&odom);
                let update = ParticleConfig::default().update_m;
                if increment.x.hypot(increment.y) < update && increment.yaw.abs() < UPDATE_RAD {
                    return Search::Searching;
                }
                increment
            }
        };
        self.last_frame = Some(odom);
        self.travelled_m += increment.x.hypot(increment.y);
        self.frames.push((odom, readings.to_vec()));
        let ((sxy, syaw), estimate) = match &self.weigher {
            Weigher::Poses { set, .. } => (set.spread(), set.estimate),
            Weigher::Joint(rbpf, _) => (rbpf.spread(), rbpf.pose()),
        };
        // A set that has seen little floor may be narrow by chance (a few
        // particles took all the weight), not by evidence.
        let seen_m = 2.0 * converge.0 * SEARCH_WINDOWS;
        if self.travelled_m >= seen_m && sxy < converge.0 && syaw < converge.1 {
            Search::Found(estimate)
        } else if self.travelled_m > config.give_up_m {
            Search::GaveUp
        } else {
            Search::Searching
        }
    }

    /// The frames this search weighed, placed on the trajectory that ends at
    /// `end` at odometry `odom` (now) and moves as odometry says.
    pub(super) fn trajectory(
        &self,
        end: Planar,
        odom: Planar,
    ) -> impl Iterator<Item = (Planar, &[Option<Vector3<f64>>])> {
        self.frames
            .iter()
            .map(move |(o, readings)| (end.compose(&odom.between(o)), readings.as_slice()))
    }

    /// The frames this search weighed as a window at odometry `odom` (now):
    /// each sensor's samples placed in the current base frame by odometry.
    pub(super) fn samples(
        &self,
        odom: Planar,
        extrinsics: &[(Matrix3<f64>, Vector3<f64>)],
    ) -> Vec<Vec<Sample>> {
        let mut per_sensor = vec![Vec::new(); extrinsics.len()];
        for (o, readings) in &self.frames {
            super::window::place(&odom, o, readings, extrinsics, &mut per_sensor);
        }
        per_sensor
    }

    /// Whether to hand over to the pose `found` at odometry `odom` (now) rather
    /// than keep `dead_reckoned` (module docs): the found trajectory must explain
    /// the frames this search weighed as the model predicts (mean z² per component
    /// at most `consistent_q`, RoSLAC's `degraded_q`) and better than dead
    /// reckoning by more than chance among the particles allows. Both
    /// trajectories move as odometry says; each is read with its own θ
    /// (`calibrations`: the found one's, the dead-reckoned one's).
    #[allow(clippy::too_many_arguments)]
    pub fn hands_over(
        &self,
        found: Planar,
        dead_reckoned: Planar,
        odom: Planar,
        at: &Placement,
        calibrations: (&[Calibration], &[Calibration]),
        sigma_r_ut: f64,
        consistent_q: f64,
    ) -> bool {
        let fit = |end: Planar, calibration: &[Calibration]| -> TrajectoryFit {
            let mut total = TrajectoryFit::default();
            for (pose, readings) in self.trajectory(end, odom) {
                total.add(&robust_fit(&pose, at, calibration, readings, sigma_r_ut));
            }
            total
        };
        let (a, b) = (
            fit(found, calibrations.0),
            fit(dead_reckoned, calibrations.1),
        );
        let chance = self.chance();
        a.readings > 0 && a.mean_q() <= consistent_q && a.log_l > b.log_l + chance
    }

    /// What the best of this search's particles gains from being chosen: ln N.
    pub fn chance(&self) -> f64 {
        let n = match &self.weigher {
            Weigher::Poses { set, .. } => set.poses.len(),
            Weigher::Joint(rbpf, _) => rbpf.particles(),
        };
        (n.max(1) as f64).ln()
    }

    /// Take the frame's odometry without weighing (the first frame of a search).
    pub fn follow(&mut self, odom: Planar) {
        match &mut self.weigher {
            Weigher::Poses { set, .. } => {
                set.advance(odom);
            }
            Weigher::Joint(rbpf, _) => rbpf.follow(odom),
        }
        self.last_frame = Some(odom);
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
            let calibrations = (calibration.as_slice(), calibration.as_slice());
            search.hands_over(found, dead, now, &at, calibrations, 0.3, 4.0)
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
