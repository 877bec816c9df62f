//! Particle filters (paper V-B baselines): PF, pure localization with a fixed
//! calibration, and RBPF (Siebler et al. 2023), particles over the pose with, per
//! particle and sensor, a Kalman filter over the twelve calibration parameters.
//!
//! - Motion: the odometry increment in the body frame plus Gaussian noise of
//!   `motion_xy` m and `motion_yaw` rad per metre driven and per radian turned, and a
//!   small floor per step.
//! - Measurement: every sensor's calibrated reading against the map at the
//!   particle's sensor pose, σ² = `reading_sigma_ut`² + the map's σ². Successive
//!   100 Hz frames see nearly the same field, so updates happen only once the robot
//!   has moved `update_m` or turned `update_rad` since the last.
//! - Systematic resampling when the effective sample size falls below n/2.
//! - RBPF: the regressor H(B_raw) depends only on the raw reading, so with a
//!   constant noise every particle's Kalman covariance and gain evolve identically;
//!   one covariance per sensor is kept and only the means are per particle.

use nalgebra::{Matrix3, SMatrix, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use crate::localizer::{
    regressor, rot_z, wrap, Calibration, Estimate, Localizer, Planar, M12, V12,
};
use crate::map::GridMap;

/// Particle filter settings.
#[derive(Clone, Debug)]
pub struct PfConfig {
    /// Particles. Default 3000.
    pub particles: usize,
    /// Motion noise per metre driven (m) and per radian turned (rad). Defaults 0.05, 0.05.
    pub motion_xy: f64,
    pub motion_yaw: f64,
    /// Motion noise floor per update, m and rad. Defaults 0.005, 0.002.
    pub floor_xy: f64,
    pub floor_yaw: f64,
    /// Reading σ in the likelihood (noise plus unmodelled error), µT. Default 1.0.
    pub reading_sigma_ut: f64,
    /// Update after this much motion, m and rad. Defaults 0.05, 0.03.
    pub update_m: f64,
    pub update_rad: f64,
    /// Initial spread around the start pose, m and rad. Defaults 0.1, 0.03.
    pub init_xy: f64,
    pub init_yaw: f64,
    /// RBPF only: prior σ of C's entries and of b (µT). Defaults 0.15, 30.
    pub prior_c: f64,
    pub prior_b_ut: f64,
    /// Seed of the filter's own randomness.
    pub seed: u64,
}

impl Default for PfConfig {
    fn default() -> Self {
        Self {
            particles: 3000,
            motion_xy: 0.05,
            motion_yaw: 0.05,
            floor_xy: 0.005,
            floor_yaw: 0.002,
            reading_sigma_ut: 1.0,
            update_m: 0.05,
            update_rad: 0.03,
            init_xy: 0.1,
            init_yaw: 0.03,
            prior_c: 0.15,
            prior_b_ut: 30.0,
            seed: 0,
        }
    }
}

/// PF (`rbpf = false`) or RBPF (`rbpf = true`).
pub struct ParticleFilter {
    config: PfConfig,
    map: GridMap,
    extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)>,
    z0: f64,
    poses: Vec<Planar>,
    log_weights: Vec<f64>,
    /// PF: the fixed calibration; RBPF: unused.
    calibration: Vec<Calibration>,
    /// RBPF: per particle, per sensor θ means; shared covariances per sensor.
    means: Vec<Vec<V12>>,
    covariances: Vec<M12>,
    rbpf: bool,
    last_odom: Option<Planar>,
    since_update: (f64, f64, Planar),
    rng: rand_chacha::ChaCha8Rng,
    estimate: Planar,
    /// The calibration estimate, recomputed only when the particles change.
    calibration_estimate: Vec<Calibration>,
}

