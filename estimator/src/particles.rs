//! What PF and RBPF share (paper V-B baselines): a weighted set of planar poses,
//! its odometry motion model, its update schedule, systematic resampling, and the
//! weighted mean.
//!
//! - Motion: the odometry increment in the body frame plus Gaussian noise of
//!   `motion_xy` m and `motion_yaw` rad per metre driven and per radian turned, and a
//!   small floor per update.
//! - Successive 100 Hz frames see nearly the same field, so the filters update only
//!   once the robot has moved `update_m` or turned `update_rad` since the last; in
//!   between, the estimate follows odometry. A set given its sensors' lever arm
//!   ([`ParticleSet::with_sensor_lever`], RBPF's) counts a turn as travel: it
//!   updates once its farthest sensor may have moved `update_m`.
//! - Systematic resampling when the effective sample size falls below n/2.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use crate::localizer::{wrap, Planar};

/// Settings of the particle set, shared by PF and RBPF (and RoSLAC's search);
/// `magsim estimate --pf-config FILE` reads any of them from TOML.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParticleConfig {
    /// Particles. Default 3000 (the paper's n).
    pub particles: usize,
    /// Motion noise per metre driven (m) and per radian turned (rad). Defaults 0.05,
    /// 0.05: above the drift of a skid steer's wheel odometry (2–5 % of distance).
    pub motion_xy: f64,
    pub motion_yaw: f64,
    /// Heading noise per metre driven, rad. Default 0.01: a skid steer's heading
    /// drifts with distance too, not only with turning.
    pub motion_yaw_per_m: f64,
    /// Motion noise floor per update, m and rad. Defaults 0.005, 0.002.
    pub floor_xy: f64,
    pub floor_yaw: f64,
    /// Reading σ in the likelihood (noise plus unmodelled error), µT. Default 1.0.
    pub reading_sigma_ut: f64,
    /// Update after this much travel, m. Default 0.05.
    pub update_m: f64,
    /// Or after this much turning, rad, whatever the travel. Unset, 0.03 for PF and
    /// RoSLAC's search, [`crate::rbpf::TURN_UPDATE_RAD`] for RBPF, whose turns count
    /// as its sensors' travel (README, "RBPF's updates in turns").
    pub update_rad: Option<f64>,
    /// Initial spread around the start pose, m and rad. Defaults 0.1, 0.03.
    pub init_xy: f64,
    pub init_yaw: f64,
    /// Seed of the filter's own randomness (a session's `--seed`, never a file's).
    #[serde(skip)]
    pub seed: u64,
}

impl Default for ParticleConfig {
    fn default() -> Self {
        Self {
            particles: 3000,
            motion_xy: 0.05,
            motion_yaw: 0.05,
            motion_yaw_per_m: 0.01,
            floor_xy: 0.005,
            floor_yaw: 0.002,
            reading_sigma_ut: 1.0,
            update_m: 0.05,
            update_rad: None,
            init_xy: 0.1,
            init_yaw: 0.03,
            seed: 0,
        }
    }
}

impl ParticleConfig {
    /// Settings from a TOML file with any of the fields but `seed` (the rest keep
    /// their defaults), checked.
    pub fn from_file(path: &std::path::Path) -> crate::Result<Self> {
        crate::settings::from_checked_toml_file(path, Self::check)
    }

    /// Refuse settings no filter can run with: no particles, a σ that is negative
    /// or not a number, a reading σ of 0 (every particle's weight would be 0 or 1),
    /// an update schedule that never or always updates.
    pub fn check(&self) -> crate::Result<()> {
        use crate::settings::{require_at_least, require_positive};
        if self.particles == 0 {
            return Err(crate::Error::Invalid {
                what: "particles must be at least 1".into(),
            });
        }
        for (name, v) in [
            ("motion_xy", self.motion_xy),
            ("motion_yaw", self.motion_yaw),
            ("motion_yaw_per_m", self.motion_yaw_per_m),
            ("floor_xy", self.floor_xy),
            ("floor_yaw", self.floor_yaw),
            ("init_xy", self.init_xy),
            ("init_yaw", self.init_yaw),
        ] {
            require_at_least(name, v, 0.0)?;
        }
        require_positive("reading_sigma_ut", self.reading_sigma_ut)?;
        require_positive("update_m", self.update_m)?;
        match self.update_rad {
            Some(v) => require_positive("update_rad", v),
            None => Ok(()),
        }
    }
}

