//! Whether RoSLAC still explains its readings: a consistency test of the window
//! against the map, a residual scale learnt from the readings, and the state
//! (`tracking`, `degraded`, `lost`) it implies.
//!
//! The test uses the *long-run* calibration (the RLS θ), not the window's own
//! descended θ: twelve parameters per sensor fitted to a window of a dozen
//! readings absorb much of a wrong pose's misfit, whereas the long-run θ, learnt
//! on the metres before, does not. Per window sample k of sensor i,
//!
//!   z_k² = ‖θ_i(raw_k) − B_map(x̂ ∘ p_k)‖² / (3 (σ_r² + σ_map,k²)),
//!
//! and the frame's consistency is q = mean z_k²: 1 when the residuals are what the
//! reading scale σ_r and the map's own σ predict.
//!
//! σ_map,k there also carries the long-run θ's own uncertainty (from the RLS
//! information), so an uncalibrated start is not taken for a lost one.
//!
//! σ_r, the scale of everything those σ do not cover (sensor noise, calibration
//! bias, map error beyond its σ), is learnt online: an average over
//! `scale_memory_m` of travel of each frame's median excess residual variance,
//! each frame counted at most `lost_q` times σ_r² (see [`Health::update`]).
//! It starts from the configured prior (`RoslacConfig::residual_sigma_ut`) and is
//! learnt from tracking and degraded frames, never from a frame beyond `lost_q`,
//! so a persistent small misfit raises it (and the calibration learns again)
//! while a divergence cannot teach the test to accept itself.

use magsim_msgs::calibration::{regressor, M12};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::window::Sample;
use crate::localizer::Planar;
use crate::sensor_model::field_only;

/// Where the estimator stands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackState {
    /// The window is consistent with the map at the estimate.
    #[default]
    Tracking,
    /// The window's residuals are larger than the map and σ_r explain: the pose
    /// is still estimated, the calibration is not updated.
    Degraded,
    /// Inconsistent over a whole window of travel: the estimate follows
    /// odometry while a particle set relocalizes.
    Lost,
}

impl TrackState {
    pub fn name(self) -> &'static str {
        match self {
            TrackState::Tracking => "tracking",
            TrackState::Degraded => "degraded",
            TrackState::Lost => "lost",
        }
    }

    /// The state of a diagnostics message's `state` field ([`TrackState::name`]);
    /// `None` for a method that reports none (an empty or unknown name).
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::Tracking, Self::Degraded, Self::Lost]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

/// Settings of the consistency test.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HealthConfig {
    /// q above this is `degraded`. Default 4: residuals twice the RMS that σ_r
    /// and the map's σ predict. For a consistent window, q is a mean of a few
    /// dozen χ²₃/3 terms (sd ≈ √(2 / (3 n)) ≈ 0.15 for n = 30 samples) and its
    /// samples are correlated along the path, so even with an effective n of a
    /// handful a q of 4 is far outside chance.
    pub degraded_q: f64,
    /// q above this over a whole window of travel is `lost`. Default 16 (residual
    /// RMS four times the predicted): a window that far off is not a map error of
    /// the size its σ states.
    pub lost_q: f64,
    /// Memory of the learnt residual scale, m of travel. Default 10 (twenty 0.5 m
    /// windows): long against one window, so a divergence of a few windows does not
    /// move it much, short against a run, so it follows the floor's map quality.
    pub scale_memory_m: f64,
}

impl Default for HealthConfig {
    fn default() -> Self {
        Self {
            degraded_q: 4.0,
            lost_q: 16.0,
            scale_memory_m: 10.0,
        }
    }
}

/// Median of a χ² variable with 3 degrees of freedom, divided by 3.
const MEDIAN_CHI2_3_OVER_3: f64 = 2.365_974 / 3.0;

/// One window's residual statistics.
#[derive(Clone, Copy, Debug, Default)]
pub struct WindowFit {
    /// q: mean normalised squared residual per component.
    pub q: f64,
    /// The median over samples of ‖r‖²/3 − σ_map², µT² (what σ_r² should be).
    pub excess_var_ut2: f64,
    /// The mean residual variance per component the model predicts,
    /// σ_r² + σ_map², µT².
    pub model_var_ut2: f64,
    pub samples: usize,
}

