//! RoSLAC: robust simultaneous localization and calibration (paper Section IV).
//!
//! Each frame:
//! 1. predict the pose with the odometry increment;
//! 2. accumulate the sequence: the frames of the last `window_m` of odometry, each
//!    placed relative to the current one by odometry (Eq. 12–14);
//! 3. alternate (`alternations` times) (a) per-sensor calibration by mini-batch
//!    gradient descent with L2 regularisation on the window, given the pose
//!    (Eq. 15–17), and (b) the pose by Gauss-Newton on the manifold, given the
//!    calibration (Eq. 18–21);
//! 4. the recursive least-squares post-filter of each sensor's θ over every frame
//!    so far at its optimized pose (Eq. 22–25), in information form.
//!
//! Choices where the paper is silent, documented:
//! - The sequence is bounded by turning too (`window_rad`), not only by distance.
//! - The state is planar (x, y, yaw): the robot drives on a flat floor; z, roll and
//!   pitch stay at the start pose's values.
//! - The Gauss-Newton cost adds a prior on the odometry prediction
//!   (`prior_xy_m`, `prior_yaw_rad` per centimetre the frame moved the array,
//!   its variance growing with the travel as odometry's error does), so a flat
//!   field cannot pull the pose far; where the field is informative the
//!   readings dominate.
//! - The gradient step is preconditioned per parameter (the C entries multiply raw
//!   fields of ~50 µT, the b entries 1), and the L2 term pulls C toward I rather than
//!   toward 0, which would bias the scale.
//! - Each frame's descent starts from the RLS estimate (all data so far) rather than
//!   from the previous window's, and Gauss-Newton uses the descended θ. A
//!   setting (`uniform_field_posterior`, off by default) makes the window's θ
//!   the RLS's posterior updated with the window where the field is uniform: a
//!   descended hard iron absorbs the field's direction, the only heading a
//!   uniform field tells.
//! - The array's common rotation about base z, which no reading can tell from a
//!   heading error, is held at the mounting ([`gauge`]), and the readings steer
//!   the heading only once the array has turned by a right angle
//!   (`heading_after_turn_rad`: before, a free hard iron absorbs a heading error).
//! - The RLS prior is θ = (I, 0) with the range of real soft and hard iron
//!   (`prior_c`, `prior_b_ut`), and the RLS forgets what it learnt while
//!   calibrating (`rls_forgetting`, memory ≈ 50 m) so that the first,
//!   uncalibrated metres do not bias θ for ever; the prior and later frames stay.
//! - Residuals are weighted by the map's own σ where it has one (a GP map), with a
//!   Huber loss; the RLS down-weights samples where the map is unsure.
//! - The θ reported is the RLS's frames as a regression of the reading on the
//!   map's field ([`crate::reading_on_map`]): the RLS's own least squares, of
//!   the map on the reading, is shrunk by the readings' noise along the
//!   directions the floor barely excites and by a GP map's own error everywhere,
//!   and under a strong vertical field b_z takes the rest (`Roslac::reported`;
//!   beyond the prior's range it gives way to the RLS's θ). The windows start
//!   from the RLS's own θ.
//! - The RLS learns only from frames where the field's pattern tells the pose
//!   (`learn_in_uniform_field`, off): on a uniform field a straight drive's
//!   readings vary by their noise alone, which least squares would fit C to,
//!   and their targets carry the heading error odometry or θ itself put there.
//!   There the heading is odometry's until odometry has turned by
//!   `uniform_field_turn_rad` (a straight drive keeps it better than a map's
//!   field direction; a turn's slip does not). While odometry turns on a
//!   uniform field the RLS learns b's part in the floor's plane alone, C
//!   held (`hard_iron_in_uniform_turns`): the readings then trace the field
//!   around b, and a heading error's share turns with the sensor.
//! - The reading scale σ_r is learnt from the residuals while tracking, starting
//!   from `residual_sigma_ut` ([`health`]).
//! - Each frame's window is tested against the map with the long-run θ
//!   ([`health`]): the calibration (RLS) learns only from frames that pass
//!   (`tracking`); a whole window that fails badly is `lost`, and a particle set
//!   relocalizes from readings and odometry ([`recovery`]) while the estimate
//!   follows odometry and θ stays frozen; a hand-over is undone if the pose it
//!   replaced, refined alongside, explains the readings after it better
//!   ([`probation`]). (The paper resets the pose to ground truth instead; magsim
//!   never does.) Where θ does not yet tell the readings (still its prior) the
//!   particles carry a θ each (a joint search), and from such a start a joint
//!   search runs beside the tracking until it has narrowed, replacing a wrong
//!   start the consistency test cannot see ([`lost`]).
//! - Each frame's fit is also tested against an earlier fit carried by odometry
//!   ([`slide`]): a fit that moved further than both fits' σ and odometry's drift
//!   explain is `degraded`, and the pose before it is put against it on
//!   probation, since a window can slide onto a wrong place that a wrong map
//!   explains as well as the right one.