/// The turning between updates when the settings leave it unset, rad.
pub const UPDATE_RAD: f64 = 0.03;

/// The normalised innovation νᵀ S⁻¹ ν at which a reading's likelihood turns from
/// the Gaussian to the outlier density ([`outlier_mixture`]): the 99.9 % point of χ²
/// with three degrees of freedom, so one reading in a thousand that the model
/// explains is flattened.
pub const OUTLIER_CHI2: f64 = 16.27;

/// A reading's log-likelihood, up to its normaliser, as a mixture of the Gaussian
/// and an outlier density equal to it at νᵀ S⁻¹ ν = `g2`: ln(e^(−d²/2) + e^(−g²/2))
/// for d² = νᵀ S⁻¹ ν. A reading no pose explains (the robot's own field, an
/// object the map lacks) then costs every particle about the same, instead of
/// drawing the set to wherever a wrong pose happens to fit it.
pub fn outlier_mixture(d2: f64, g2: f64) -> f64 {
    let (a, b) = (-0.5 * d2, -0.5 * g2);
    let m = a.max(b);
    m + ((a - m).exp() + (b - m).exp()).ln()
}

/// A reading's log-likelihood for normalised innovation `d2`, up to its
/// normaliser: the [`outlier_mixture`] turning at `outlier_chi2`, or the
/// Gaussian's −d²/2 without one.
pub fn reading_log_likelihood(d2: f64, outlier_chi2: Option<f64>) -> f64 {
    match outlier_chi2 {
        Some(g2) => outlier_mixture(d2, g2),
        None => -0.5 * d2,
    }
}

/// Weighted planar poses with their motion and resampling.
pub struct ParticleSet {
    pub config: ParticleConfig,
    pub poses: Vec<Planar>,
    pub log_weights: Vec<f64>,
    rng: rand_chacha::ChaCha8Rng,
    last_odom: Option<Planar>,
    /// Distance (m), turning (rad) and the composed increment since the last update.
    since_update: (f64, f64, Planar),
    /// The current estimate: the weighted mean after an update, odometry in between.
    pub estimate: Planar,
    /// Updates after which no particle had a finite, positive weight.
    pub collapses: u64,
    /// The last update collapsed.
    collapsed: bool,
    /// The farthest sensor's horizontal distance from the base's origin, m: a turn
    /// of a moves it a·lever. 0 counts translation alone.
    lever_m: f64,
}

/// Normal(0, σ) for a σ that the settings guarantee is finite and ≥ 0.
fn normal(sigma: f64) -> Normal<f64> {
    Normal::new(0.0, sigma.max(0.0)).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("σ = 0"))
}

