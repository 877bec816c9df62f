//! Whether the window's fit still agrees with odometry: a slide test.
//!
//! The consistency test ([`super::health`]) asks whether the readings fit the map
//! at the estimate. Where the map is wrong by a few µT over a patch, a window can
//! fit a wrong place as well as the right one, and the estimate then slides onto
//! it with consistent residuals: on the suite's plant, second survey-map draw,
//! RoSLAC's window moved 0.8 m along the route in two seconds in a patch of
//! 2–3 µT/m gradients and carried that error over the flat floor after it, saying
//! `tracking` throughout. Odometry sees the slide: over a metre it drifts by
//! centimetres.
//!
//! So each frame's fit is compared with an earlier, independent fit carried to
//! now by odometry: the newest *fix* (one is kept per window of travel) at least
//! two windows back, so the two windows share no readings. With ν the difference
//! of their floor positions, the normalised innovation is
//!
//!   NIS = νᵀ (P_then + P_now + (k d)² I)⁻¹ ν,
//!
//! P a fit's position covariance ([`fit_covariance`]), d the travel between them
//! and k odometry's drift per metre travelled. NIS is χ²₂ for a fit that agrees;
//! above the gate the fit has *slid*, and the frame is `degraded` (the pose is
//! still the fit's; θ is not learnt from it).
//!
//! A slide holds while the test cannot clear it: the fix before the slide stays
//! the reference (no new fix is taken) until an informative window (neither floor
//! direction left to odometry) agrees with it carried by odometry, or odometry's
//! own drift since has grown to cover the disagreement. On flat floor after a
//! slide the fit is odometry's, which says nothing about which of the two was
//! right, so the frame stays `degraded`.
//!
//! The test cannot tell which of the two fits was right: a correct relock after
//! an excursion is a slide too (the fix before it was the wrong one). And it sees
//! a slide only as it happens: 0.8 m over a metre of travel against fits good to
//! 0.2 m reaches an NIS of about 14, at the gate; once odometry's drift and the
//! fits' σ cover the offset, a fit 1 m off agrees with the reference. So on the
//! frame a slide begins, the reference carried to now ([`SlideTest::began_from`])
//! becomes a second hypothesis on probation ([`super::probation`]: moved by
//! odometry, refined on each window, both scored on the readings after), and
//! replaces the slid fit if it explains them better by the gate's odds
//! (README "Knowing when it is lost").

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use super::health::{TrackState, WindowFit};
use super::probation::Probation;
use super::window::Sample;
use crate::localizer::{Degeneracy, Planar};

/// Settings of the slide test.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlideConfig {
    /// Whether the test runs. Default true.
    pub enabled: bool,
    /// NIS above this is a slide. Default 13.8, χ²₂'s 99.9 % point: the test
    /// runs every frame, and a false slide costs a probation that the doubted
    /// fit then wins, 5 m of travel without learning θ (on the suite's three
    /// map draws the median e_θ moved by −0.08 to +0.03 µT with the test).
    pub gate_chi2: f64,
    /// Odometry's drift per metre travelled, σ per floor axis. Default 0.05:
    /// wheel odometry of a skid-steer robot misjudges distance and heading by a
    /// few per cent (the real lab log of the robustness issue drifts 5 %), so a
    /// slide is told from drift only where it exceeds that.
    pub odometry_drift: f64,
    /// Whether a slide puts the fit on probation against the pose before it,
    /// moved by odometry ([`super::probation`]). Default true.
    pub probation: bool,
}

impl Default for SlideConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            gate_chi2: 13.8,
            odometry_drift: 0.05,
            probation: true,
        }
    }
}

/// A floor-position variance standing for "not told by this window", m²
/// (a direction left to odometry).
const UNTOLD_VAR_M2: f64 = 1e6;

