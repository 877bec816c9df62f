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
//!   (`prior_xy_m`, `prior_yaw_rad` per frame), so a flat field cannot pull the pose
//!   far; where the field is informative the readings dominate.
//! - The gradient step is preconditioned per parameter (the C entries multiply raw
//!   fields of ~50 µT, the b entries 1), and the L2 term pulls C toward I rather than
//!   toward 0, which would bias the scale.
//! - Each frame's descent starts from the RLS estimate (all data so far) rather than
//!   from the previous window's, and Gauss-Newton uses the descended θ.
//! - The RLS prior is θ = (I, 0) with a weak information `rls_prior`, and the RLS
//!   forgets slowly (`rls_forgetting`, memory ≈ 50 m) so that the first,
//!   uncalibrated metres do not bias θ for ever.
//! - Residuals are weighted by the map's own σ where it has one (a GP map), with a
//!   Huber loss; the RLS down-weights samples where the map is unsure.

use nalgebra::{Matrix3, SVector, Vector3};

use magsim_msgs::calibration::{regressor, Calibration, M12};

use crate::localizer::{rot_z, Degeneracy, Estimate, Localizer, Planar};
use crate::map::GridMap;
use crate::observability::PoseInformation;
use crate::sensor_model::{predict, SensorPrediction};

/// The default degeneracy threshold on a floor direction's RMS field gradient,
/// µT/m: below it, a residual bias of a few tenths of a µT (map error, calibration
/// error) moves the estimate by tens of centimetres or more.
pub const DEGENERATE_GRADIENT_UT_PER_M: f64 = 1.0;

/// RoSLAC settings.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoslacConfig {
    /// Sequence length l in odometry distance, m. Default 0.5 (the paper's).
    pub window_m: f64,
    /// The sequence also stops where odometry has turned by more than this, rad.
    /// Default 0.3. Skid-steer odometry misjudges yaw in turns by a few per cent,
    /// which over a long turn in place rotates the window's older readings by
    /// degrees, i.e. µT of error against a 48 µT field. (The paper bounds the window
    /// by distance only; on the warehouse this bound takes the worst error in turns
    /// from 0.47 to 0.17 m and the ATE from 0.038 to 0.029 m, e_θ 0.80 → 0.86 µT.)
    pub window_rad: f64,
    /// Frames of the window used (evenly subsampled). Default 12.
    pub window_samples: usize,
    /// Frames kept at most in the window (a robot turning in place makes no
    /// distance). Default 150.
    pub max_window_frames: usize,
    /// Outer alternations of calibration and pose. Default 2.
    pub alternations: usize,
    /// Gradient steps per alternation. Default 3.
    pub sgd_iterations: usize,
    /// Learning rate of the preconditioned descent (1 solves a well-conditioned
    /// window in one step). Default 0.5.
    pub learning_rate: f64,
    /// L2 weight λ on C − I, relative to the window's data. Default 1e-3.
    pub l2: f64,
    /// Gauss-Newton iterations per alternation. Default 2.
    pub gn_iterations: usize,
    /// Reading residual σ for the pose cost (noise plus map error), µT. Default 0.5.
    pub residual_sigma_ut: f64,
    /// Prior σ on the odometry prediction per frame, m and rad. Defaults 0.01, 0.003.
    pub prior_xy_m: f64,
    pub prior_yaw_rad: f64,
    /// Information of the RLS prior θ = (I, 0), per parameter. Default 1.
    pub rls_prior: f64,
    /// Huber threshold on the normalised residual. Default 2.
    pub huber_k: f64,
    /// RLS forgetting factor per frame. Default 0.9998: a memory of about 5000
    /// frames (50 s, 50 m). The paper keeps every frame (λ = 1) since θ is constant,
    /// but the first metres are estimated with an uncalibrated array and their
    /// biased contributions would then stay for ever; on the warehouse forgetting
    /// them halves e_θ (10-minute run, random distortions: 1.69 → 0.93 µT).
    pub rls_forgetting: f64,
    /// A floor direction whose RMS field gradient over the window is below this is
    /// degenerate, µT/m. Default 1.0. Its readings are left out of the pose update
    /// (odometry carries the pose along it), and the RLS does not forget in such
    /// frames, so directions of θ a flat stretch does not excite keep what was
    /// learnt before it. 0 turns the handling off.
    pub degenerate_gradient_ut_per_m: f64,
}

impl RoslacConfig {
    /// Settings from a TOML file with any of the fields (the rest keep their
    /// defaults; an unknown key is an error naming the file and line).
    pub fn from_file(path: &std::path::Path) -> crate::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| crate::Error::Io {
            path: path.into(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| {
            let line = e
                .span()
                .map(|s| format!(":{}", magsim_msgs::error::line_of(&text, s.start)))
                .unwrap_or_default();
            crate::Error::Invalid {
                what: format!("{}{line}: {}", path.display(), e.message()),
            }
        })
    }
}