use nalgebra::{Matrix3, Vector3};

mod config;
mod gauge;
mod health;
mod lost;
mod pose_fit;
mod probation;
mod recovery;
mod slide;
mod snapshot;
#[cfg(test)]
mod tests;
mod window;
mod window_theta;

pub use config::{RoslacConfig, DEGENERATE_GRADIENT_UT_PER_M};
pub use gauge::HeadingGauge;
pub use health::{HealthConfig, LossDetector, TrackState};
pub use recovery::RecoveryConfig;
pub use slide::SlideConfig;
pub use window_theta::calibration_gradient;

use magsim_msgs::calibration::{Calibration, M12};

use crate::localizer::{Degeneracy, Estimate, Localizer, Planar};
use crate::map::GridMap;
use crate::sensor_model::{predict, SensorPrediction};
use health::Health;
pub use pose_fit::{PRIOR_TRAVEL_M, TURN_TRAVEL_M_PER_RAD};
use probation::Probation;
use recovery::Relocalizer;
pub use snapshot::SNAPSHOT_WINDOWS;
use snapshot::{RlsPart, RlsState};
use window::{History, Past, Sample};

/// The RoSLAC localizer.
pub struct Roslac {
    config: RoslacConfig,
    map: GridMap,
    /// Extrinsics: rotation and position of each sensor in `base_link`.
    extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)>,
    /// The sensors' RMS distance from the base's z axis, m: the arc a turn moves
    /// them along ([`Roslac::frame_prior`]).
    array_radius_m: f64,
    z0: f64,
    pose: Planar,
    last_odom: Option<Planar>,
    travelled_m: f64,
    history: History,
    /// RLS information matrix and vector per sensor, prior included.
    rls_a: Vec<M12>,
    rls_c: Vec<magsim_msgs::calibration::V12>,
    rls: Vec<Calibration>,
    /// The RLS's frames as a regression of the reading on the map's field, from
    /// which θ is reported ([`crate::reading_on_map`]).
    rls_on_map: Vec<crate::reading_on_map::ReadingOnMap>,
    /// The θ reported, [`Roslac::reported`] as of the RLS's last change.
    reported: Vec<Calibration>,
    /// The RLS prior's diagonal (information per entry of θ, centred on I, 0).
    rls_prior: magsim_msgs::calibration::V12,
    /// The part of `rls_a`, `rls_c` and `rls_on_map` learnt while calibrating (before a learnt
    /// θ was confirmed, see `calibrating`), which the RLS forgets
    /// (`rls_forgetting`): those frames were placed with a θ still near the prior,
    /// and their biased targets would otherwise stay for ever. The prior and the
    /// frames after are kept: the range of real hard and soft iron does not expire,
    /// and a direction of θ the readings barely excite would, with the whole
    /// information forgotten, follow the last few readings' pose and map errors.
    rls_early: Vec<RlsPart>,
    health: Health,
    /// The window's fit against odometry ([`slide`]).
    slide: slide::SlideTest,
    /// The search while lost.
    search: Option<Relocalizer>,
    /// The start check: a joint search beside the tracking while the start's
    /// θ is its prior ([`lost`]).
    start_check: Option<Relocalizer>,
    /// The start check replaced the pose this frame: the pose tracked until
    /// now was lost, and this frame says so.
    replaced_by_check: bool,
    /// The last tracking frame's pose and odometry (the start pose and the first
    /// odometry before any): the odometry-propagated pose a search starts from.
    good: Option<(Planar, Planar)>,
    /// Travel since the last hand-over from a search, m (`None` before any), and
    /// that search's doubling.
    since_handover: Option<(f64, u32)>,
    /// The last hand-over while on probation ([`probation`]).
    probation: Option<Probation>,
    /// Hand-overs so far, and those undone on probation.
    pub relocalizations: u64,
    pub undone_handovers: u64,
    seed: u64,
    /// The calibration a loss restores and the search runs with: the RLS as it
    /// was between one and two [`SNAPSHOT_WINDOWS`] spans of tracking travel
    /// before (the prior until then), since the frames just before a loss were
    /// already drifting and may have taught θ the wrong pose. `pending` becomes
    /// `confirmed` after another span of tracking.
    confirmed: RlsState,
    pending: RlsState,
    tracked_since_snapshot_m: f64,
    /// Snapshots taken so far: until one holds a learnt θ (two), the
    /// calibration is still converging from the prior.
    snapshots: u32,
    /// Odometry's turning since the start (the sum of |Δψ|), rad.
    turned_rad: f64,
    /// Travel since `turned_rad` reached `heading_after_turn_rad`, m.
    after_turn_m: f64,
    /// The last frame's readings left both floor directions to odometry: its
    /// window's field was uniform.
    uniform_field: bool,
    /// Odometry's turning since the field became uniform (the sum of |Δψ|), rad.
    turned_in_uniform_rad: f64,
    /// The held heading gauge, in the RLS's current information.
    gauge: HeadingGauge,
}

