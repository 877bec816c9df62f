//! RoSLAC's pose step (paper Eq. 18–21): Gauss–Newton of (x, y, yaw) on the
//! window with the odometry prior of the frame's travel, the readings' say left
//! out of the directions they cannot tell.

use magsim_msgs::calibration::Calibration;
use nalgebra::{Matrix3, SVector, Vector3};

use super::window::Sample;
use super::SNAPSHOT_WINDOWS;
use crate::localizer::{Degeneracy, Planar};
use crate::observability::PoseInformation;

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

impl super::Roslac {
    /// Eq. 18–21: Gauss-Newton of the pose with the odometry prior of a frame
    /// whose odometry moved by `increment` ([`Roslac::frame_prior`]), updating
    /// only the floor directions the window's field can see (see [`Degeneracy`]).
    pub(super) fn gauss_newton(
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
    pub(super) fn frame_prior(&self, increment: &Planar) -> (f64, f64) {
        let (moved_m, turned_rad) = (increment.x.hypot(increment.y), increment.yaw.abs());
        let scale = |travel_m: f64| (travel_m.max(MIN_PRIOR_TRAVEL_M) / PRIOR_TRAVEL_M).sqrt();
        (
            self.config.prior_xy_m * scale(moved_m + self.array_radius_m * turned_rad),
            self.config.prior_yaw_rad * scale(moved_m + TURN_TRAVEL_M_PER_RAD * turned_rad),
        )
    }

    /// [`Roslac::gauss_newton`] with a prior of σ `prior` (m, rad) on `prediction`.
    pub(super) fn gauss_newton_with(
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
    pub(super) fn holds_yaw(&self) -> bool {
        self.turned_rad < self.config.heading_after_turn_rad
            || (self.uniform_field
                && (self.after_turn_m < self.config.window_m * SNAPSHOT_WINDOWS
                    || self.turned_in_uniform_rad < self.config.uniform_field_turn_rad))
    }
}
