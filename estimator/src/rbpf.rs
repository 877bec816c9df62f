//! RBPF (paper V-B baseline, Siebler et al. 2023): particles over the pose (see
//! [`crate::particles`]) with, per particle and sensor, a Kalman filter over the
//! twelve calibration parameters θ.
//!
//! The measurement is linear in θ: the map's field at the particle's sensor pose
//! equals H(B_raw) θ plus noise. H depends only on the raw reading, so with a
//! constant noise every particle's covariance and gain evolve identically: one
//! covariance per sensor is kept and only the means are per particle. (A sensor
//! off the map at the estimate is left out of the frame for every particle and for
//! the covariance: the map has no field there. The array's mean rotation about
//! base z, which reads as a heading error, is bounded as RoSLAC bounds it.)
//!
//! The θ reported is the particles' mean with the readings' noise (read online
//! from each sensor's last readings) taken out of the Kalman filters' least
//! squares ([`Rbpf::mean_calibration`], [`crate::reading_noise`]).
//!
//! The noise of a reading is the reading σ and the map's σ at the estimate, one
//! value per sensor for the whole set (so the likelihood's normaliser is common and
//! does not draw particles to where the map is sure). The set updates after 5 cm of
//! its farthest sensor's travel, a turn counting as travel of the sensors, at most
//! [`TURN_UPDATE_RAD`] apart in a turn: readings closer than that repeat the same
//! errors (the map's at almost the same place, and the robot's own field, which
//! follows the motor currents and peaks in a skid steer's turns). README, "RBPF and
//! the map's σ" and "RBPF's updates in turns", has what each changed.
//!
//! A reading's likelihood is a mixture of that Gaussian and an outlier density
//! ([`RbpfConfig::outlier_chi2`]): a sensor that no particle explains (the robot's
//! own field in a turn, a pallet or a forklift the map lacks) weighs each particle
//! by at most a bounded amount, instead of drawing the set to wherever a wrong
//! pose happens to fit it. Each update's innovations also give the set's
//! consistency and its state (`tracking`, `degraded`, `lost`; [`health`]),
//! reported per frame; with `[health] relocalize` a lost set redraws half its
//! particles around the estimate.

use magsim_msgs::calibration::{regressor, Calibration, M12, V12};
use nalgebra::{Matrix3, SMatrix, Vector3};
use rayon::prelude::*;

pub mod health;

pub use health::RbpfHealthConfig;
use health::{Redraw, Watch};

use crate::localizer::{Estimate, Health, Localizer, Planar};
use crate::map::GridMap;
use crate::particles::{ParticleConfig, ParticleSet};
use crate::reading_noise::{solve_compensated, NoiseTracker};
use crate::sensor_model::{field_only, Mounting};

/// The most turning between RBPF's updates, rad, for sensors near the turning axis
/// (a turn of 0.3 rad moves a sensor 0.17 m out by 5 cm, one straight update's
/// travel; the Scout Mini's farthest, 0.33 m out, triggers at 0.15 rad).
pub const TURN_UPDATE_RAD: f64 = 0.3;