impl Default for RoslacConfig {
    fn default() -> Self {
        Self {
            window_m: 0.5,
            window_rad: 0.3,
            window_samples: 12,
            max_window_frames: 150,
            alternations: 2,
            sgd_iterations: 3,
            learning_rate: 0.5,
            l2: 1e-3,
            gn_iterations: 2,
            residual_sigma_ut: 0.5,
            prior_xy_m: 0.01,
            prior_yaw_rad: 0.003,
            rls_prior: 1.0,
            huber_k: 2.0,
            rls_forgetting: 0.9998,
            degenerate_gradient_ut_per_m: DEGENERATE_GRADIENT_UT_PER_M,
        }
    }
}

/// Gradient of ½ Σ ‖C B_raw + b − g‖² / n with respect to C and b (Eq. 17 without
/// the regularisation).
pub fn calibration_gradient(
    theta: &Calibration,
    raw_ut: &[Vector3<f64>],
    targets_ut: &[Vector3<f64>],
) -> (Matrix3<f64>, Vector3<f64>) {
    let n = raw_ut.len().max(1) as f64;
    let (mut grad_c, mut grad_b) = (Matrix3::zeros(), Vector3::zeros());
    for (b, g) in raw_ut.iter().zip(targets_ut) {
        let r = theta.apply(b) - g;
        grad_c += r * b.transpose();
        grad_b += r;
    }
    (grad_c / n, grad_b / n)
}

/// A past frame kept for the sequence.
#[derive(Clone)]
struct Past {
    odom: Planar,
    readings: Vec<Option<Vector3<f64>>>,
    travelled_m: f64,
}

/// One window sample for one sensor: sensor pose in the current base frame and the
/// raw reading.
#[derive(Clone, Copy)]
struct Sample {
    /// Rotation of the sensor in the current `base_link` (before the yaw of x).
    r_in_base: Matrix3<f64>,
    /// Position of the sensor in the current `base_link`.
    p_in_base: Vector3<f64>,
    raw_ut: Vector3<f64>,
}