impl Roslac {
    /// `start` is the start pose in `map` (x, y, yaw) and `z0` the base's height.
    pub fn new(
        config: RoslacConfig,
        map: GridMap,
        extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)>,
        start: Planar,
        z0: f64,
    ) -> Self {
        let n = extrinsics.len();
        let rls_prior = magsim_msgs::calibration::V12::from_fn(|k, _| {
            let sigma = if k < 9 {
                config.prior_c
            } else {
                config.prior_b_ut
            };
            (config.residual_sigma_ut / sigma).powi(2)
        });
        let at_prior = RlsState::prior(&rls_prior, n);
        let rotations: Vec<Matrix3<f64>> = extrinsics.iter().map(|(r, _)| *r).collect();
        let mut gauge = HeadingGauge::new(&rotations);
        gauge.learn(&at_prior.a);
        let array_radius_m = (extrinsics
            .iter()
            .map(|(_, p)| p.x * p.x + p.y * p.y)
            .sum::<f64>()
            / n.max(1) as f64)
            .sqrt();
        Self {
            map,
            extrinsics,
            array_radius_m,
            z0,
            pose: start,
            last_odom: None,
            travelled_m: 0.0,
            history: History::default(),
            rls_a: at_prior.a.clone(),
            rls_c: at_prior.c.clone(),
            rls: at_prior.theta.clone(),
            rls_on_map: at_prior.on_map.clone(),
            reported: at_prior.theta.clone(),
            rls_prior,
            rls_early: at_prior.early.clone(),
            health: Health::new(config.health.clone(), config.residual_sigma_ut),
            slide: slide::SlideTest::new(config.slide.clone()),
            search: None,
            start_check: None,
            replaced_by_check: false,
            good: None,
            since_handover: None,
            probation: None,
            relocalizations: 0,
            undone_handovers: 0,
            seed: 0,
            confirmed: at_prior.clone(),
            pending: at_prior,
            tracked_since_snapshot_m: 0.0,
            snapshots: 0,
            turned_rad: 0.0,
            after_turn_m: 0.0,
            uniform_field: false,
            turned_in_uniform_rad: 0.0,
            gauge,
            config,
        }
    }

    /// The seed of the relocalization's particles.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Gather the window: frames within `window_m` of odometry, subsampled.
    fn window(&self, odom: &Planar) -> Vec<Vec<Sample>> {
        self.history
            .window(odom, self.travelled_m, &self.extrinsics, &self.config)
    }

    /// Predicted field in the sensor frame for a window sample at pose `x`, its
    /// Jacobian with respect to (x, y, yaw), and the map's σ there (µT).
    fn predict(&self, x: &Planar, s: &Sample) -> SensorPrediction {
        predict(&self.map, x, self.z0, &(s.r_in_base, s.p_in_base))
    }

    /// Until a learnt θ has been confirmed (two snapshots), the calibration is
    /// still converging from the prior.
    fn calibrating(&self) -> bool {
        self.snapshots < 2
    }
}