/// RBPF settings: the particle set's and the calibration prior;
/// `magsim estimate --rbpf-config FILE` reads any of them from TOML (the particle
/// set's in a `[particles]` table).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RbpfConfig {
    pub particles: ParticleConfig,
    /// Prior σ of C's entries, dimensionless. Default 0.15: soft-iron scale and
    /// cross-axis errors of real mounted sensors stay within ±15 %.
    pub prior_c: f64,
    /// Prior σ of b, µT. Default 30: hard-iron offsets of sensors on a robot chassis
    /// are tens of µT.
    pub prior_b_ut: f64,
    /// How far each particle's mean base-z rotation of the array may leave the
    /// mounting, rad (`None`: free): RoSLAC's heading gauge
    /// ([`crate::roslac::HeadingGauge`]), held the same way in the Kalman
    /// filters' covariance, after each update. Default 1°, RoSLAC's. Measured:
    /// the suite's arctic plant 0.41–0.54 m → 0.39–0.43 m (its one run beyond
    /// 1 m for 8.7 s gone), warehouse seeds 21, 22, 27 0.0212 / 0.0239 / 0.0226 m
    /// → 0.0198 / 0.0221 / 0.0213 m (e_θ 1.41 / 1.44 / 1.13 → 1.40 / 1.29 /
    /// 1.24 µT); held at 0 the plant is 0.34–0.39 m, warehouse seed 27 0.036 m.
    pub heading_gauge_bound_rad: Option<f64>,
    /// Add the map's σ at the estimate to the reading σ. Default true.
    pub map_sigma: bool,
    /// The consistency test and the opt-in redraw when lost ([`RbpfHealthConfig`]).
    pub health: RbpfHealthConfig,
    /// Where a reading's likelihood turns from the Gaussian to the outlier
    /// density: the normalised innovation νᵀ S⁻¹ ν (χ² with three degrees of
    /// freedom for a reading the model explains) at which the two are equal, so
    /// a reading beyond it costs a particle at most e^(−g²/2) (`None`: Gaussian
    /// throughout). Default 16.27, the 99.9 % point of χ²₃: one reading in a
    /// thousand that the model explains is flattened. Measured (README, "RBPF:
    /// outliers and knowing when it is lost"): the realism ablation's
    /// `everything` profile, seed 1, 8.15 → 0.17 m; the `busy-floor` profile
    /// 0.10 → 0.065 m.
    pub outlier_chi2: Option<f64>,
    /// Where the map's strongest floor gradient at the estimate (RMS over the
    /// array) is below this, µT/m, and the set is `tracking` (its readings agree
    /// with the flat map), the readings do not weigh the particles: the set follows odometry,
    /// as RoSLAC leaves a flat direction to it, while θ still learns. Measured
    /// (README, "RBPF: outliers and knowing when it is lost"): the suite's arctic
    /// plant 0.22–0.31 → 0.21–0.25 m. Default RoSLAC's [`crate::roslac::DEGENERATE_GRADIENT_UT_PER_M`];
    /// 0 turns it off.
    pub degenerate_gradient_ut_per_m: f64,
}

impl Default for RbpfConfig {
    fn default() -> Self {
        Self {
            particles: ParticleConfig::default(),
            prior_c: 0.15,
            prior_b_ut: 30.0,
            heading_gauge_bound_rad: Some(1f64.to_radians()),
            map_sigma: true,
            health: RbpfHealthConfig::default(),
            outlier_chi2: Some(crate::particles::OUTLIER_CHI2),
            degenerate_gradient_ut_per_m: crate::roslac::DEGENERATE_GRADIENT_UT_PER_M,
        }
    }
}

impl RbpfConfig {
    /// Settings from a TOML file with any of the fields (the rest keep their
    /// defaults), checked.
    pub fn from_file(path: &std::path::Path) -> crate::Result<Self> {
        crate::settings::from_checked_toml_file(path, Self::check)
    }

    /// The particle set's checks, and priors that are positive numbers.
    pub fn check(&self) -> crate::Result<()> {
        use crate::settings::{require_at_least, require_positive};
        self.particles.check()?;
        require_positive("prior_c", self.prior_c)?;
        require_positive("prior_b_ut", self.prior_b_ut)?;
        if let Some(bound) = self.heading_gauge_bound_rad {
            require_at_least("heading_gauge_bound_rad", bound, 0.0)?;
        }
        if let Some(g2) = self.outlier_chi2 {
            require_positive("outlier_chi2", g2)?;
        }
        require_at_least(
            "degenerate_gradient_ut_per_m",
            self.degenerate_gradient_ut_per_m,
            0.0,
        )?;
        self.health.check()
    }
}

/// One sensor's shared Kalman quantities for a frame: H, the gain, S⁻¹, and the
/// regressor's error this frame adds (per axis, its variance over R).
type Gain = (
    SMatrix<f64, 3, 12>,
    SMatrix<f64, 12, 3>,
    Matrix3<f64>,
    Vector3<f64>,
);