impl ParticleFilter {
    pub fn new(
        config: PfConfig,
        map: GridMap,
        extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)>,
        start: Planar,
        z0: f64,
        rbpf: bool,
    ) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
        let (nxy, nyaw) = (
            Normal::new(0.0, config.init_xy).expect("σ > 0"),
            Normal::new(0.0, config.init_yaw).expect("σ > 0"),
        );
        let poses: Vec<Planar> = (0..config.particles)
            .map(|_| {
                Planar::new(
                    start.x + nxy.sample(&mut rng),
                    start.y + nxy.sample(&mut rng),
                    wrap(start.yaw + nyaw.sample(&mut rng)),
                )
            })
            .collect();
        let n = extrinsics.len();
        let theta0 = Calibration::identity().vector();
        let mut p0 = M12::zeros();
        for k in 0..12 {
            p0[(k, k)] = if k < 9 {
                config.prior_c.powi(2)
            } else {
                config.prior_b_ut.powi(2)
            };
        }
        Self {
            map,
            extrinsics,
            z0,
            log_weights: vec![0.0; config.particles],
            calibration: vec![Calibration::identity(); n],
            means: if rbpf {
                vec![vec![theta0; n]; config.particles]
            } else {
                Vec::new()
            },
            covariances: vec![p0; n],
            rbpf,
            last_odom: None,
            since_update: (0.0, 0.0, Planar::default()),
            rng,
            estimate: start,
            calibration_estimate: vec![Calibration::identity(); n],
            poses,
            config,
        }
    }

    /// A fixed calibration for PF (identity unless set, e.g. from a pre-calibration).
    pub fn with_calibration(mut self, calibration: Vec<Calibration>) -> Self {
        self.calibration_estimate = calibration.clone();
        self.calibration = calibration;
        self
    }

    fn predict(&mut self, increment: &Planar) {
        let dist = (increment.x.powi(2) + increment.y.powi(2)).sqrt();
        let sxy = self.config.floor_xy + self.config.motion_xy * dist;
        let syaw =
            self.config.floor_yaw + self.config.motion_yaw * increment.yaw.abs() + 0.01 * dist;
        let (nxy, nyaw) = (
            Normal::new(0.0, sxy).expect("σ > 0"),
            Normal::new(0.0, syaw).expect("σ > 0"),
        );
        for p in &mut self.poses {
            let noisy = Planar::new(
                increment.x + nxy.sample(&mut self.rng),
                increment.y + nxy.sample(&mut self.rng),
                increment.yaw + nyaw.sample(&mut self.rng),
            );
            *p = p.compose(&noisy);
        }
    }

    /// Field predicted in sensor i's frame at a particle pose, with the map's σ.
    fn expected(&self, pose: &Planar, i: usize) -> (Vector3<f64>, f64) {
        let (r_m, p_m) = &self.extrinsics[i];
        let r = rot_z(pose.yaw);
        let p = Vector3::new(pose.x, pose.y, self.z0) + r * p_m;
        let s = self.map.sample_at([p.x, p.y, p.z]);
        ((r * r_m).transpose() * s.b_ut, s.sigma_ut)
    }

    fn update(&mut self, readings: &[Option<Vector3<f64>>]) {
        let s2 = self.config.reading_sigma_ut.powi(2);
        if self.rbpf {
            // Shared gain per sensor (H depends only on the raw reading).
            let gains: Vec<Option<(SMatrix<f64, 3, 12>, SMatrix<f64, 12, 3>, Matrix3<f64>)>> = (0
                ..self.extrinsics.len())
                .map(|i| {
                    let raw = readings[i]?;
                    let h = regressor(&raw);
                    let s = h * self.covariances[i] * h.transpose() + Matrix3::identity() * s2;
                    let s_inv = s.try_inverse()?;
                    Some((h, self.covariances[i] * h.transpose() * s_inv, s_inv))
                })
                .collect();
            let this = &*self;
            let updates: Vec<(f64, Vec<V12>)> = (0..this.poses.len())
                .into_par_iter()
                .with_min_len(64)
                .map(|k| {
                    let mut log_l = 0.0;
                    let mut means = this.means[k].clone();
                    for (i, g) in gains.iter().enumerate() {
                        let Some((h, gain, s_inv)) = g else { continue };
                        let (expected, _) = this.expected(&this.poses[k], i);
                        // Innovation of the linear model: expected map value vs H θ.
                        let nu = expected - h * means[i];
                        log_l -= 0.5 * (nu.transpose() * s_inv * nu)[(0, 0)];
                        means[i] += gain * nu;
                    }
                    (log_l, means)
                })
                .collect();
            for (k, (log_l, means)) in updates.into_iter().enumerate() {
                self.log_weights[k] += log_l;
                self.means[k] = means;
            }
            for (i, g) in gains.iter().enumerate() {
                if let Some((h, gain, _)) = g {
                    self.covariances[i] = (M12::identity() - gain * h) * self.covariances[i];
                }
            }
        } else {
            let this = &*self;
            let log_ls: Vec<f64> = this
                .poses
                .par_iter()
                .with_min_len(64)
                .map(|pose| {
                    let mut log_l = 0.0;
                    for (i, raw) in readings.iter().enumerate() {
                        let Some(raw) = raw else { continue };
                        let (expected, map_sigma) = this.expected(pose, i);
                        let r = this.calibration[i].apply(raw) - expected;
                        log_l -= 0.5 * r.norm_squared() / (s2 + map_sigma * map_sigma);
                    }
                    log_l
                })
                .collect();
            for (w, l) in self.log_weights.iter_mut().zip(log_ls) {
                *w += l;
            }
        }
        let max = self
            .log_weights
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        for w in &mut self.log_weights {
            *w -= max;
        }
        let weights: Vec<f64> = self.log_weights.iter().map(|w| w.exp()).collect();
        let total: f64 = weights.iter().sum();
        let ess = total * total / weights.iter().map(|w| w * w).sum::<f64>();
        if ess < self.poses.len() as f64 / 2.0 {
            self.resample(&weights, total);
        }
    }

    /// Systematic resampling.
    fn resample(&mut self, weights: &[f64], total: f64) {
        let n = self.poses.len();
        let step = total / n as f64;
        let mut u = self.rng.random_range(0.0..step);
        let (mut i, mut acc) = (0, weights[0]);
        let mut picks = Vec::with_capacity(n);
        for _ in 0..n {
            while acc < u && i + 1 < n {
                i += 1;
                acc += weights[i];
            }
            picks.push(i);
            u += step;
        }
        self.poses = picks.iter().map(|&k| self.poses[k]).collect();
        if self.rbpf {
            self.means = picks.iter().map(|&k| self.means[k].clone()).collect();
        }
        self.log_weights = vec![0.0; n];
    }

    fn mean_pose(&self) -> Planar {
        let max = self
            .log_weights
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let (mut x, mut y, mut s, mut c, mut total) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (p, lw) in self.poses.iter().zip(&self.log_weights) {
            let w = (lw - max).exp();
            x += w * p.x;
            y += w * p.y;
            s += w * p.yaw.sin();
            c += w * p.yaw.cos();
            total += w;
        }
        Planar::new(x / total, y / total, s.atan2(c))
    }

    fn mean_calibration(&self) -> Vec<Calibration> {
        if !self.rbpf {
            return self.calibration.clone();
        }
        let max = self
            .log_weights
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let ws: Vec<f64> = self.log_weights.iter().map(|lw| (lw - max).exp()).collect();
        let total: f64 = ws.iter().sum();
        (0..self.extrinsics.len())
            .map(|i| {
                let mean = self
                    .means
                    .iter()
                    .zip(&ws)
                    .fold(V12::zeros(), |acc, (m, w)| acc + m[i] * *w)
                    / total;
                Calibration::from_theta(&std::array::from_fn(|k| mean[k]))
            })
            .collect()
    }
}

