//! Whether RBPF still explains its readings, and what it does when it does not.
//!
//! The test is the filter's own: each particle's innovation ν against the map at
//! its sensors, normalised by the innovation covariance S = H P Hᵀ + (σ_read² +
//! σ_map²) I that its likelihood already uses (so θ's own uncertainty is in it,
//! and an uncalibrated start is not taken for a lost one). An update's
//! consistency is the particles' weighted mean of νᵀ S⁻¹ ν / 3 per sensor
//! (before the update reweights them: the set's prediction of the readings), 1
//! when the readings are what the set predicts; q, the reported `consistency`,
//! averages it over a window of the sensors' travel. The states are RoSLAC's
//! ([`crate::roslac::LossDetector`]) with its thresholds: `degraded` above 4,
//! `lost` above 16 for a whole window.
//!
//! RBPF's θ keeps learning whatever the state. Holding it while the set is not
//! tracking was measured and not kept (README, "RBPF: outliers and knowing when
//! it is lost"): the consumer sensors and robot field of the `busy-floor`
//! profile make turns `degraded`, and a θ held through them lost the set.
//!
//! When lost, RBPF can relocalize (`relocalize`, off by default): every second
//! particle is redrawn around the estimate (σ 1 m and 0.5 rad, doubled for a loss
//! that follows a redraw without tracking in between, at most four times),
//! carrying θ as it was two to four metres of tracking travel earlier; the other
//! half keeps the set's hypothesis, so the readings choose between the two. It
//! recovers a kidnapped robot (a unit test), but a loss declared beside an object
//! the map lacks sends half the set to search, and on the realism ablation it
//! found wrong places that fit the object's readings better (changes since the
//! survey: 0.11 → 1.8 m), so it is not the default. No ground truth is involved
//! either way.
//!
//! The test is blind while θ is still uncertain (its S holds θ's prior of tens of
//! µT): a wrong start is not seen, and a set that drifts slowly has its misfit
//! absorbed by the per-particle θ (the `everything` profile's seed 2: 3–6 m off
//! and mostly `tracking`). RoSLAC tests with its long-run θ instead.

use magsim_msgs::calibration::V12;

use crate::roslac::{LossDetector, TrackState, SNAPSHOT_WINDOWS};

/// RBPF's consistency test and relocalization (`[health]` in `--rbpf-config`).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RbpfHealthConfig {
    /// q above this is `degraded`. Default 4, RoSLAC's: residuals twice the RMS
    /// the set predicts.
    pub degraded_q: f64,
    /// q above this over a whole window is `lost`. Default 16, RoSLAC's.
    pub lost_q: f64,
    /// The sensors' travel q is averaged over, and that a loss needs, m. Default
    /// 0.5, RoSLAC's window: ten of RBPF's 5 cm updates.
    pub window_m: f64,
    /// Redraw particles when lost. Default false (see the module's doc).
    pub relocalize: bool,
    /// σ of the first redraw, m per axis and rad. Defaults 1.0 and 0.5, RoSLAC's
    /// search: a loss is declared a window after the drift began, so the pose is
    /// off by more than the window's reach already.
    pub spread_m: f64,
    pub spread_rad: f64,
    /// Travel after a redraw before another, m. Default 2 (four windows): the
    /// readings need a few windows to choose between the hypotheses.
    pub retry_m: f64,
}

impl Default for RbpfHealthConfig {
    fn default() -> Self {
        Self {
            degraded_q: 4.0,
            lost_q: 16.0,
            window_m: 0.5,
            relocalize: false,
            spread_m: 1.0,
            spread_rad: 0.5,
            retry_m: 2.0,
        }
    }
}

impl RbpfHealthConfig {
    pub fn check(&self) -> crate::Result<()> {
        use crate::settings::{require_at_least, require_positive};
        require_positive("health.degraded_q", self.degraded_q)?;
        require_at_least("health.lost_q", self.lost_q, self.degraded_q)?;
        require_positive("health.window_m", self.window_m)?;
        require_positive("health.spread_m", self.spread_m)?;
        require_positive("health.spread_rad", self.spread_rad)?;
        require_at_least("health.retry_m", self.retry_m, 0.0)
    }
}

/// Every how many particles one is redrawn when lost.
const REDRAW_EVERY: usize = 2;
/// A redraw's σ grows by this for each loss that follows a redraw without
/// tracking in between, up to [`MAX_SPREAD_GROWTH`] times the first's.
const SPREAD_GROWTH: f64 = 2.0;
const MAX_SPREAD_GROWTH: f64 = 4.0;

/// The test's state, the calibration snapshots and the redraw schedule.
#[derive(Clone, Debug)]
pub struct Watch {
    pub config: RbpfHealthConfig,
    detector: LossDetector,
    /// q: the updates' consistency averaged over the window.
    pub q: f64,
    started: bool,
    since_redraw_m: f64,
    tracked_since_redraw: bool,
    spread_growth: f64,
    tracked_since_snapshot_m: f64,
    recent: Option<Vec<V12>>,
    older: Option<Vec<V12>>,
}

/// A redraw of every `every`-th particle with σ `sigma_m` m and `sigma_rad` rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Redraw {
    pub every: usize,
    pub sigma_m: f64,
    pub sigma_rad: f64,
}