pub struct Rbpf {
    set: ParticleSet,
    map: GridMap,
    extrinsics: Vec<Mounting>,
    z0: f64,
    /// Per particle, per sensor: θ's mean.
    means: Vec<Vec<V12>>,
    /// Per sensor: θ's covariance, shared by every particle.
    covariances: Vec<M12>,
    /// The weighted mean θ, recomputed only when the particles change, with the
    /// regressor's error taken out ([`Rbpf::mean_calibration`]).
    calibration: Vec<Calibration>,
    /// The particles' weighted mean of their own Kalman means: what a redraw
    /// gives the particles it scatters (the error is taken out of what is
    /// reported, not of what the filters hold).
    kalman: Vec<Calibration>,
    /// Per sensor: Σ σ²/R per axis over the updates, σ² the reading's noise and
    /// R the update's noise variance.
    error: Vec<Vector3<f64>>,
    /// Each sensor's reading noise, read from its last readings.
    noise: Vec<NoiseTracker>,
    /// The prior's information per entry of θ (the diagonal of P₀⁻¹).
    prior_information: V12,
    gauge: Option<(crate::roslac::HeadingGauge, f64)>,
    map_sigma: bool,
    watch: Watch,
    outlier_chi2: Option<f64>,
    degenerate_gradient_ut_per_m: f64,
}

impl Rbpf {
    pub fn new(
        config: RbpfConfig,
        map: GridMap,
        extrinsics: Vec<Mounting>,
        start: Planar,
        z0: f64,
    ) -> Self {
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
        let lever_m = extrinsics
            .iter()
            .map(|(_, p)| p.x.hypot(p.y))
            .fold(0.0, f64::max);
        let set_config = ParticleConfig {
            update_rad: config.particles.update_rad.or(Some(TURN_UPDATE_RAD)),
            ..config.particles.clone()
        };
        let particles = set_config.particles;
        let rotations: Vec<Matrix3<f64>> = extrinsics.iter().map(|(r, _)| *r).collect();
        let gauge = config.heading_gauge_bound_rad.map(|bound| {
            let mut g = crate::roslac::HeadingGauge::new(&rotations);
            g.learn_covariance(&vec![p0; n]);
            (g, bound)
        });
        Self {
            set: ParticleSet::new(set_config, start).with_sensor_lever(lever_m),
            map,
            extrinsics,
            z0,
            means: vec![vec![theta0; n]; particles],
            covariances: vec![p0; n],
            calibration: vec![Calibration::identity(); n],
            kalman: vec![Calibration::identity(); n],
            error: vec![Vector3::zeros(); n],
            noise: vec![NoiseTracker::default(); n],
            prior_information: V12::from_fn(|k, _| 1.0 / p0[(k, k)]),
            gauge,
            map_sigma: config.map_sigma,
            watch: Watch::new(config.health),
            outlier_chi2: config.outlier_chi2,
            degenerate_gradient_ut_per_m: config.degenerate_gradient_ut_per_m,
        }
    }

