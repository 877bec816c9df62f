//! Sensor models: magnetometer distortion (Tolles-Lawson, hard + soft iron) with
//! noise, and wheel odometry integrated from the encoders.
//!
//! Calibration convention (paper Eq. 5, DESIGN.md): `B_env_in_sensor = C · B_raw + b`,
//! so the generator writes `B_raw = C⁻¹ (B_env_in_sensor − b) + n`, n ~ N(0, σ² I).

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// θ of one sensor: C (dimensionless) and b (µT).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Distortion {
    pub c: Matrix3<f64>,
    pub b_ut: Vector3<f64>,
    /// C⁻¹, kept so every reading does not invert C again.
    c_inv: Matrix3<f64>,
}

impl Distortion {
    /// Fails when C is singular or badly conditioned (no real sensor is).
    pub fn new(c: Matrix3<f64>, b_ut: Vector3<f64>) -> Result<Self> {
        let svd = c.svd(false, false);
        let (max, min) = (svd.singular_values.max(), svd.singular_values.min());
        if !(min > 0.0 && max / min < 1e3) || !b_ut.iter().all(|v| v.is_finite()) {
            return Err(Error::Invalid {
                what: format!("calibration matrix C is singular or ill-conditioned: {c}"),
            });
        }
        let c_inv = c.try_inverse().ok_or_else(|| Error::Invalid {
            what: "calibration matrix C is singular".into(),
        })?;
        Ok(Self { c, b_ut, c_inv })
    }

    pub fn identity() -> Self {
        Self::new(Matrix3::identity(), Vector3::zeros()).expect("identity is invertible")
    }

    /// The noiseless raw reading for a true field in the sensor frame (µT).
    pub fn distort(&self, b_env_ut: &Vector3<f64>) -> Vector3<f64> {
        self.c_inv * (b_env_ut - self.b_ut)
    }

    /// The calibrated field for a raw reading (µT): `C · B_raw + b`.
    pub fn correct(&self, b_raw_ut: &Vector3<f64>) -> Vector3<f64> {
        self.c * b_raw_ut + self.b_ut
    }
}

/// Which distortion set a run uses.
#[derive(Clone, Debug, PartialEq)]
pub enum DistortionSpec {
    /// [`default_distortions`]: fixed, documented, non-trivial.
    Default,
    /// Drawn from the run's RNG: diagonals U(0.85, 1.15), off-diagonals U(−0.1, 0.1),
    /// b U(−30, 30) µT per axis.
    Random,
    /// None: C = I, b = 0 (ideal sensors, e.g. for a survey with calibrated sensors).
    Identity,
    /// Read from a TOML file (see [`DistortionFile`]).
    File(std::path::PathBuf),
}

impl std::str::FromStr for DistortionSpec {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(match s {
            "default" => Self::Default,
            "random" => Self::Random,
            "identity" | "none" => Self::Identity,
            path => Self::File(path.into()),
        })
    }
}

impl std::fmt::Display for DistortionSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Self::Default => f.write_str("default"),
            Self::Random => f.write_str("random"),
            Self::Identity => f.write_str("identity"),
            Self::File(p) => write!(f, "{}", p.display()),
        }
    }
}

/// A distortion file:
///
/// ```toml
/// [[sensor]]
/// frame_id = "mag_0"
/// c = [1.05, 0.02, 0.0,  -0.01, 0.97, 0.03,  0.0, 0.01, 1.02]   # row-major
/// b_ut = [4.0, -6.5, 2.0]
/// ```
///
/// Every sensor of the robot must appear once. `magsim calibrate` writes this format.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistortionFile {
    pub sensor: Vec<SensorDistortion>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorDistortion {
    pub frame_id: String,
    pub c: [f64; 9],
    pub b_ut: [f64; 3],
}

impl DistortionSpec {
    /// The distortion of each of `n` sensors. `rng` is the run's RNG (used by `Random`).
    pub fn resolve(&self, n: usize, rng: &mut impl Rng) -> Result<Vec<Distortion>> {
        match self {
            Self::Default => Ok(default_distortions(n)),
            Self::Identity => Ok(vec![Distortion::identity(); n]),
            Self::Random => Ok((0..n).map(|_| random_distortion(rng)).collect()),
            Self::File(path) => read_distortion_file(path, n),
        }
    }
}

/// One random distortion in the documented ranges.
pub fn random_distortion(rng: &mut impl Rng) -> Distortion {
    loop {
        let c = Matrix3::from_fn(|i, j| {
            if i == j {
                rng.random_range(0.85..1.15)
            } else {
                rng.random_range(-0.1..0.1)
            }
        });
        let b = Vector3::from_fn(|_, _| rng.random_range(-30.0..30.0));
        // With these ranges C is diagonally dominant, so this never loops.
        if let Ok(d) = Distortion::new(c, b) {
            return d;
        }
    }
}