impl Watch {
    pub fn new(config: RbpfHealthConfig) -> Self {
        Self {
            detector: LossDetector::new(config.degraded_q, config.lost_q),
            config,
            q: 0.0,
            started: false,
            since_redraw_m: f64::INFINITY,
            tracked_since_redraw: true,
            spread_growth: 1.0,
            tracked_since_snapshot_m: 0.0,
            recent: None,
            older: None,
        }
    }

    pub fn state(&self) -> TrackState {
        self.detector.state()
    }

    /// Take an update's consistency after `moved_m` of the sensors' travel; a
    /// redraw when the set is lost and may relocalize.
    pub fn observe(&mut self, q_update: f64, moved_m: f64) -> Option<Redraw> {
        if !q_update.is_finite() {
            return None;
        }
        if self.started {
            let a = (moved_m / self.config.window_m).min(1.0);
            self.q += a * (q_update - self.q);
        } else {
            (self.q, self.started) = (q_update, true);
        }
        self.since_redraw_m += moved_m;
        match self.detector.update(self.q, moved_m, self.config.window_m) {
            TrackState::Tracking => {
                self.tracked_since_redraw = true;
                None
            }
            TrackState::Lost
                if self.config.relocalize && self.since_redraw_m >= self.config.retry_m =>
            {
                self.spread_growth = match self.tracked_since_redraw {
                    true => 1.0,
                    false => (self.spread_growth * SPREAD_GROWTH).min(MAX_SPREAD_GROWTH),
                };
                self.since_redraw_m = 0.0;
                self.tracked_since_redraw = false;
                Some(Redraw {
                    every: REDRAW_EVERY,
                    sigma_m: self.config.spread_m * self.spread_growth,
                    sigma_rad: self.config.spread_rad * self.spread_growth,
                })
            }
            _ => None,
        }
    }

    /// After a tracking update, `moved_m` of travel: keep the mean θ every
    /// [`SNAPSHOT_WINDOWS`] windows of tracking travel, as RoSLAC does (a loss is
    /// declared within a window or two of the drift that causes it, so the older
    /// snapshot, two to four metres back at the default window, predates it).
    pub fn tracked(&mut self, moved_m: f64, mean_theta: impl FnOnce() -> Vec<V12>) {
        self.tracked_since_snapshot_m += moved_m;
        if self.tracked_since_snapshot_m >= SNAPSHOT_WINDOWS * self.config.window_m {
            self.older = self.recent.replace(mean_theta());
            self.tracked_since_snapshot_m = 0.0;
        }
    }

    /// θ from before the drift that led to a loss: the older snapshot, else the
    /// recent one.
    pub fn snapshot(&self) -> Option<&Vec<V12>> {
        self.older.as_ref().or(self.recent.as_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_loss_redraws_once_per_retry_and_wider_when_repeated() {
        let mut w = Watch::new(RbpfHealthConfig {
            relocalize: true,
            ..Default::default()
        });
        assert_eq!(w.observe(1.0, 0.05), None);
        assert_eq!(w.state(), TrackState::Tracking);
        // Inconsistent: degraded at once, lost after a window (0.5 m): one redraw.
        let verdicts: Vec<_> = (0..12).map(|_| w.observe(100.0, 0.05)).collect();
        assert_eq!(verdicts[0], None);
        let redraws: Vec<_> = verdicts.iter().flatten().collect();
        let first = Redraw {
            every: 2,
            sigma_m: 1.0,
            sigma_rad: 0.5,
        };
        assert_eq!(redraws, [&first], "{verdicts:?}");
        assert_eq!(w.state(), TrackState::Lost);
        // Still lost 2 m later, without tracking between: a wider redraw.
        let next = (0..40).find_map(|_| w.observe(100.0, 0.05));
        assert_eq!(
            next,
            Some(Redraw {
                sigma_m: 2.0,
                sigma_rad: 1.0,
                ..first
            })
        );
        // Consistent again: tracking; the next loss starts from the first σ.
        assert!((0..40).all(|_| w.observe(0.5, 0.05).is_none()));
        assert_eq!(w.state(), TrackState::Tracking);
        assert_eq!((0..60).find_map(|_| w.observe(100.0, 0.05)), Some(first));
        // Without `relocalize` a loss is reported, never redrawn.
        let mut quiet = Watch::new(RbpfHealthConfig::default());
        assert!((0..100).all(|_| quiet.observe(100.0, 0.05).is_none()));
        assert_eq!(quiet.state(), TrackState::Lost);
    }

    #[test]
    fn the_snapshot_predates_the_last_two_metres() {
        let mut w = Watch::new(RbpfHealthConfig::default());
        let theta = |v: f64| vec![V12::from_element(v)];
        assert!(w.snapshot().is_none());
        for k in 0..100 {
            // 5 m of tracking in 5 cm steps, θ's first entry = the travel.
            w.tracked(0.05, || theta(0.05 * (k + 1) as f64));
        }
        // Snapshots at 2 m and 4 m: the older is the one at 2 m.
        let s = w.snapshot().expect("snapshot")[0][0];
        assert!((s - 2.0).abs() < 0.06, "{s}");
    }
}