    /// One update after `moved_m` of the farthest sensor's travel.
    fn update(&mut self, readings: &[Option<Vector3<f64>>], moved_m: f64) {
        let s2 = self.set.config.reading_sigma_ut.powi(2);
        let gains: Vec<Option<Gain>> = (0..self.extrinsics.len())
            .map(|i| {
                // Off the map (at the estimate) there is no field to compare with:
                // the reading weighs no particle and teaches no θ, and the shared
                // covariance does not shrink.
                let (_, map_sigma) =
                    field_only(&self.map, &self.set.estimate, self.z0, &self.extrinsics[i]);
                if map_sigma >= crate::map::OFF_MAP_SIGMA_UT {
                    return None;
                }
                let raw = readings[i]?;
                let h = regressor(&raw);
                let s2 = if self.map_sigma {
                    s2 + map_sigma * map_sigma
                } else {
                    s2
                };
                let s = h * self.covariances[i] * h.transpose() + Matrix3::identity() * s2;
                let s_inv = s.try_inverse()?;
                let error = self.noise[i].variance_ut2() / s2;
                Some((h, self.covariances[i] * h.transpose() * s_inv, s_inv, error))
            })
            .collect();
        let used = gains.iter().filter(|g| g.is_some()).count();
        if used == 0 {
            return;
        }
        let this = &*self;
        let updates: Vec<(f64, f64, Vec<V12>)> = (0..this.set.poses.len())
            .into_par_iter()
            .with_min_len(64)
            .map(|k| {
                let (mut log_l, mut nis) = (0.0, 0.0);
                let mut means = this.means[k].clone();
                for (i, g) in gains.iter().enumerate() {
                    let Some((h, gain, s_inv, _)) = g else {
                        continue;
                    };
                    let (expected, _) =
                        field_only(&this.map, &this.set.poses[k], this.z0, &this.extrinsics[i]);
                    // Innovation of the linear model: expected map value vs H θ.
                    let nu = expected - h * means[i];
                    let d2 = (nu.transpose() * s_inv * nu)[(0, 0)];
                    log_l += crate::particles::reading_log_likelihood(d2, this.outlier_chi2);
                    nis += d2;
                    means[i] += gain * nu;
                }
                (log_l, nis, means)
            })
            .collect();
        let mut log_ls = Vec::with_capacity(updates.len());
        let mut nis = Vec::with_capacity(updates.len());
        let mut means = Vec::with_capacity(updates.len());
        for (l, d2, m) in updates {
            log_ls.push(l);
            nis.push(d2);
            means.push(m);
        }
        // The set's prediction of these readings: the particles' weighted mean
        // νᵀ S⁻¹ ν per component, before reweighing.
        let q_update = {
            let (sum, total) = self
                .set
                .relative_weights()
                .iter()
                .zip(&nis)
                .filter(|(w, d2)| **w > 0.0 && d2.is_finite())
                .fold((0.0, 0.0), |(s, t), (w, d2)| (s + w * d2, t + w));
            sum / total / (3 * used) as f64
        };
        let redraw = self.watch.observe(q_update, moved_m);
        // Where the field is flat and the readings agree with it the likelihoods
        // differ by noise and map error alone: weighing by them would walk the
        // set's mean at random. (Readings that disagree with a flat map say the
        // set is elsewhere: then they weigh it, as after a kidnap or a redraw.)
        let flat = self.degenerate_gradient_ut_per_m > 0.0
            && self.watch.state() == crate::roslac::TrackState::Tracking
            && crate::observability::array_pose_information(
                &self.map,
                &self.extrinsics,
                self.z0,
                &self.set.estimate,
            )
            .conditioning()
            .gradients_ut_per_m[1]
                < self.degenerate_gradient_ut_per_m;
        let picks = match flat {
            true => self.set.reweight(&vec![0.0; log_ls.len()]),
            false => self.set.reweight(&log_ls),
        };
        if self.set.collapsed() {
            // The update is dropped whole: θ keeps what it had, as the pose does.
            return;
        }
        self.means = means;
        for (i, g) in gains.iter().enumerate() {
            if let Some((h, gain, _, error)) = g {
                self.covariances[i] = (M12::identity() - gain * h) * self.covariances[i];
                self.error[i] += error;
            }
        }
        if let Some(picks) = picks {
            self.means = picks.iter().map(|&k| self.means[k].clone()).collect();
        }
        if let Some((gauge, bound)) = self.gauge.as_mut() {
            gauge.learn_covariance(&self.covariances);
            let (gauge, bound) = (&*gauge, *bound);
            self.means
                .par_iter_mut()
                .with_min_len(64)
                .for_each(|m| gauge.hold_vectors(m, bound));
        }
        if let Some(redraw) = redraw {
            self.redraw(redraw);
        }
    }

    /// Redraw every `every`-th particle around the estimate, with θ from before
    /// the drift ([`Watch::snapshot`]; the set's mean θ before any).
    fn redraw(&mut self, r: Redraw) {
        let theta = match self.watch.snapshot() {
            Some(t) => t.clone(),
            None => self.kalman.iter().map(Calibration::vector).collect(),
        };
        let centre = self.set.estimate;
        for k in self.set.scatter(r.every, centre, r.sigma_m, r.sigma_rad) {
            self.means[k].clone_from(&theta);
        }
    }