impl Localizer for ParticleFilter {
    fn name(&self) -> &'static str {
        if self.rbpf {
            "rbpf"
        } else {
            "pf"
        }
    }

    fn step(&mut self, odom: Planar, readings_ut: &[Option<Vector3<f64>>]) -> Estimate {
        let increment = self.last_odom.map(|o| o.between(&odom)).unwrap_or_default();
        self.last_odom = Some(odom);
        // Accumulate the motion since the last update; predict and update together.
        let (d, a, acc) = self.since_update;
        let acc = acc.compose(&increment);
        let (d, a) = (
            d + (increment.x.powi(2) + increment.y.powi(2)).sqrt(),
            a + increment.yaw.abs(),
        );
        if d >= self.config.update_m || a >= self.config.update_rad {
            self.predict(&acc);
            self.update(readings_ut);
            self.since_update = (0.0, 0.0, Planar::default());
            self.estimate = self.mean_pose();
            self.calibration_estimate = self.mean_calibration();
        } else {
            self.since_update = (d, a, acc);
            // Between updates the estimate follows odometry.
            self.estimate = self.estimate.compose(&increment);
        }
        Estimate {
            pose: self.estimate,
            calibration: self.calibration_estimate.clone(),
            residual_ut: 0.0,
            degeneracy: None,
        }
    }
}