/// The position covariance of a window's fit, m², from its conditioning
/// (`degeneracy`: the RMS field gradient per reading along the floor's weakest
/// and strongest directions) and the residual variance per component,
/// `residual_var_ut2` (what the model predicts, raised to what the window shows
/// if larger), over `sensors` sensors.
///
/// Each sensor's window counts once, not once per sample: its samples lie within a
/// window's length, over which a map's error is correlated (a GP map's length
/// scale is a metre or so), so they are one look at the map's error, not dozens.
/// A direction left to odometry is untold.
pub fn fit_covariance(
    degeneracy: &Degeneracy,
    residual_var_ut2: f64,
    sensors: usize,
) -> Matrix2<f64> {
    let c = &degeneracy.conditioning;
    let mut diag = Vector2::zeros();
    for k in 0..2 {
        let g = c.gradients_ut_per_m[k];
        diag[k] = if (k as u8) < degeneracy.suppressed || g <= 0.0 || sensors == 0 {
            UNTOLD_VAR_M2
        } else {
            (residual_var_ut2 / (sensors as f64 * g * g)).min(UNTOLD_VAR_M2)
        };
    }
    let u = c.directions;
    u * Matrix2::from_diagonal(&diag) * u.transpose()
}

/// One window's fit, kept as a reference.
#[derive(Clone, Copy, Debug)]
struct Fix {
    pose: Planar,
    odom: Planar,
    travelled_m: f64,
    covariance: Matrix2<f64>,
}

/// The slide test's state.
#[derive(Clone, Debug)]
pub struct SlideTest {
    config: SlideConfig,
    /// Agreed fixes of informative windows, oldest first, one per window of
    /// travel (the last few): a window left to odometry tells nothing to test a
    /// later one against, and after a flat stretch the last informative fix,
    /// carried by odometry with its drift, is the reference.
    fixes: Vec<Fix>,
    /// While sliding: the fix before the slide.
    anchor: Option<Fix>,
    /// On the frame a slide began: the reference carried to now by odometry.
    pub began_from: Option<Planar>,
}

/// Fixes kept: enough to reach two windows back.
const KEPT_FIXES: usize = 4;

/// The log-likelihood lead the pose before a slide needs to replace the slid fit
/// (odds of 1000 to 1, the slide gate's χ²₂ 99.9 % level).
const SLIDE_PROBATION_MARGIN: f64 = 6.907_755;

impl super::Roslac {
    /// The slide test of this frame's fit (`fit` and `degeneracy` of `window` at
    /// RoSLAC's pose, odometry `odom`), given the consistency test's `state`:
    /// a fit that slid is `degraded`, and the pose before it, moved by odometry,
    /// a second hypothesis on probation (refined and scored alongside, it
    /// replaces the slid fit if it explains the readings after better by the
    /// gate's odds, ln 1000). Not while a hand-over is on probation: it moved
    /// the pose on purpose, and its probation tests it.
    pub(super) fn slide_step(
        &mut self,
        state: TrackState,
        fit: &WindowFit,
        degeneracy: &Degeneracy,
        window: &[Vec<Sample>],
        odom: Planar,
        on_probation: bool,
    ) -> TrackState {
        if on_probation || fit.samples == 0 {
            return state;
        }
        let sensors = window.iter().filter(|s| !s.is_empty()).count();
        let covariance = fit_covariance(degeneracy, fit.q.max(1.0) * fit.model_var_ut2, sensors);
        let slid = self.slide.update(
            self.pose,
            odom,
            self.travelled_m,
            covariance,
            !degeneracy.degenerate(),
            self.config.window_m,
        );
        if !slid {
            return state;
        }
        if let (Some(before), true) = (self.slide.began_from, self.config.slide.probation) {
            let sigma_r = self.health.sigma_r_ut();
            self.probation = Some(Probation::new(before, sigma_r, SLIDE_PROBATION_MARGIN));
        }
        self.health.demote()
    }
}

impl SlideTest {
    pub fn new(config: SlideConfig) -> Self {
        Self {
            config,
            fixes: Vec::new(),
            anchor: None,
            began_from: None,
        }
    }

