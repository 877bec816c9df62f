//! The interface every localizer shares, planar poses, and the one driver loop.
//!
//! A localizer gets, per 100 Hz frame, the wheel-odometry pose at that instant (in
//! the `odom` frame: only its increments matter) and the raw readings, and answers
//! with its pose and calibration estimate. The driver interpolates odometry to the
//! frames, times each step, and collects the results.

use magsim_msgs::Calibration;
use nalgebra::{Matrix3, Vector3};

use crate::log::{OdomSample, RobotInput};

/// A planar pose (x, y in m, yaw in rad). magsim's robot drives on a flat floor, so
/// the estimators keep z, roll and pitch at the start pose's values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Planar {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Planar {
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }

    /// self ∘ other.
    pub fn compose(&self, other: &Planar) -> Planar {
        let (s, c) = self.yaw.sin_cos();
        Planar {
            x: self.x + c * other.x - s * other.y,
            y: self.y + s * other.x + c * other.y,
            yaw: wrap(self.yaw + other.yaw),
        }
    }

    pub fn inverse(&self) -> Planar {
        let (s, c) = self.yaw.sin_cos();
        Planar {
            x: -(c * self.x + s * self.y),
            y: s * self.x - c * self.y,
            yaw: wrap(-self.yaw),
        }
    }

    /// `self⁻¹ ∘ other`: other expressed in self's frame.
    pub fn between(&self, other: &Planar) -> Planar {
        self.inverse().compose(other)
    }

    pub fn rotation(&self) -> Matrix3<f64> {
        rot_z(self.yaw)
    }

    /// As a 3-D pose at height `z`, level (the floor is flat).
    pub fn at_height(&self, z: f64) -> nalgebra::Isometry3<f64> {
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(self.x, self.y, z),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw),
        )
    }
}

pub fn rot_z(yaw: f64) -> Matrix3<f64> {
    let (s, c) = yaw.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

pub fn wrap(a: f64) -> f64 {
    let mut a = a.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

/// What a localizer reports after a frame.
#[derive(Clone, Debug)]
pub struct Estimate {
    pub pose: Planar,
    pub calibration: Vec<Calibration>,
    /// Diagnostics: mean calibrated residual against the map, µT.
    pub residual_ut: f64,
    /// How well the frame's readings determined the pose (RoSLAC; `None` for
    /// localizers that do not report it).
    pub degeneracy: Option<Degeneracy>,
    /// Whether the estimate is consistent with the map (RoSLAC, RBPF; `None` for
    /// localizers that do not report it).
    pub health: Option<Health>,
}

/// A frame's consistency report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Health {
    pub state: crate::roslac::TrackState,
    /// Mean normalised squared residual of the window (1 when consistent).
    pub consistency: f64,
    /// The reading scale the estimator weighs residuals with, µT.
    pub sigma_r_ut: f64,
}

/// The conditioning of a frame's pose update.
///
/// From the window's pose information (see [`crate::observability`]): the RMS
/// field gradient along the weakest and the strongest floor direction. A direction
/// whose gradient is below the threshold is *degenerate*: the readings barely
/// change along it, so residual biases of tenths of a µT (map error, calibration
/// error) would move the estimate by metres. The frame is flagged and the
/// localizer leaves such directions to odometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Degeneracy {
    pub conditioning: crate::observability::XyConditioning,
    /// Fisher information along the weakest and strongest floor direction for the
    /// localizer's reading σ, 1/m² (the xy eigenvalues of Σ JᵀJ / σ²).
    pub information_per_m2: [f64; 2],
    /// Floor directions left to odometry: 0, 1 (the weakest) or 2.
    pub suppressed: u8,
}

impl Default for Degeneracy {
    fn default() -> Self {
        Self {
            conditioning: crate::observability::XyConditioning {
                gradients_ut_per_m: [0.0; 2],
                directions: nalgebra::Matrix2::identity(),
                yaw_gradient_ut_per_rad: 0.0,
            },
            information_per_m2: [0.0; 2],
            suppressed: 0,
        }
    }
}

impl Degeneracy {
    /// Some floor direction is degenerate (and was left to odometry).
    pub fn degenerate(&self) -> bool {
        self.suppressed > 0
    }

