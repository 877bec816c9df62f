//! Sensor models: magnetometer distortion (Tolles-Lawson, hard + soft iron) with
//! noise, and wheel odometry integrated from the encoders.
//!
//! Calibration convention (paper Eq. 5, docs/log-contract.md): `B_env_in_sensor = C · B_raw + b`,
//! so the generator writes `B_raw = C⁻¹ (B_env_in_sensor − b) + n`, n ~ N(0, σ² I).

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use crate::error::{Error, Result};

/// A sensor's distortion is its true calibration θ (the one shared type): the
/// generator writes `B_raw = θ.distort(B_env) + n`.
pub use magsim_msgs::Calibration;

/// Which distortion set a run uses.
#[derive(Clone, Debug, PartialEq)]
pub enum DistortionSpec {
    /// [`default_distortions`]: fixed, documented, non-trivial.
    Default,
    /// Drawn from the run's RNG: diagonals U(0.85, 1.15), off-diagonals U(−0.1, 0.1),
    /// b U(−30, 30) µT per axis.
    Random,
    /// The sensors a `Random` run of this seed has (`random:SEED`): the same robot
    /// in another log, such as the calibration drive before a run (the drive has a
    /// seed of its own, and `Random` would give it other sensors).
    RandomOf(u64),
    /// None: C = I, b = 0 (ideal sensors, e.g. for a survey with calibrated sensors).
    Identity,
    /// Read from a TOML file ([`magsim_msgs::calibration`] has the format).
    File(std::path::PathBuf),
}

impl std::str::FromStr for DistortionSpec {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(match s {
            "default" => Self::Default,
            "random" => Self::Random,
            "identity" | "none" => Self::Identity,
            other => match other.strip_prefix("random:").map(str::parse) {
                Some(Ok(seed)) => Self::RandomOf(seed),
                _ => Self::File(other.into()),
            },
        })
    }
}

impl std::fmt::Display for DistortionSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Self::Default => f.write_str("default"),
            Self::Random => f.write_str("random"),
            Self::RandomOf(seed) => write!(f, "random:{seed}"),
            Self::Identity => f.write_str("identity"),
            Self::File(p) => write!(f, "{}", p.display()),
        }
    }
}

impl DistortionSpec {
    /// `n` random distortions, drawn in turn from `rng`.
    fn draw(n: usize, rng: &mut impl Rng) -> Result<Vec<Calibration>> {
        Ok((0..n).map(|_| random_distortion(rng)).collect())
    }

    /// The distortion of each of `n` sensors. `rng` is the run's RNG (used by `Random`).
    /// Sensors are `mag_0 … mag_<n-1>`, as the robot names them.
    pub fn resolve(&self, n: usize, rng: &mut impl Rng) -> Result<Vec<Calibration>> {
        match self {
            Self::Default => Ok(default_distortions(n)),
            Self::Identity => Ok(vec![Calibration::identity(); n]),
            Self::Random => Self::draw(n, rng),
            // A run's distortions are its RNG's first draws (`sim::run::generate`).
            Self::RandomOf(seed) => {
                Self::draw(n, &mut rand_chacha::ChaCha8Rng::seed_from_u64(*seed))
            }
            Self::File(path) => {
                let frames: Vec<String> = (0..n).map(magsim_msgs::mag_frame).collect();
                Ok(magsim_msgs::calibration::read_file(path, &frames)?)
            }
        }
    }
}

/// One random distortion in the documented ranges.
pub fn random_distortion(rng: &mut impl Rng) -> Calibration {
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
        if let Ok(d) = Calibration::checked(c, b) {
            return d;
        }
    }
}

/// The default set: eight documented distortions (repeated if a robot has more
/// sensors). Scale errors of 2–12 %, cross-axis terms up to 0.08, hard-iron biases of
/// 4–25 µT, as a steel chassis and motors give.
pub fn default_distortions(n: usize) -> Vec<Calibration> {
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
            Calibration::checked(Matrix3::from_row_slice(&c), Vector3::from(b))
                .expect("the default set is well-conditioned")
        })
        .collect()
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
            assert!((d.apply(&d.distort(&b)) - b).norm() < 1e-12);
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
        let frames: Vec<String> = (0..8).map(magsim_msgs::mag_frame).collect();
        let text = magsim_msgs::calibration::file_text(frames.iter().map(String::as_str).zip(&set));
        std::fs::write(&path, text).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let spec = DistortionSpec::File(path.clone());
        let back = spec.resolve(8, &mut rng).unwrap();
        for (a, b) in set.iter().zip(&back) {
            assert!((a.c - b.c).norm() < 1e-12 && (a.b_ut - b.b_ut).norm() < 1e-12);
        }
        std::fs::write(
            &path,
            "[[sensor]]\nframe_id = \"mag_9\"\nc = [1,0,0,0,1,0,0,0,1]\nb_ut = [0,0,0]\n",
        )
        .unwrap();
        assert!(spec
            .resolve(8, &mut rng)
            .unwrap_err()
            .to_string()
            .contains("mag_9"));
        std::fs::write(&path, "[[sensor]]\nframe_id = 3\n").unwrap();
        let e = spec.resolve(8, &mut rng).unwrap_err().to_string();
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