impl ParticleSet {
    pub fn new(config: ParticleConfig, start: Planar) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
        let (nxy, nyaw) = (normal(config.init_xy), normal(config.init_yaw));
        let poses: Vec<Planar> = (0..config.particles)
            .map(|_| {
                Planar::new(
                    start.x + nxy.sample(&mut rng),
                    start.y + nxy.sample(&mut rng),
                    wrap(start.yaw + nyaw.sample(&mut rng)),
                )
            })
            .collect();
        Self {
            log_weights: vec![0.0; config.particles],
            poses,
            rng,
            last_odom: None,
            since_update: (0.0, 0.0, Planar::default()),
            estimate: start,
            collapses: 0,
            collapsed: false,
            lever_m: 0.0,
            config,
        }
    }

    /// Count a turn as travel of the sensors: update once `d + a·lever_m` (a bound
    /// on the farthest sensor's travel) reaches `update_m`.
    pub fn with_sensor_lever(mut self, lever_m: f64) -> Self {
        self.lever_m = lever_m.max(0.0);
        self
    }

    /// The farthest sensor's travel over `increment`, m, as the update schedule
    /// counts it: the base's travel plus the turn times the lever.
    pub fn sensor_travel_m(&self, increment: &Planar) -> f64 {
        increment.x.hypot(increment.y) + increment.yaw.abs() * self.lever_m
    }

    /// Take the frame's odometry; `Some(increment)` when it is time to predict and
    /// update (the motion since the last update), `None` when the estimate just
    /// follows odometry.
    pub fn advance(&mut self, odom: Planar) -> Option<Planar> {
        let increment = self.last_odom.map(|o| o.between(&odom)).unwrap_or_default();
        self.last_odom = Some(odom);
        let (d, a, acc) = self.since_update;
        let acc = acc.compose(&increment);
        let (d, a) = (
            d + (increment.x.powi(2) + increment.y.powi(2)).sqrt(),
            a + increment.yaw.abs(),
        );
        let update_rad = self.config.update_rad.unwrap_or(UPDATE_RAD);
        if d + a * self.lever_m >= self.config.update_m || a >= update_rad {
            self.since_update = (0.0, 0.0, Planar::default());
            Some(acc)
        } else {
            self.since_update = (d, a, acc);
            self.estimate = self.estimate.compose(&increment);
            None
        }
    }

    /// Move every particle by the increment plus motion noise.
    pub fn predict(&mut self, increment: &Planar) {
        let c = &self.config;
        let dist = (increment.x.powi(2) + increment.y.powi(2)).sqrt();
        let sxy = c.floor_xy + c.motion_xy * dist;
        let syaw = c.floor_yaw + c.motion_yaw * increment.yaw.abs() + c.motion_yaw_per_m * dist;
        let (nxy, nyaw) = (normal(sxy), normal(syaw));
        for p in &mut self.poses {
            let noisy = Planar::new(
                increment.x + nxy.sample(&mut self.rng),
                increment.y + nxy.sample(&mut self.rng),
                increment.yaw + nyaw.sample(&mut self.rng),
            );
            *p = p.compose(&noisy);
        }
    }

    /// Weights relative to the largest (the largest is 1).
    pub fn relative_weights(&self) -> Vec<f64> {
        let max = self
            .log_weights
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        self.log_weights.iter().map(|lw| (lw - max).exp()).collect()
    }

    /// Add per-particle log-likelihoods; resample when the effective sample size
    /// falls below n/2. Returns the resampled indices, if it resampled, so a caller
    /// with per-particle state (RBPF) can follow.
    ///
    /// A likelihood that is not a number gives its particle zero weight. When no
    /// particle keeps a weight (the set has collapsed), the update is dropped: the
    /// weights are reset to uniform, the estimate stays where it was, and the
    /// collapse is counted, so the filter never reports a NaN pose.
    pub fn reweight(&mut self, log_likelihoods: &[f64]) -> Option<Vec<usize>> {
        for (w, l) in self.log_weights.iter_mut().zip(log_likelihoods) {
            *w = if l.is_nan() {
                f64::NEG_INFINITY
            } else {
                *w + l
            };
        }
        let max = self
            .log_weights
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        self.collapsed = !max.is_finite();
        if self.collapsed {
            self.collapses += 1;
            self.log_weights.iter_mut().for_each(|w| *w = 0.0);
            return None;
        }
        for w in &mut self.log_weights {
            *w -= max;
        }
        let weights: Vec<f64> = self.log_weights.iter().map(|w| w.exp()).collect();
        let total: f64 = weights.iter().sum();
        let ess = total * total / weights.iter().map(|w| w * w).sum::<f64>();
        (ess < self.poses.len() as f64 / 2.0).then(|| self.resample(&weights, total))
    }

    /// Systematic resampling; returns the picked indices.
    fn resample(&mut self, weights: &[f64], total: f64) -> Vec<usize> {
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
        self.log_weights = vec![0.0; n];
        picks
    }

    /// Redraw every `every`-th particle (indices 0, every, 2·every, …) around
    /// `centre` with σ `sigma_xy` m and `sigma_yaw` rad, and give every particle the
    /// same weight: the others keep the set's hypothesis, so the readings choose
    /// between it and the new ones. Returns the redrawn indices.
    pub fn scatter(
        &mut self,
        every: usize,
        centre: Planar,
        sigma_xy: f64,
        sigma_yaw: f64,
    ) -> Vec<usize> {
        let (nxy, nyaw) = (normal(sigma_xy), normal(sigma_yaw));
        let redrawn: Vec<usize> = (0..self.poses.len()).step_by(every.max(1)).collect();
        for &k in &redrawn {
            self.poses[k] = Planar::new(
                centre.x + nxy.sample(&mut self.rng),
                centre.y + nxy.sample(&mut self.rng),
                wrap(centre.yaw + nyaw.sample(&mut self.rng)),
            );
        }
        self.log_weights.iter_mut().for_each(|w| *w = 0.0);
        redrawn
    }

    /// The last update collapsed (and was dropped).
    pub fn collapsed(&self) -> bool {
        self.collapsed
    }

    /// After an update by `increment`: the weighted mean becomes the estimate, or,
    /// if the update collapsed, the estimate follows odometry.
    pub fn finish_update(&mut self, increment: &Planar) {
        if self.collapsed {
            self.estimate = self.estimate.compose(increment);
        } else {
            self.update_estimate();
        }
    }

    /// The weighted mean pose (circular mean of the yaw); it becomes the estimate
    /// (unless it is not finite).
    fn update_estimate(&mut self) {
        let (mut x, mut y, mut s, mut c, mut total) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (p, w) in self.poses.iter().zip(self.relative_weights()) {
            x += w * p.x;
            y += w * p.y;
            s += w * p.yaw.sin();
            c += w * p.yaw.cos();
            total += w;
        }
        let mean = Planar::new(x / total, y / total, s.atan2(c));
        if mean.x.is_finite() && mean.y.is_finite() && mean.yaw.is_finite() {
            self.estimate = mean;
        }
    }

    /// Weighted standard deviation of the particles' position (m, the root of the
    /// trace of the xy covariance) and circular spread of their yaw (rad).
    pub fn spread(&self) -> (f64, f64) {
        let w = self.relative_weights();
        let total: f64 = w.iter().sum();
        let (mut mx, mut my, mut s, mut c) = (0.0, 0.0, 0.0, 0.0);
        for (p, w) in self.poses.iter().zip(&w) {
            mx += w * p.x;
            my += w * p.y;
            s += w * p.yaw.sin();
            c += w * p.yaw.cos();
        }
        let (mx, my) = (mx / total, my / total);
        let var = self
            .poses
            .iter()
            .zip(&w)
            .map(|(p, w)| w * ((p.x - mx).powi(2) + (p.y - my).powi(2)))
            .sum::<f64>()
            / total;
        // Circular standard deviation √(−2 ln R) of the yaw.
        let r = (s * s + c * c).sqrt() / total;
        (var.sqrt(), (-2.0 * r.clamp(1e-12, 1.0).ln()).sqrt())
    }

    /// What the user should know after a run.
    pub fn warnings(&self) -> Vec<String> {
        if self.collapses == 0 {
            return Vec::new();
        }
        vec![format!(
            "the particle set collapsed in {} updates (no particle kept a finite weight); those updates were dropped and the estimate kept its pose",
            self.collapses
        )]
    }
}

#[cfg(test)]
mod tests;