impl Localizer for Roslac {
    fn name(&self) -> &'static str {
        "roslac"
    }

    fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if self.relocalizations > 0 {
            w.push(format!(
                "RoSLAC lost track and relocalized {} time(s) (see `state` in \
                 /estimate/diagnostics)",
                self.relocalizations
            ));
        }
        if self.undone_handovers > 0 {
            // Hand-overs are a relocalization's and a slide's second hypothesis
            // (`slide`), so this stands on its own, with or without relocalizations.
            w.push(format!(
                "RoSLAC undid {} hand-over(s) of its pose (a relocalization or a slide's \
                 second hypothesis): the pose it had replaced, refined alongside, explained \
                 the readings after better",
                self.undone_handovers
            ));
        }
        if self.search.is_some() {
            w.push("RoSLAC was lost at the end of the run (its last poses follow odometry)".into());
        }
        w
    }

    fn step(&mut self, odom: Planar, readings_ut: &[Option<Vector3<f64>>]) -> Estimate {
        if self.last_odom.is_none() {
            self.begin_start_check(odom, readings_ut);
        }
        // 1. Predict with the odometry increment.
        let increment = self.last_odom.map(|o| o.between(&odom)).unwrap_or_default();
        let moved_m = (increment.x.powi(2) + increment.y.powi(2)).sqrt();
        self.turned_rad += increment.yaw.abs();
        if self.turned_rad >= self.config.heading_after_turn_rad {
            self.after_turn_m += moved_m;
        }
        self.travelled_m += moved_m;
        self.last_odom = Some(odom);
        let prediction = self.pose.compose(&increment);
        self.good.get_or_insert((self.pose, odom));
        self.history.push(
            Past {
                odom,
                readings: readings_ut.to_vec(),
                travelled_m: self.travelled_m,
            },
            self.config.max_window_frames,
        );
        if let Some((since, _)) = self.since_handover.as_mut() {
            *since += moved_m;
        }
        if self.search.is_some() {
            self.search_step(odom, prediction, readings_ut);
            return self.estimate(0.0, None);
        }
        // 2. Sequence accumulation (Eq. 12–14).
        let window = self.window(&odom);
        // 3. Alternating optimization.
        let mut pose = prediction;
        let mut residual = 0.0;
        let mut degeneracy = Degeneracy::default();
        let mut calib: Vec<Calibration> = self.rls.clone();
        for _ in 0..self.config.alternations {
            // a. calibration by gradient descent (Eq. 15–17), warm-started from the
            //    RLS θ; with `uniform_field_posterior`, in a uniform field, the
            //    RLS's posterior instead
            for (i, (theta, samples)) in calib.iter_mut().zip(&window).enumerate() {
                if self.config.uniform_field_posterior && self.uniform_field {
                    *theta = self.window_posterior(i, samples, &pose);
                } else {
                    self.descend(theta, samples, &pose);
                }
            }
            if self.config.hold_heading_gauge {
                // A window cannot tell a heading error from a common rotation:
                // its θ keeps the long-run (RLS) one's, which may move within
                // the bound over many windows, turns and odometry.
                self.gauge
                    .hold_at(&mut calib, self.gauge.rotation(&self.rls));
            }
            // b. pose by Gauss-Newton (Eq. 18–21)
            let (x, r, d) = self.gauss_newton(pose, &prediction, &increment, &window, &calib);
            pose = x;
            residual = r;
            degeneracy = d;
        }
        self.pose = pose;
        self.uniform_field = degeneracy.uniform();
        if self.uniform_field {
            self.turned_in_uniform_rad += increment.yaw.abs();
        } else {
            self.turned_in_uniform_rad = 0.0;
        }
        // A hand-over on probation: the pose it replaced, refined alongside, may
        // undo it ([`probation`]).
        let on_probation = self.probation.is_some();
        if let Some(probation) = self.probation.take() {
            self.probation =
                self.try_handover(probation, &increment, &window, readings_ut, odom, moved_m);
        }
        // The consistency test gates the calibration and detects a loss (at the
        // replaced pose if the probation just went back to it).
        let fit = self.window_fit(&self.pose, &window);
        // From the raw readings' prior θ (C = I, b = 0) the first windows are
        // inconsistent because θ is wrong, not the pose, and only the RLS can make
        // them consistent: until a learnt θ has been confirmed, a degraded window
        // still feeds it (withholding it there kept the suite's real-lab run
        // degraded until it was declared lost, 3.5 s in, and relocalized wrongly).
        // A window inconsistent past `lost_q` is still a loss.
        let calibrating = self.calibrating();
        let state = self
            .health
            .update(fit, moved_m, self.config.window_m, !on_probation);
        let state = self.slide_step(state, &fit, &degeneracy, &window, odom, on_probation);
        match state {
            // 4. RLS post-filter (Eq. 22–25), only from a consistent window.
            // Nor while a hand-over is on probation: its pose may be the wrong one.
            TrackState::Tracking if on_probation => self.good = Some((self.pose, odom)),
            TrackState::Degraded if on_probation => {}
            TrackState::Tracking => self.feed_calibration(readings_ut, &degeneracy, odom, moved_m),
            TrackState::Degraded if calibrating => {
                self.feed_calibration(readings_ut, &degeneracy, odom, moved_m)
            }
            TrackState::Degraded => {}
            TrackState::Lost => {
                // Lost on probation: search from the better of the two hypotheses.
                if let Some(probation) = self.probation.take() {
                    if probation.replaced_leads() {
                        self.good = Some((probation.replaced, odom));
                    }
                }
                // Back to the calibration from before the drift.
                self.restore(self.confirmed.clone());
                self.pending = self.confirmed.clone();
                self.tracked_since_snapshot_m = 0.0;
                let attempt = match self.since_handover {
                    Some((since, attempt)) if since < self.config.recovery.attempt_memory_m => {
                        attempt + 1
                    }
                    _ => 0,
                };
                self.start_search(odom, attempt, readings_ut);
                self.pose = self.propagated(&odom);
            }
        }
        self.replaced_by_check = false;
        match self.search {
            None => self.check_start(odom, readings_ut),
            Some(_) => self.start_check = None,
        }
        self.estimate(residual, Some(degeneracy))
    }
}

impl Roslac {
    fn estimate(&self, residual_ut: f64, degeneracy: Option<Degeneracy>) -> Estimate {
        Estimate {
            pose: self.pose,
            calibration: self.reported.clone(),
            residual_ut,
            degeneracy,
            health: Some(crate::localizer::Health {
                state: if self.search.is_some() || self.replaced_by_check {
                    TrackState::Lost
                } else {
                    self.health.state()
                },
                consistency: self.health.last.q,
                sigma_r_ut: self.health.sigma_r_ut(),
            }),
        }
    }
}