/// The RoSLAC localizer.
pub struct Roslac {
    config: RoslacConfig,
    map: GridMap,
    /// Extrinsics: rotation and position of each sensor in `base_link`.
    extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)>,
    z0: f64,
    pose: Planar,
    last_odom: Option<Planar>,
    travelled_m: f64,
    history: std::collections::VecDeque<Past>,
    /// RLS information matrix and vector per sensor.
    rls_a: Vec<M12>,
    rls_c: Vec<magsim_msgs::calibration::V12>,
    rls: Vec<Calibration>,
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
        let prior = config.rls_prior;
        let theta0 = Calibration::identity().vector();
        Self {
            map,
            extrinsics,
            z0,
            pose: start,
            last_odom: None,
            travelled_m: 0.0,
            history: Default::default(),
            rls_a: vec![M12::identity() * prior; n],
            rls_c: vec![theta0 * prior; n],
            rls: vec![Calibration::identity(); n],
            config,
        }
    }

    /// Gather the window: frames within `window_m` of odometry, subsampled.
    fn window(&self, odom: &Planar) -> Vec<Vec<Sample>> {
        let n = self.extrinsics.len();
        let mut per_sensor = vec![Vec::new(); n];
        let frames: Vec<&Past> = self
            .history
            .iter()
            .rev()
            .take_while(|p| {
                self.travelled_m - p.travelled_m <= self.config.window_m
                    && crate::localizer::wrap(odom.yaw - p.odom.yaw).abs() <= self.config.window_rad
            })
            .collect();
        let k = self.config.window_samples.max(1);
        let step = (frames.len() as f64 / k as f64).max(1.0);
        let mut f = 0.0;
        while (f as usize) < frames.len() {
            let past = frames[f as usize];
            let rel = odom.between(&past.odom); // past frame in the current base frame
            let (r_rel, t_rel) = (rot_z(rel.yaw), Vector3::new(rel.x, rel.y, 0.0));
            for (i, (r_m, p_m)) in self.extrinsics.iter().enumerate() {
                if let Some(raw) = past.readings[i] {
                    per_sensor[i].push(Sample {
                        r_in_base: r_rel * r_m,
                        p_in_base: t_rel + r_rel * p_m,
                        raw_ut: raw,
                    });
                }
            }
            f += step;
        }
        per_sensor
    }

    /// Predicted field in the sensor frame for a window sample at pose `x`, its
    /// Jacobian with respect to (x, y, yaw), and the map's σ there (µT).
    fn predict(&self, x: &Planar, s: &Sample) -> SensorPrediction {
        predict(&self.map, x, self.z0, &(s.r_in_base, s.p_in_base))
    }

    /// Eq. 15–17: preconditioned mini-batch descent of one sensor's θ on the window.
    fn descend(&self, theta: &mut Calibration, samples: &[Sample], pose: &Planar) {
        if samples.is_empty() {
            return;
        }
        let targets: Vec<Vector3<f64>> = samples
            .iter()
            .map(|s| self.predict(pose, s).field_ut)
            .collect();
        let n = samples.len() as f64;
        let b2 = samples.iter().map(|s| s.raw_ut.norm_squared()).sum::<f64>() / n / 3.0;
        let raw: Vec<Vector3<f64>> = samples.iter().map(|s| s.raw_ut).collect();
        for _ in 0..self.config.sgd_iterations {
            let (mut grad_c, grad_b) = calibration_gradient(theta, &raw, &targets);
            grad_c += (theta.c - Matrix3::identity()) * (self.config.l2 * b2);
            theta.c -= grad_c * (self.config.learning_rate / (b2 * 3.0).max(1e-9));
            theta.b_ut -= grad_b * self.config.learning_rate;
        }
    }

    /// Eq. 18–21: Gauss-Newton of the pose with the odometry prior, updating only
    /// the floor directions the window's field can see (see [`Degeneracy`]).
    fn gauss_newton(
        &self,
        pose: Planar,
        prediction: &Planar,
        window: &[Vec<Sample>],
        calib: &[Calibration],
    ) -> (Planar, f64, Degeneracy) {
        let mut x = pose;
        let s2 = self.config.residual_sigma_ut.powi(2);
        let prior = SVector::<f64, 3>::new(
            self.config.prior_xy_m.powi(-2),
            self.config.prior_xy_m.powi(-2),
            self.config.prior_yaw_rad.powi(-2),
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
            degeneracy = Degeneracy::of(
                &info,
                self.config.degenerate_gradient_ut_per_m,
                self.config.residual_sigma_ut,
            );
            let mut keep = Matrix3::identity();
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

    /// Eq. 22–25: add the current frame to each sensor's least squares at the
    /// optimized pose.
    fn post_filter(&mut self, readings: &[Option<Vector3<f64>>], degenerate: bool) {
        let pose = self.pose;
        for (i, (reading, &(r_m, p_m))) in readings.iter().zip(&self.extrinsics).enumerate() {
            let Some(raw) = *reading else { continue };
            let s = Sample {
                r_in_base: r_m,
                p_in_base: p_m,
                raw_ut: raw,
            };
            let SensorPrediction {
                field_ut: g,
                map_sigma_ut: map_sigma,
                ..
            } = self.predict(&pose, &s);
            // Samples where the map is unsure teach the calibration little.
            let s2 = self.config.residual_sigma_ut.powi(2);
            let weight = s2 / (s2 + map_sigma * map_sigma);
            let hm = regressor(&raw); // Eq. 7
                                      // In a flat stretch the readings excite only some directions of θ;
                                      // forgetting there would let the others decay to the prior.
            let f = if degenerate {
                1.0
            } else {
                self.config.rls_forgetting
            };
            self.rls_a[i] = self.rls_a[i] * f + hm.transpose() * hm * weight;
            self.rls_c[i] = self.rls_c[i] * f + hm.transpose() * g * weight;
            if let Some(theta) = self.rls_a[i].cholesky().map(|c| c.solve(&self.rls_c[i])) {
                self.rls[i] = Calibration::from_vector(&theta);
            }
        }
    }
}

impl Localizer for Roslac {
    fn name(&self) -> &'static str {
        "roslac"
    }

    fn step(&mut self, odom: Planar, readings_ut: &[Option<Vector3<f64>>]) -> Estimate {
        // 1. Predict with the odometry increment.
        let increment = self.last_odom.map(|o| o.between(&odom)).unwrap_or_default();
        self.travelled_m += (increment.x.powi(2) + increment.y.powi(2)).sqrt();
        self.last_odom = Some(odom);
        let prediction = self.pose.compose(&increment);
        self.history.push_back(Past {
            odom,
            readings: readings_ut.to_vec(),
            travelled_m: self.travelled_m,
        });
        while self.history.len() > self.config.max_window_frames {
            self.history.pop_front();
        }
        // 2. Sequence accumulation (Eq. 12–14).
        let window = self.window(&odom);
        // 3. Alternating optimization.
        let mut pose = prediction;
        let mut residual = 0.0;
        let mut degeneracy = Degeneracy::default();
        let mut calib: Vec<Calibration> = self.rls.clone();
        for _ in 0..self.config.alternations {
            // a. calibration by gradient descent (Eq. 15–17), warm-started from the RLS θ
            for (theta, samples) in calib.iter_mut().zip(&window) {
                self.descend(theta, samples, &pose);
            }
            // b. pose by Gauss-Newton (Eq. 18–21)
            let (x, r, d) = self.gauss_newton(pose, &prediction, &window, &calib);
            pose = x;
            residual = r;
            degeneracy = d;
        }
        self.pose = pose;
        // 4. RLS post-filter (Eq. 22–25).
        self.post_filter(readings_ut, degeneracy.degenerate());
        Estimate {
            pose: self.pose,
            calibration: self.rls.clone(),
            residual_ut: residual,
            degeneracy: Some(degeneracy),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_gradient_matches_finite_differences() {
        let raw = [
            Vector3::new(20.0, -3.0, -40.0),
            Vector3::new(15.0, 6.0, -46.0),
            Vector3::new(25.0, 1.0, -38.0),
        ];
        let targets = [
            Vector3::new(22.0, -1.0, -41.0),
            Vector3::new(16.0, 8.0, -47.0),
            Vector3::new(27.0, 2.0, -40.0),
        ];
        let theta = Calibration {
            c: Matrix3::new(1.05, 0.02, 0.0, -0.01, 0.97, 0.03, 0.0, 0.01, 1.02),
            b_ut: Vector3::new(1.0, -2.0, 0.5),
        };
        let cost = |t: &Calibration| {
            raw.iter()
                .zip(&targets)
                .map(|(b, g)| (t.apply(b) - g).norm_squared())
                .sum::<f64>()
                / 2.0
                / 3.0
        };
        let (gc, gb) = calibration_gradient(&theta, &raw, &targets);
        let grad: Vec<f64> = (0..9)
            .map(|k| gc[(k / 3, k % 3)])
            .chain(gb.iter().copied())
            .collect();
        for k in 0..12 {
            let mut tp = theta.theta();
            let mut tm = theta.theta();
            tp[k] += 1e-6;
            tm[k] -= 1e-6;
            let fd =
                (cost(&Calibration::from_theta(&tp)) - cost(&Calibration::from_theta(&tm))) / 2e-6;
            assert!(
                (grad[k] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "θ{k}: {} vs {fd}",
                grad[k]
            );
        }
    }

    #[test]
    fn degenerate_directions_are_left_to_odometry() {
        // B varies fast along x (5 µT/m) and slowly along y (0.3 µT/m); the
        // readings carry a 0.5 µT bias in y that no pose explains.
        let map = GridMap::sample([0.0, 0.0], 0.1, 80, 80, vec![0.1, 0.2, 0.3], "ramp", |p| {
            [5.0 * p[0], 0.3 * p[1], -44.0]
        });
        let extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)> = (0..4)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_2;
                (
                    Matrix3::identity(),
                    Vector3::new(0.2 * a.cos(), 0.2 * a.sin(), 0.08),
                )
            })
            .collect();
        let truth = Planar::new(4.0, 4.0, 0.0);
        let prediction = Planar::new(4.03, 4.03, 0.0);
        let solve = |threshold: f64| {
            let config = RoslacConfig {
                degenerate_gradient_ut_per_m: threshold,
                ..Default::default()
            };
            let roslac = Roslac::new(config, map.clone(), extrinsics.clone(), prediction, 0.12);
            let window: Vec<Vec<Sample>> = extrinsics
                .iter()
                .map(|(r, p)| {
                    let mut s = Sample {
                        r_in_base: *r,
                        p_in_base: *p,
                        raw_ut: Vector3::zeros(),
                    };
                    s.raw_ut = roslac.predict(&truth, &s).field_ut + Vector3::new(0.0, 0.5, 0.0);
                    vec![s; 12]
                })
                .collect();
            let calib = vec![Calibration::identity(); extrinsics.len()];
            roslac.gauss_newton(prediction, &prediction, &window, &calib)
        };
        let (with, _, d) = solve(1.0);
        assert!(d.degenerate() && d.suppressed == 1, "{d:?}");
        // y is exactly odometry's; x is pulled from the prediction towards the
        // truth (against the odometry prior).
        assert!((with.y - prediction.y).abs() < 1e-12, "y {}", with.y);
        assert!(
            (with.x - truth.x).abs() < (prediction.x - truth.x).abs() - 0.005,
            "x {}",
            with.x
        );
        let (without, _, d) = solve(0.0);
        assert!(!d.degenerate());
        // Without the handling the bias drags y along the weak gradient: by over a
        // millimetre in one frame against the 1 cm odometry prior, i.e. a drift of
        // more than 0.1 m/s at 100 Hz, since each frame's prior is the last
        // estimate moved by odometry.
        assert!((without.y - prediction.y).abs() > 0.001, "y {}", without.y);
    }
}