    /// Test the frame's fit `pose` at odometry `odom` after `travelled_m` of
    /// travel, with position covariance `covariance` and `informative` if neither
    /// floor direction was left to odometry, for windows of `window_m`; returns
    /// whether the fit has slid.
    pub fn update(
        &mut self,
        pose: Planar,
        odom: Planar,
        travelled_m: f64,
        covariance: Matrix2<f64>,
        informative: bool,
        window_m: f64,
    ) -> bool {
        if !self.config.enabled {
            return false;
        }
        let reference = self.anchor.or_else(|| {
            self.fixes
                .iter()
                .rev()
                .find(|f| travelled_m - f.travelled_m >= 2.0 * window_m)
                .copied()
        });
        let nis = reference.map(|r| self.nis(&r, &pose, &odom, travelled_m, &covariance));
        // One gate both ways. A lower one to clear a held slide (χ²₂'s 95 %
        // point) held the southern warehouse `degraded` for 20 s after a
        // relock: the fix before a slide may be the wrong one, and the right fit
        // then disagrees with it until odometry's drift covers both.
        let gate = self.config.gate_chi2;
        let disagrees = nis.is_some_and(|n| n > gate);
        self.began_from = match (self.anchor, disagrees, reference) {
            (None, true, Some(r)) => Some(r.pose.compose(&r.odom.between(&odom))),
            _ => None,
        };
        match (self.anchor, disagrees) {
            (_, true) => {
                self.anchor = reference;
                true
            }
            // Held until an informative window agrees.
            (Some(_), false) if !informative || !nis.is_some_and(|n| n <= gate) => true,
            (Some(_), false) => {
                self.anchor = None;
                self.fixes.clear();
                self.take_fix(pose, odom, travelled_m, covariance, window_m);
                false
            }
            (None, false) => {
                if informative {
                    self.take_fix(pose, odom, travelled_m, covariance, window_m);
                }
                false
            }
        }
    }

    /// Forget every fix and slide (after a relocalization: the pose before it is
    /// not a reference for the pose after).
    pub fn reset(&mut self) {
        self.fixes.clear();
        self.anchor = None;
    }

    fn take_fix(
        &mut self,
        pose: Planar,
        odom: Planar,
        travelled_m: f64,
        covariance: Matrix2<f64>,
        window_m: f64,
    ) {
        if self
            .fixes
            .last()
            .is_some_and(|f| travelled_m - f.travelled_m < window_m)
        {
            return;
        }
        if self.fixes.len() == KEPT_FIXES {
            self.fixes.remove(0);
        }
        self.fixes.push(Fix {
            pose,
            odom,
            travelled_m,
            covariance,
        });
    }