impl WindowFit {
    /// From squared residual norms and the map's σ at each sample, for scale σ_r.
    pub fn of(residuals2_ut2: &[f64], map_sigma_ut: &[f64], sigma_r_ut: f64) -> Self {
        let n = residuals2_ut2.len();
        if n == 0 {
            return Self::default();
        }
        let s2 = sigma_r_ut * sigma_r_ut;
        let q = residuals2_ut2
            .iter()
            .zip(map_sigma_ut)
            .map(|(r2, s)| r2 / (3.0 * (s2 + s * s)))
            .sum::<f64>()
            / n as f64;
        let mut excess: Vec<f64> = residuals2_ut2
            .iter()
            .zip(map_sigma_ut)
            .map(|(r2, s)| r2 / 3.0 - s * s)
            .collect();
        excess.sort_by(f64::total_cmp);
        let model_var_ut2 = map_sigma_ut.iter().map(|s| s2 + s * s).sum::<f64>() / n as f64;
        Self {
            q,
            // The median of χ²₃/3 is 0.789: the median excess, divided by it,
            // estimates the variance of Gaussian residuals without bias, and is
            // not pulled by the few samples where the map is badly wrong.
            excess_var_ut2: excess[n / 2] / MEDIAN_CHI2_3_OVER_3,
            model_var_ut2,
            samples: n,
        }
    }
}

/// The states' rule, shared by RoSLAC and RBPF: `degraded` above `degraded_q`,
/// `lost` once q has stayed above `lost_q` for a whole window of travel.
#[derive(Clone, Debug)]
pub struct LossDetector {
    degraded_q: f64,
    lost_q: f64,
    state: TrackState,
    /// Travel since q last stayed below `lost_q`, m.
    inconsistent_m: f64,
}

impl LossDetector {
    pub fn new(degraded_q: f64, lost_q: f64) -> Self {
        Self {
            degraded_q,
            lost_q,
            state: TrackState::Tracking,
            inconsistent_m: 0.0,
        }
    }

    pub fn state(&self) -> TrackState {
        self.state
    }

    /// Take a consistency q after `moved_m` of travel, with `window_m` the travel
    /// a loss needs; returns the new state.
    pub fn update(&mut self, q: f64, moved_m: f64, window_m: f64) -> TrackState {
        if q > self.lost_q {
            self.inconsistent_m += moved_m;
        } else {
            self.inconsistent_m = 0.0;
        }
        self.state = if self.inconsistent_m >= window_m && self.inconsistent_m > 0.0 {
            TrackState::Lost
        } else if q > self.degraded_q {
            TrackState::Degraded
        } else {
            TrackState::Tracking
        };
        self.state
    }

    /// A frame that passed the consistency test but failed another (the slide
    /// test): `degraded` instead of `tracking`.
    pub fn demote(&mut self) -> TrackState {
        if self.state == TrackState::Tracking {
            self.state = TrackState::Degraded;
        }
        self.state
    }

    /// Start again after a relocalization: tracking.
    pub fn reset(&mut self) {
        self.state = TrackState::Tracking;
        self.inconsistent_m = 0.0;
    }
}

/// The state machine and the learnt residual scale.
#[derive(Clone, Debug)]
pub struct Health {
    pub config: HealthConfig,
    /// The learnt reading scale σ_r², µT².
    scale_var_ut2: f64,
    detector: LossDetector,
    pub last: WindowFit,
}

/// The most one fruitless search multiplies σ_r by ([`Health::accept_scale`]): the
/// window it takes the scale from may still be off (a wrong pose the search did
/// not find), and on the suite's plant, whose map is wrong by 8 µT, that window's
/// excess was 13 µT and left RoSLAC blind to the map for 40 m. Doubling per
/// search reaches a persistent disturbance in a few searches (the robot's own
/// field: from 0.26 µT to about 1 µT in two).
const ACCEPT_SCALE_GROWTH: f64 = 2.0;

/// σ_r never goes below this, µT: a numerical guard only (a reading scale of 1 nT
/// is below any magnetometer's noise).
const MIN_SCALE_UT: f64 = 1e-3;

impl Health {
    pub fn new(config: HealthConfig, prior_sigma_ut: f64) -> Self {
        Self {
            detector: LossDetector::new(config.degraded_q, config.lost_q),
            config,
            scale_var_ut2: prior_sigma_ut.max(MIN_SCALE_UT).powi(2),
            last: WindowFit::default(),
        }
    }

    /// The reading scale σ_r to weigh residuals with, µT.
    pub fn sigma_r_ut(&self) -> f64 {
        self.scale_var_ut2.sqrt()
    }

    pub fn state(&self) -> TrackState {
        self.detector.state()
    }