/// The default set: eight documented distortions (repeated if a robot has more
/// sensors). Scale errors of 2–12 %, cross-axis terms up to 0.08, hard-iron biases of
/// 4–25 µT, as a steel chassis and motors give.
pub fn default_distortions(n: usize) -> Vec<Distortion> {
    const SET: [([f64; 9], [f64; 3]); 8] = [
        (
            [1.06, 0.03, -0.02, 0.01, 0.95, 0.04, -0.03, 0.02, 1.03],
            [6.0, -4.0, 9.0],
        ),
        (
            [0.93, -0.05, 0.02, 0.04, 1.08, -0.01, 0.02, 0.06, 0.97],
            [-12.0, 3.5, -5.0],
        ),
        (
            [1.10, 0.02, 0.05, -0.03, 0.98, 0.02, 0.01, -0.04, 0.91],
            [2.5, 14.0, -8.0],
        ),
        (
            [0.97, 0.08, -0.01, 0.02, 1.04, 0.03, -0.05, 0.01, 1.07],
            [-7.0, -9.5, 3.0],
        ),
        (
            [1.02, -0.04, 0.03, 0.06, 0.92, -0.02, 0.03, 0.05, 1.12],
            [18.0, -2.0, -11.0],
        ),
        (
            [0.95, 0.01, -0.06, -0.02, 1.05, 0.07, 0.04, -0.03, 0.99],
            [-4.0, 21.0, 6.5],
        ),
        (
            [1.08, -0.02, 0.01, 0.03, 1.01, -0.05, -0.02, 0.04, 0.94],
            [9.0, 5.0, -24.0],
        ),
        (
            [0.99, 0.05, 0.04, -0.06, 0.96, 0.01, 0.05, -0.02, 1.05],
            [-15.0, -6.0, 12.0],
        ),
    ];
    (0..n)
        .map(|i| {
            let (c, b) = SET[i % SET.len()];
            Distortion::new(Matrix3::from_row_slice(&c), Vector3::from(b))
                .expect("the default set is well-conditioned")
        })
        .collect()
}

/// Read a [`DistortionFile`] for `n` sensors.
pub fn read_distortion_file(path: &Path, n: usize) -> Result<Vec<Distortion>> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    let file: DistortionFile = toml::from_str(&text).map_err(|e| Error::Parse {
        path: Some(path.into()),
        line: e.span().map(|s| crate::world::line_of(&text, s.start)),
        message: e.message().to_string(),
    })?;
    let mut out = vec![None; n];
    for s in &file.sensor {
        let index = magsim_msgs::parse_mag_index(&s.frame_id)
            .filter(|&i| i < n)
            .ok_or_else(|| Error::InvalidIn {
                path: Some(path.into()),
                what: format!(
                    "unknown sensor frame '{}' (the robot has mag_0 … mag_{})",
                    s.frame_id,
                    n - 1
                ),
            })?;
        let d = Distortion::new(Matrix3::from_row_slice(&s.c), Vector3::from(s.b_ut))
            .map_err(|e| e.in_file(path))?;
        if out[index].replace(d).is_some() {
            return Err(Error::InvalidIn {
                path: Some(path.into()),
                what: format!("sensor '{}' appears twice", s.frame_id),
            });
        }
    }
    out.into_iter()
        .enumerate()
        .map(|(i, d)| {
            d.ok_or_else(|| Error::InvalidIn {
                path: Some(path.into()),
                what: format!("no distortion for sensor mag_{i}"),
            })
        })
        .collect()
}

/// Write distortions in the [`DistortionFile`] format.
pub fn distortion_file_text(distortions: &[Distortion]) -> String {
    let file = DistortionFile {
        sensor: distortions
            .iter()
            .enumerate()
            .map(|(i, d)| SensorDistortion {
                frame_id: magsim_msgs::mag_frame(i),
                c: std::array::from_fn(|k| d.c[(k / 3, k % 3)]),
                b_ut: [d.b_ut.x, d.b_ut.y, d.b_ut.z],
            })
            .collect(),
    };
    toml::to_string(&file).expect("a distortion file serializes")
}

/// Gaussian reading noise, σ in µT per axis.
#[derive(Clone, Copy, Debug)]
pub struct Noise {
    normal: Option<Normal<f64>>,
}

impl Noise {
    pub fn new(sigma_ut: f64) -> Result<Self> {
        if !(sigma_ut >= 0.0 && sigma_ut.is_finite()) {
            return Err(Error::Invalid {
                what: format!("noise σ must be a finite number ≥ 0 µT, got {sigma_ut}"),
            });
        }
        Ok(Self {
            normal: (sigma_ut > 0.0).then(|| Normal::new(0.0, sigma_ut).expect("σ > 0")),
        })
    }