    fn nis(
        &self,
        then: &Fix,
        pose: &Planar,
        odom: &Planar,
        travelled_m: f64,
        covariance: &Matrix2<f64>,
    ) -> f64 {
        let carried = then.pose.compose(&then.odom.between(odom));
        let nu = Vector2::new(pose.x - carried.x, pose.y - carried.y);
        let drift = self.config.odometry_drift * (travelled_m - then.travelled_m).max(0.0);
        let s = then.covariance + covariance + Matrix2::identity() * drift * drift;
        match s.try_inverse() {
            Some(inv) => (nu.transpose() * inv * nu)[0],
            None => f64::NAN,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn informative(gradient_ut_per_m: f64) -> Degeneracy {
        let mut d = Degeneracy::default();
        d.conditioning.gradients_ut_per_m = [gradient_ut_per_m; 2];
        d
    }

    /// One frame driving along x, odometry at `travelled_m` and the fit at
    /// `fit`; a window is informative unless its covariance is untold.
    fn at(test: &mut SlideTest, fit: (f64, f64), travelled_m: f64, cov: Matrix2<f64>) -> bool {
        let odom = Planar::new(travelled_m, 0.0, 0.0);
        let informative = cov[(0, 0)] < UNTOLD_VAR_M2;
        let pose = Planar::new(fit.0, fit.1, 0.0);
        test.update(pose, odom, travelled_m, cov, informative, 0.5)
    }

    /// Drive along x at 0.01 m per frame with fits off by `offset(travel)` along x.
    fn drive(test: &mut SlideTest, cov: Matrix2<f64>, offset: impl Fn(f64) -> f64) -> Vec<bool> {
        (0..600)
            .map(|k| {
                let t = k as f64 * 0.01;
                at(test, (t + offset(t), 0.0), t, cov)
            })
            .collect()
    }

    #[test]
    fn a_fit_that_moves_with_odometry_never_slides_and_a_jump_does() {
        // 8 sensors, 2 µT/m, 1 µT residuals: σ 0.18 m per window.
        let cov = fit_covariance(&informative(2.0), 1.0, 8);
        assert!((cov[(0, 0)] - 1.0 / 32.0).abs() < 1e-12, "{cov}");
        let mut test = SlideTest::new(SlideConfig::default());
        assert!(drive(&mut test, cov, |_| 0.0).iter().all(|s| !s));
        // A 1.2 m jump at 3 m of travel: ν against a fix ≥ 1 m back, σ_ν ≈ 0.26 m.
        let mut test = SlideTest::new(SlideConfig::default());
        let slid = drive(&mut test, cov, |t| if t >= 3.0 { 1.2 } else { 0.0 });
        assert!(slid[..300].iter().all(|s| !s));
        assert!(slid[300], "the jump is flagged at once");
        // Only then is the pose before it offered as a second hypothesis: the fix
        // 1 m back carried to now by odometry, which is where the robot is.
        let mut test = SlideTest::new(SlideConfig::default());
        for k in 0..=300 {
            let t = k as f64 * 0.01;
            let offset = if k == 300 { 1.2 } else { 0.0 };
            at(&mut test, (t + offset, 0.0), t, cov);
            assert_eq!(test.began_from.is_some(), k == 300, "frame {k}");
        }
        let before = test.began_from.expect("began");
        assert!(
            (before.x - 3.0).abs() < 1e-9 && before.y.abs() < 1e-9,
            "{before:?}"
        );
        at(&mut test, (4.21, 0.0), 3.01, cov);
        assert!(test.began_from.is_none(), "a held slide offers it once");
        // Held at the pre-slide fix until odometry's drift covers 1.2 m
        // (σ ≈ 1.2 / √13.8 = 0.32 m: 6 m of travel), so to the end here.
        assert!(slid[300..].iter().all(|s| *s));
    }

    #[test]
    fn a_slide_is_held_on_flat_floor_and_cleared_when_a_window_agrees() {
        let cov = fit_covariance(&informative(2.0), 1.0, 8);
        let flat = Matrix2::identity() * UNTOLD_VAR_M2;
        let mut test = SlideTest::new(SlideConfig::default());
        for k in 0..300 {
            let t = k as f64 * 0.01;
            at(&mut test, (t, 0.0), t, cov);
        }
        // A jump, then flat floor (uninformative, the fit follows odometry), then
        // the fit is back where odometry carries the pre-slide pose.
        assert!(at(&mut test, (4.2, 0.0), 3.0, cov));
        assert!(at(&mut test, (3.5, 0.0), 3.5, flat));
        assert!(test.anchor.is_some());
        assert!(!at(&mut test, (4.0, 0.0), 4.0, cov));
        assert!(test.anchor.is_none());
    }

    #[test]
    fn a_relock_after_a_long_flat_stretch_is_not_a_slide() {
        // Odometry carried a fix over 20 m of flat floor (σ 1 m of drift): the
        // window relocking 1.1 m away is within what odometry could have drifted
        // (NIS 1.2).
        let cov = fit_covariance(&informative(2.0), 1.0, 8);
        let flat = Matrix2::identity() * UNTOLD_VAR_M2;
        let mut test = SlideTest::new(SlideConfig::default());
        at(&mut test, (0.0, 0.0), 0.0, cov);
        assert!(!at(&mut test, (20.0, 0.0), 20.0, flat));
        assert!(!at(&mut test, (21.0, 0.5), 20.0, cov));
        // The same relock after 2 m is a slide: odometry drifts 0.1 m in 2 m
        // (NIS 17).
        let mut test = SlideTest::new(SlideConfig::default());
        at(&mut test, (0.0, 0.0), 0.0, cov);
        assert!(!at(&mut test, (2.0, 0.0), 2.0, flat));
        assert!(at(&mut test, (3.0, 0.5), 2.0, cov));
    }
}