    /// Take a frame's window fit after `moved_m` of travel since the last frame,
    /// with `window_m` the window's length, and learn the scale from it if
    /// `learn_scale`; returns the new state.
    pub fn update(
        &mut self,
        fit: WindowFit,
        moved_m: f64,
        window_m: f64,
        learn_scale: bool,
    ) -> TrackState {
        self.last = fit;
        if fit.samples == 0 {
            return self.state();
        }
        let state = self.detector.update(fit.q, moved_m, window_m);
        if learn_scale && fit.q <= self.config.lost_q && moved_m > 0.0 {
            let a = (moved_m / self.config.scale_memory_m).min(1.0);
            // A frame's excess counts at most `lost_q` times σ_r², as in a
            // Huber M-estimate of scale over travel: the few metres beside an
            // object the map lacks, several µT off while still under `lost_q`,
            // would otherwise teach σ_r their misfit in one memory, and the test
            // would then pass a wrong pose for tens of metres (the realism
            // ablation's changes since the survey, seed 2: σ_r 0.33 → 2.1 µT in
            // 2 m, then 2.6 m ATE while `tracking`; bounded, the loss is declared,
            // and the wrong hand-over after it is undone on probation: 0.11 m,
            // [`super::recovery`]). The bound is
            // `lost_q`, not `degraded_q`: at 4 the suite's plant, whose map is
            // wrong by 8 µT, was lost for 12–16 s in four runs.
            let target = fit
                .excess_var_ut2
                .min(self.config.lost_q * self.scale_var_ut2)
                .max(MIN_SCALE_UT * MIN_SCALE_UT);
            self.scale_var_ut2 += a * (target - self.scale_var_ut2);
        }
        state
    }

    /// The frame's state demoted to `degraded` if it was `tracking`
    /// ([`LossDetector::demote`]).
    pub fn demote(&mut self) -> TrackState {
        self.detector.demote()
    }

    /// Take a window's excess residual variance as the reading scale if it is
    /// larger: after a search found no pose that explains the readings better than
    /// the one these residuals are from.
    pub fn accept_scale(&mut self, fit: &WindowFit) {
        if fit.samples > 0 && fit.excess_var_ut2.is_finite() {
            let most = self.scale_var_ut2 * ACCEPT_SCALE_GROWTH.powi(2);
            self.scale_var_ut2 = self.scale_var_ut2.max(fit.excess_var_ut2.min(most));
        }
    }

    /// Start again after a relocalization: tracking, the scale kept.
    pub fn reset(&mut self) {
        self.detector.reset();
    }
}

impl super::Roslac {
    /// The window's residuals at `pose` with the long-run (RLS) θ, for the
    /// consistency test. Each residual's expected variance includes what the RLS
    /// itself does not know of θ: σ_r² h A⁻¹ hᵀ (A the RLS information, in units
    /// of σ_r⁻²), so an uncalibrated start, whose θ is still the prior, is not
    /// taken for a lost one.
    pub(super) fn window_fit(&self, pose: &Planar, window: &[Vec<Sample>]) -> WindowFit {
        let (mut r2, mut sig) = (Vec::new(), Vec::new());
        let s2 = self.health.sigma_r_ut().powi(2);
        for ((samples, theta), a) in window.iter().zip(&self.rls).zip(&self.rls_a) {
            let Some(cov) = a.cholesky().map(|c| c.inverse()) else {
                continue;
            };
            for s in samples {
                let (expected, map_sigma) =
                    field_only(&self.map, pose, self.z0, &(s.r_in_base, s.p_in_base));
                if map_sigma >= crate::map::OFF_MAP_SIGMA_UT {
                    continue; // off the map a reading tests nothing
                }
                let theta_var = theta_variance_ut2(&cov, &s.raw_ut, s2);
                r2.push((theta.apply(&s.raw_ut) - expected).norm_squared());
                sig.push((map_sigma * map_sigma + theta_var).sqrt());
            }
        }
        WindowFit::of(&r2, &sig, self.health.sigma_r_ut())
    }
}

