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

use nalgebra::{Matrix3, SVector, Vector3};

mod config;
mod gauge;
mod health;
mod lost;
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
use crate::observability::PoseInformation;
use crate::sensor_model::{predict, SensorPrediction};
use health::Health;
use probation::Probation;
use recovery::Relocalizer;
pub use snapshot::SNAPSHOT_WINDOWS;
use snapshot::{RlsPart, RlsState};
use window::{History, Past, Sample};

/// The travel the odometry prior's σ (`prior_xy_m`, `prior_yaw_rad`) is given
/// per, m: one frame at 1 m/s and 100 Hz, the rate and speed the first stage
/// set those σ per frame at, so that runs there keep their figures.
pub const PRIOR_TRAVEL_M: f64 = 0.01;

/// The travel a radian of odometry's turning counts as in the heading's prior,
/// m: a skid steer's heading errs in turns by their slip (a few per cent of the
/// turn) more than on a metre straight, and the readings must be free to
/// correct it there. 1 m/rad keeps the first stage's per-frame σ in the
/// generator's turns in place (1 rad/s at 100 Hz), as [`PRIOR_TRAVEL_M`] does at
/// 1 m/s. The position's prior counts a turn as the arc the sensors sweep
/// (their RMS radius: 0.32 m on the Scout Mini), the new field they read; the
/// base itself does not move. Measured on the suite's cells (three map draws)
/// and five unseen worlds: the arc for both gave the arctic plant's worst run
/// on the second map draw 0.337 → 0.432 m (5 s beyond 1 m); 1 m/rad for both
/// the equatorial hall, which spins in place, 0.325 → 0.407 m on the first;
/// split as here, the worst runs of those draws are 0.331 and 0.357 m (0.356
/// and 0.337 with the per-frame prior); 3 m/rad for both lost an unseen
/// parking deck again (2.99 m).
pub const TURN_TRAVEL_M_PER_RAD: f64 = 1.0;