    /// Both floor directions are degenerate: the window's field is uniform.
    pub fn uniform(&self) -> bool {
        self.suppressed == 2
    }

    /// Classify accumulated pose information against `threshold_ut_per_m`, for
    /// readings of noise `sigma_ut`.
    pub fn of(
        info: &crate::observability::PoseInformation,
        threshold_ut_per_m: f64,
        sigma_ut: f64,
    ) -> Self {
        let conditioning = info.conditioning();
        let suppressed = conditioning
            .gradients_ut_per_m
            .iter()
            .filter(|&&g| g < threshold_ut_per_m)
            .count() as u8;
        let n = info.readings as f64;
        Self {
            conditioning,
            information_per_m2: conditioning
                .gradients_ut_per_m
                .map(|g| g * g * n / (sigma_ut * sigma_ut)),
            suppressed,
        }
    }
}

/// Predict with odometry, update with readings, report: the shared interface.
pub trait Localizer {
    fn name(&self) -> &'static str;
    /// One frame: the odometry pose at its instant and the raw readings (µT).
    fn step(&mut self, odom: Planar, readings_ut: &[Option<Vector3<f64>>]) -> Estimate;
    /// What went wrong during the run that the user should know (none by default).
    fn warnings(&self) -> Vec<String> {
        Vec::new()
    }
}

/// Result of driving a localizer over a log.
#[derive(Clone, Debug, Default)]
pub struct Run {
    pub t_ns: Vec<u64>,
    pub estimates: Vec<Estimate>,
    pub frame_ms: Vec<f64>,
    /// Readings missing or not finite, over all frames and sensors.
    pub skipped_readings: u64,
    /// The localizer's warnings at the end of the run.
    pub warnings: Vec<String>,
    /// Resets of the localizer to ground truth (the paper's protocol uses them). The
    /// driver has no ground truth to reset to, so this stays 0; it is carried so the
    /// estimate log and the score report it from the run, not from a constant.
    pub resets: u64,
    /// Per frame, the sensors off the map's extent at the estimated pose (their
    /// readings carried no information); filled by the session, which has the map.
    pub off_map_sensors: Vec<u8>,
}

/// Odometry at `t` by linear interpolation (yaw unwrapped between samples).
pub fn odometry_at(odometry: &[OdomSample], t: u64) -> Planar {
    let i = odometry.partition_point(|o| o.t_ns <= t);
    let (a, b) = match i {
        0 => (odometry[0], odometry[0]),
        i if i >= odometry.len() => (odometry[odometry.len() - 1], odometry[odometry.len() - 1]),
        i => (odometry[i - 1], odometry[i]),
    };
    let w = if b.t_ns > a.t_ns {
        (t.saturating_sub(a.t_ns)) as f64 / (b.t_ns - a.t_ns) as f64
    } else {
        0.0
    };
    Planar {
        x: a.x + w * (b.x - a.x),
        y: a.y + w * (b.y - a.y),
        yaw: wrap(a.yaw + w * wrap(b.yaw - a.yaw)),
    }
}

/// The driver loop: every frame through the localizer, timed.
pub fn drive(localizer: &mut dyn Localizer, input: &RobotInput) -> Run {
    let mut run = Run::default();
    for frame in &input.frames {
        let odom = odometry_at(&input.odometry, frame.t_ns);
        run.skipped_readings += u64::from(frame.skipped);
        let started = std::time::Instant::now();
        let estimate = localizer.step(odom, &frame.readings_ut);
        run.frame_ms.push(started.elapsed().as_secs_f64() * 1e3);
        run.t_ns.push(frame.t_ns);
        run.estimates.push(estimate);
    }
    run.warnings = localizer.warnings();
    run
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_algebra() {
        let a = Planar::new(1.0, 2.0, 0.7);
        let b = Planar::new(-0.3, 0.4, -2.0);
        let ab = a.compose(&b);
        let back = a.between(&ab);
        assert!(
            (back.x - b.x).abs() < 1e-12
                && (back.y - b.y).abs() < 1e-12
                && (back.yaw - b.yaw).abs() < 1e-12
        );
        let id = a.compose(&a.inverse());
        assert!(id.x.abs() < 1e-12 && id.y.abs() < 1e-12 && id.yaw.abs() < 1e-12);
    }
}