/// What a θ of covariance `cov` (in the RLS's units, σ_r⁻² for the reading
/// scale's variance `s2`) does not know of the calibrated reading `raw`, per
/// component: s2 h cov hᵀ / 3, µT².
pub(super) fn theta_variance_ut2(cov: &M12, raw: &Vector3<f64>, s2: f64) -> f64 {
    let h = regressor(raw);
    s2 * (h * cov * h.transpose()).trace() / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consistent_residuals_give_q_one_and_teach_their_scale() {
        // Residual norms² of 3σ² (σ = 0.3 µT) with a map σ of 0: q is 1.
        let r2 = vec![3.0 * 0.09; 40];
        let fit = WindowFit::of(&r2, &[0.0; 40], 0.3);
        assert!((fit.q - 1.0).abs() < 1e-12, "{fit:?}");
        assert!((fit.excess_var_ut2 - 0.09 / MEDIAN_CHI2_3_OVER_3).abs() < 1e-12);
        // Gaussian residuals of σ = 0.3 µT per component: from a prior of 1 µT the
        // scale moves to within 5 % of 0.3 µT over ten memories (100 m).
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let noise: Normal<f64> = Normal::new(0.0, 0.3).unwrap();
        let mut h = Health::new(HealthConfig::default(), 1.0);
        for _ in 0..10_000 {
            let r2: Vec<f64> = (0..40)
                .map(|_| (0..3).map(|_| noise.sample(&mut rng).powi(2)).sum::<f64>())
                .collect();
            let fit = WindowFit::of(&r2, &[0.0; 40], h.sigma_r_ut());
            h.update(fit, 0.01, 0.5, true);
        }
        assert!((h.sigma_r_ut() - 0.3).abs() < 0.015, "{}", h.sigma_r_ut());
        assert_eq!(h.state(), TrackState::Tracking);
    }

    #[test]
    fn a_frame_teaches_the_scale_at_most_lost_q_times_itself() {
        // σ_r 0.3 µT and a window beside an object the map lacks, 5 µT off
        // (excess 25 µT²) yet under `lost_q`: over 1 m (a tenth of the memory)
        // the scale moves a tenth of the way to 16 × 0.09 µT², not to 25 µT².
        let mut h = Health::new(HealthConfig::default(), 0.3);
        let fit = WindowFit {
            q: 15.0,
            excess_var_ut2: 25.0,
            model_var_ut2: 0.09,
            samples: 40,
        };
        h.update(fit, 1.0, 0.5, true);
        let expected = 0.09 + 0.1 * (16.0 * 0.09 - 0.09);
        assert!(
            (h.sigma_r_ut().powi(2) - expected).abs() < 1e-12,
            "{}",
            h.sigma_r_ut()
        );
        // Below the bound, the frame's own excess.
        let mut h = Health::new(HealthConfig::default(), 0.3);
        h.update(
            WindowFit {
                excess_var_ut2: 0.5,
                ..fit
            },
            1.0,
            0.5,
            true,
        );
        assert!((h.sigma_r_ut().powi(2) - (0.09 + 0.1 * (0.5 - 0.09))).abs() < 1e-12);
        // Told not to learn (a hand-over on probation), the scale stays.
        h.update(fit, 1.0, 0.5, false);
        assert!((h.sigma_r_ut().powi(2) - (0.09 + 0.1 * (0.5 - 0.09))).abs() < 1e-12);
    }

    #[test]
    fn a_fruitless_search_raises_the_scale_at_most_twofold() {
        let mut h = Health::new(HealthConfig::default(), 0.25);
        let fit = |excess_var_ut2: f64| WindowFit {
            q: 40.0,
            excess_var_ut2,
            model_var_ut2: 0.09,
            samples: 40,
        };
        // A window whose excess is (13 µT)²: 0.25 → 0.5 µT, not 13.
        h.accept_scale(&fit(169.0));
        assert!((h.sigma_r_ut() - 0.5).abs() < 1e-12, "{}", h.sigma_r_ut());
        // Within the bound, the window's own excess; a smaller one leaves it.
        h.accept_scale(&fit(0.36));
        assert!((h.sigma_r_ut() - 0.6).abs() < 1e-12, "{}", h.sigma_r_ut());
        h.accept_scale(&fit(0.01));
        assert!((h.sigma_r_ut() - 0.6).abs() < 1e-12);
        // An empty or non-finite window teaches nothing.
        h.accept_scale(&WindowFit::default());
        h.accept_scale(&fit(f64::NAN));
        assert!((h.sigma_r_ut() - 0.6).abs() < 1e-12);
    }

    #[test]
    fn lost_needs_a_whole_window_of_inconsistency_and_does_not_learn_from_it() {
        let mut h = Health::new(HealthConfig::default(), 0.5);
        let bad = WindowFit {
            q: 50.0,
            excess_var_ut2: 100.0,
            model_var_ut2: 0.09,
            samples: 40,
        };
        // 0.4 m of bad windows: degraded, not yet lost.
        for _ in 0..40 {
            h.update(bad, 0.01, 0.5, true);
        }
        assert_eq!(h.state(), TrackState::Degraded);
        for _ in 0..15 {
            h.update(bad, 0.01, 0.5, true);
        }
        assert_eq!(h.state(), TrackState::Lost);
        // Nothing was learnt from the inconsistent frames.
        assert!((h.sigma_r_ut() - 0.5).abs() < 1e-12);
        // One good window ends it.
        let good = WindowFit {
            q: 1.0,
            excess_var_ut2: 0.25,
            model_var_ut2: 0.09,
            samples: 40,
        };
        assert_eq!(h.update(good, 0.01, 0.5, true), TrackState::Tracking);
    }
}