    /// The weighted mean θ per sensor, over the particles that carry weight (a
    /// particle whose likelihood was not a number has none, and its θ may be NaN),
    /// with the readings' noise taken out ([`crate::reading_noise`]; p-cal and
    /// RoSLAC regress the reading on the map instead, which measured worse
    /// here: README "θ by regressing the reading on the map"). The Kalman
    /// filter is least squares in recursive form, with the same bias: its mean
    /// is P (P₀⁻¹ θ₀ + Σ Hᵀ z / R), so the normal equations P⁻¹ θ = P⁻¹ mean
    /// are solved again with the error out (the solve is affine in the
    /// right-hand side, so doing it on the mean is doing it on every particle
    /// and averaging). The particles keep their own Kalman means for their
    /// likelihoods.
    fn mean_calibration(&self, mean: &[Calibration]) -> Vec<Calibration> {
        let theta0 = Calibration::identity().vector();
        let mut thetas: Vec<V12> = mean
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let m = m.vector();
                let Some(a) = self.covariances[i].cholesky().map(|c| c.inverse()) else {
                    return m;
                };
                solve_compensated(
                    &a,
                    &(a * m),
                    &self.prior_information,
                    &theta0,
                    &self.error[i],
                )
                .map_or(m, |t| t.vector())
            })
            .collect();
        if let Some((gauge, bound)) = &self.gauge {
            gauge.hold_vectors(&mut thetas, *bound);
        }
        thetas.iter().map(Calibration::from_vector).collect()
    }

    /// The set's spread ([`ParticleSet::spread`]), for RoSLAC's search, which
    /// runs an RBPF while RoSLAC's θ is still its prior ([`crate::roslac`]).
    pub fn spread(&self) -> (f64, f64) {
        self.set.spread()
    }

    /// The set's pose estimate.
    pub fn pose(&self) -> Planar {
        self.set.estimate
    }

    /// The particles in the set.
    pub fn particles(&self) -> usize {
        self.set.poses.len()
    }

    /// Take the frame's odometry without weighing (a search's first frame).
    pub fn follow(&mut self, odom: Planar) {
        self.set.advance(odom);
    }

    /// The particles' weighted mean of their Kalman means.
    fn kalman_mean(&self) -> Vec<Calibration> {
        let ws = self.set.relative_weights();
        (0..self.extrinsics.len())
            .map(|i| {
                let (sum, total) = self
                    .means
                    .iter()
                    .zip(&ws)
                    .filter(|(m, w)| **w > 0.0 && m[i].iter().all(|v| v.is_finite()))
                    .fold((V12::zeros(), 0.0), |(acc, t), (m, w)| {
                        (acc + m[i] * *w, t + w)
                    });
                match total > 0.0 {
                    true => Calibration::from_vector(&(sum / total)),
                    false => self.kalman[i],
                }
            })
            .collect()
    }
}

impl Localizer for Rbpf {
    fn name(&self) -> &'static str {
        "rbpf"
    }

    fn warnings(&self) -> Vec<String> {
        self.set.warnings()
    }

    fn step(&mut self, odom: Planar, readings_ut: &[Option<Vector3<f64>>]) -> Estimate {
        for (noise, reading) in self.noise.iter_mut().zip(readings_ut) {
            noise.add(*reading);
        }
        if let Some(increment) = self.set.advance(odom) {
            let moved_m = self.set.sensor_travel_m(&increment);
            self.set.predict(&increment);
            self.update(readings_ut, moved_m);
            self.set.finish_update(&increment);
            self.kalman = self.kalman_mean();
            self.calibration = self.mean_calibration(&self.kalman);
            if self.watch.state() == crate::roslac::TrackState::Tracking {
                let calibration = &self.kalman;
                self.watch.tracked(moved_m, || {
                    calibration.iter().map(Calibration::vector).collect()
                });
            }
        }
        Estimate {
            pose: self.set.estimate,
            calibration: self.calibration.clone(),
            residual_ut: 0.0,
            degeneracy: None,
            health: Some(Health {
                state: self.watch.state(),
                consistency: self.watch.q,
                sigma_r_ut: self.set.config.reading_sigma_ut,
            }),
        }
    }
}

#[cfg(test)]
mod tests;