/// The least travel a frame's prior counts, m: a numerical guard only, so that a
/// standing robot's prior stays finite (1 µm: its σ a hundredth of the
/// configured one).
const MIN_PRIOR_TRAVEL_M: f64 = 1e-6;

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
        let prior = M12::from_diagonal(&rls_prior);
        let at_prior = RlsState::prior(&rls_prior, n);
        let rotations: Vec<Matrix3<f64>> = extrinsics.iter().map(|(r, _)| *r).collect();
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
            gauge: {
                let mut gauge = HeadingGauge::new(&rotations);
                gauge.learn(&vec![prior; n]);
                gauge
            },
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

    /// Eq. 18–21: Gauss-Newton of the pose with the odometry prior of a frame
    /// whose odometry moved by `increment` ([`Roslac::frame_prior`]), updating
    /// only the floor directions the window's field can see (see [`Degeneracy`]).
    fn gauss_newton(
        &self,
        pose: Planar,
        prediction: &Planar,
        increment: &Planar,
        window: &[Vec<Sample>],
        calib: &[Calibration],
    ) -> (Planar, f64, Degeneracy) {
        let prior = self.frame_prior(increment);
        self.gauss_newton_with(pose, prediction, window, calib, prior)
    }

    /// The σ (m, rad) of the odometry prior of a frame whose odometry moved by
    /// `increment`: the configured σ per [`PRIOR_TRAVEL_M`] of travel, a turn
    /// counted at [`TURN_TRAVEL_M_PER_RAD`] for the heading and as the array's
    /// arc for the position, the variance growing with the travel, as
    /// odometry's error does and as the map tells more of the pose. Each
    /// frame's fit starts from the last one moved by odometry and sees mostly
    /// the same window, so a prior per frame would let a map's error of a given
    /// size pull the pose by as much per frame at any speed or rate: further per metre the
    /// slower the robot drives or the faster it reads (an unseen parking deck at 0.6 m/s,
    /// its GP map 2–3 µT off under a 14 µT horizontal field, went 12° off in 3 s and was
    /// lost for 39 s at 3.3 m ATE; its true-field map 0.012 m). A standing robot's pose
    /// stays where odometry holds it.
    fn frame_prior(&self, increment: &Planar) -> (f64, f64) {
        let (moved_m, turned_rad) = (increment.x.hypot(increment.y), increment.yaw.abs());
        let scale = |travel_m: f64| (travel_m.max(MIN_PRIOR_TRAVEL_M) / PRIOR_TRAVEL_M).sqrt();
        (
            self.config.prior_xy_m * scale(moved_m + self.array_radius_m * turned_rad),
            self.config.prior_yaw_rad * scale(moved_m + TURN_TRAVEL_M_PER_RAD * turned_rad),
        )
    }

    /// [`Roslac::gauss_newton`] with a prior of σ `prior` (m, rad) on `prediction`.
    fn gauss_newton_with(
        &self,
        pose: Planar,
        prediction: &Planar,
        window: &[Vec<Sample>],
        calib: &[Calibration],
        (prior_xy_m, prior_yaw_rad): (f64, f64),
    ) -> (Planar, f64, Degeneracy) {
        let mut x = pose;
        let sigma_r = self.health.sigma_r_ut();
        let s2 = sigma_r * sigma_r;
        let prior = SVector::<f64, 3>::new(
            prior_xy_m.powi(-2),
            prior_xy_m.powi(-2),
            prior_yaw_rad.powi(-2),
        );
        let mut mean_residual = 0.0;
        let mut degeneracy = Degeneracy::default();
        for _ in 0..self.config.gn_iterations {
            let (mut h, mut g) = (Matrix3::zeros(), Vector3::zeros());
            let mut info = PoseInformation::default();
            let (mut sum_r, mut count) = (0.0, 0.0);
            for (samples, theta) in window.iter().zip(calib) {
                for s in samples {
                    let p = self.predict(&x, s);
                    let r = theta.apply(&s.raw_ut) - p.field_ut;
                    let j = -p.jacobian; // ∂r/∂x
                    let jtj = j.transpose() * j;
                    info.add_product(&jtj);
                    // Weight by reading and map uncertainty, with a Huber loss so that
                    // a map error of several σ cannot drag the pose.
                    let var = s2 + p.map_sigma_ut * p.map_sigma_ut;
                    let z = r.norm() / var.sqrt();
                    let w = if z > self.config.huber_k {
                        self.config.huber_k / z
                    } else {
                        1.0
                    } / var;
                    h += jtj * w;
                    g += j.transpose() * r * w;
                    sum_r += r.norm();
                    count += 1.0;
                }
            }
            mean_residual = if count > 0.0 { sum_r / count } else { 0.0 };
            // Degenerate floor directions: drop the readings' say in them, so the
            // odometry prior alone carries the pose there.
            degeneracy = Degeneracy::of(&info, self.config.degenerate_gradient_ut_per_m, sigma_r);
            let mut keep = Matrix3::identity();
            if self.holds_yaw() {
                keep[(2, 2)] = 0.0;
            }
            for k in 0..degeneracy.suppressed as usize {
                let u = degeneracy.conditioning.directions.column(k);
                let u = Vector3::new(u[0], u[1], 0.0);
                keep -= u * u.transpose();
            }
            let h = keep * h * keep + Matrix3::from_diagonal(&prior);
            let dx_prior = Vector3::new(
                x.x - prediction.x,
                x.y - prediction.y,
                crate::localizer::wrap(x.yaw - prediction.yaw),
            );
            let g = keep * g + prior.component_mul(&dx_prior);
            let Some(dx) = h.cholesky().map(|c| c.solve(&(-g))) else {
                break;
            };
            x = Planar::new(
                x.x + dx[0],
                x.y + dx[1],
                crate::localizer::wrap(x.yaw + dx[2]),
            );
            if dx.norm() < 1e-6 {
                break;
            }
        }
        (x, mean_residual, degeneracy)
    }

    /// Whether the heading is odometry's alone this frame: until the array has
    /// turned by `heading_after_turn_rad` ([`RoslacConfig`]), and after that,
    /// where the last window's field was uniform (both floor directions
    /// degenerate), until [`SNAPSHOT_WINDOWS`] windows of travel past the turn
    /// (the span after which a calibration snapshot is trusted). A uniform field
    /// tells the heading only through its direction in the calibrated readings,
    /// and a sensor's hard iron b
    /// is told from a heading error only once the RLS has readings from the
    /// second heading; a varying field also tells it by its pattern across the
    /// array, whatever b. The suite's arctic plant (random distortions, seed 2)
    /// turns its first corner on flat floor: freed there at once, the heading
    /// went 5–7° off within two seconds (the horizontal field is weak; a degree
    /// of heading is a tenth of a µT), the position then 1.7 m, and the run
    /// was lost (4.78 m; README "Flat fields and degeneracy"). And where the
    /// field is uniform, until odometry has turned there by
    /// `uniform_field_turn_rad`: a straight drive keeps odometry's heading
    /// better than a map's field direction does.
    fn holds_yaw(&self) -> bool {
        self.turned_rad < self.config.heading_after_turn_rad
            || (self.uniform_field
                && (self.after_turn_m < self.config.window_m * SNAPSHOT_WINDOWS
                    || self.turned_in_uniform_rad < self.config.uniform_field_turn_rad))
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