    pub fn sample(&self, rng: &mut impl Rng) -> Vector3<f64> {
        match &self.normal {
            Some(n) => Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng)),
            None => Vector3::zeros(),
        }
    }
}

/// Planar odometry of a skid-steer robot from its wheel encoders.
///
/// Linear speed is the mean wheel rim speed. A skid steer slips sideways in turns,
/// so its yaw rate is well below `(v_r − v_l) / track`; the integration uses an
/// effective track (`track_m × track_scale`), as skid-steer drivers are tuned in
/// practice. What remains (slip that varies with speed, turn radius and load) is the
/// odometry's real drift.
#[derive(Clone, Debug)]
pub struct WheelOdometry {
    pub wheel_radius_m: f64,
    pub effective_track_m: f64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    last_left: Option<f64>,
    last_right: Option<f64>,
    /// Body-frame speeds of the last update, m/s and rad/s.
    pub v: f64,
    pub omega: f64,
}

impl WheelOdometry {
    pub fn new(wheel_radius_m: f64, effective_track_m: f64) -> Self {
        Self {
            wheel_radius_m,
            effective_track_m,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            last_left: None,
            last_right: None,
            v: 0.0,
            omega: 0.0,
        }
    }

    /// Update from the mean left and right wheel angles (rad, unwrapped) after `dt` s.
    pub fn update(&mut self, left_rad: f64, right_rad: f64, dt: f64) {
        let (Some(l0), Some(r0)) = (self.last_left, self.last_right) else {
            self.last_left = Some(left_rad);
            self.last_right = Some(right_rad);
            return;
        };
        let dl = (left_rad - l0) * self.wheel_radius_m;
        let dr = (right_rad - r0) * self.wheel_radius_m;
        let ds = (dl + dr) / 2.0;
        let dyaw = (dr - dl) / self.effective_track_m;
        // Midpoint integration of the unicycle.
        let mid = self.yaw + dyaw / 2.0;
        self.x += ds * mid.cos();
        self.y += ds * mid.sin();
        self.yaw += dyaw;
        if dt > 0.0 {
            self.v = ds / dt;
            self.omega = dyaw / dt;
        }
        self.last_left = Some(left_rad);
        self.last_right = Some(right_rad);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn distortion_inverts_exactly() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..100 {
            let d = random_distortion(&mut rng);
            let b = Vector3::new(
                rng.random_range(-60.0..60.0),
                rng.random_range(-60.0..60.0),
                rng.random_range(-60.0..60.0),
            );
            assert!((d.correct(&d.distort(&b)) - b).norm() < 1e-12);
            for i in 0..3 {
                assert!((0.85..1.15).contains(&d.c[(i, i)]));
                assert!((-30.0..30.0).contains(&d.b_ut[i]));
            }
        }
    }

    #[test]
    fn default_set_is_nontrivial() {
        for d in default_distortions(8) {
            assert!((d.c - Matrix3::identity()).norm() > 0.05);
            assert!(d.b_ut.norm() > 4.0);
        }
    }

    #[test]
    fn distortion_file_round_trips() {
        let dir = std::env::temp_dir().join(format!("magsim-dist-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("d.toml");
        let set = default_distortions(8);
        std::fs::write(&path, distortion_file_text(&set)).unwrap();
        let back = read_distortion_file(&path, 8).unwrap();
        for (a, b) in set.iter().zip(&back) {
            assert!((a.c - b.c).norm() < 1e-12 && (a.b_ut - b.b_ut).norm() < 1e-12);
        }
        std::fs::write(
            &path,
            "[[sensor]]\nframe_id = \"mag_9\"\nc = [1,0,0,0,1,0,0,0,1]\nb_ut = [0,0,0]\n",
        )
        .unwrap();
        assert!(read_distortion_file(&path, 8)
            .unwrap_err()
            .to_string()
            .contains("mag_9"));
        std::fs::write(&path, "[[sensor]]\nframe_id = 3\n").unwrap();
        let e = read_distortion_file(&path, 8).unwrap_err().to_string();
        assert!(e.contains("d.toml:2"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn odometry_integrates_a_straight_line_and_a_turn() {
        let mut odo = WheelOdometry::new(0.1, 0.5);
        odo.update(0.0, 0.0, 0.02);
        odo.update(10.0, 10.0, 0.02);
        assert!((odo.x - 1.0).abs() < 1e-12 && odo.y.abs() < 1e-12);
        // Turn in place by π/2: dr − dl = π/2 · 0.5.
        let quarter = std::f64::consts::FRAC_PI_2 * 0.5 / 2.0 / 0.1;
        odo.update(10.0 - quarter, 10.0 + quarter, 0.02);
        assert!((odo.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
