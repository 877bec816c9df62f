//! RoSLAC's settings, each with why its default is what it is.

use super::{HealthConfig, RecoveryConfig, SlideConfig};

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
    /// distance), counted in instants of the whole array: with each reading at
    /// its own stamp (one reading a frame) the bound is multiplied by the
    /// sensors, or the window would shrink to 19 instants (0.2 m at 1 m/s; own
    /// stamps' ATE was 12–20 % worse than framed for it). Default 150.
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
    /// Where the last window's field was uniform (both floor directions
    /// degenerate), make the window's θ the RLS's posterior updated with the
    /// window's samples (`Roslac::window_posterior`) instead of the paper's
    /// descent from the RLS's θ. Default false. Within a short window a free
    /// hard iron b absorbs any offset common to the window's readings, and in a
    /// uniform field the heading is told by nothing else (the field's direction
    /// in the calibrated readings): descended, the window fits b to whatever
    /// heading odometry predicts, and a heading that odometry misjudged in a
    /// turn on flat floor (skid-steer turns slip by a few per cent) stays
    /// misjudged; with the posterior the long-run θ steers it. Measured with
    /// `estimate` + `score` (README "A uniform field's heading"): on unseen
    /// plant s304 at full size (27 × 51 m, 4 runs) 3.7–5.0 m → 0.13–0.20 m; the
    /// suite's arctic plant median 0.239 → 0.198 m, its worst 0.258 → 0.271 m;
    /// the warehouse to the digit. Not the default: on the flat hall with its GP
    /// map the heading follows that map's field direction, and in a 13 m flat
    /// stretch the error left dead reckoning's from the stretch's entry by 6 cm
    /// (`tests/flat_hall.rs` allows 2). Used only after a turn on flat floor
    /// (more than `window_rad` there) the flat hall kept within 2 cm, but the
    /// arctic plant's worst run was 0.303 m, over the robustness issue's 0.30.
    /// (All measured while θ still learnt in uniform windows, before
    /// `learn_in_uniform_field`; with `uniform_field_turn_rad` the heading
    /// of a straight uniform stretch is odometry's whatever this is.)
    pub uniform_field_posterior: bool,
    /// Let the calibration (RLS) learn from frames whose window's field was
    /// uniform (both floor directions degenerate), as the paper learns from
    /// every frame. Default false. Driving straight there, a sensor's
    /// readings are one field plus noise: least squares fits C to the noise,
    /// which does not follow the target, so C shrinks towards zero (errors in
    /// variables: below 0.5 after 10 m in the test
    /// `a_straight_uniform_drive_is_kept_out_of_the_calibration`) and b takes
    /// the target, with the heading error the target holds (a start's, or a
    /// slipped turn's); the windows then start from that θ. Only frames where
    /// the field's pattern tells the pose teach θ. Measured with `estimate` +
    /// `score` on worlds drawn for it and not tuned on (README "What a
    /// uniform field teaches the calibration"), with `uniform_field_turn_rad`:
    /// unseen plant s304 at full size 3.7–5.0 m → 0.18–0.27 m, plant s308
    /// 0.53–15.1 m → 0.26–0.32 m, s301 1.2–1.5 → 0.63–1.07 m (still lost);
    /// the suite's worst run 0.258 → 0.250 m, the warehouse the same to the
    /// digit. Learning only while the heading is odometry's from the start,
    /// only while calibrating, one frame per window of travel, only within a
    /// window of a turn, or learning b alone in every uniform frame, straight
    /// ones too: s304, s303 or the flat hall was lost.
    pub learn_in_uniform_field: bool,
    /// With `learn_in_uniform_field` off, let a uniform window's frame teach
    /// the hard iron b's part in the floor's plane alone (C at the RLS's)
    /// while odometry turns by half a window's turning bound (`window_rad`) or
    /// more over the window. Default true. Turning, a sensor's readings on a
    /// uniform field trace the field's horizontal part around b, the textbook
    /// hard-iron signal, and a heading error's share of the target (δψ × the
    /// horizontal field, in the sensor frame) turns with the sensor and
    /// averages out, where driving straight it is a constant b would take;
    /// with C held nothing shrinks (the noise is in the target, not in the
    /// regressor). A run that starts on uniform floor then meets the varying
    /// field with b learnt instead of the prior's (unseen plant s303, whose
    /// first 70 s are uniform, was lost even on its true field with b at the
    /// prior). See `Roslac::hard_iron_part` for the vertical part and the
    /// weights. Measured (README "A turn on a uniform field teaches the hard
    /// iron"): unseen plant s303's runs 4.63 / 0.36 / 1.69 / 1.19 m → 0.48 /
    /// 0.43 / 2.01 / 0.41 m, s308's 0.26–0.32 → 0.21–0.30 m; the suite's
    /// worst run 0.250 → 0.255 m; the warehouse the same to the digit.
    pub hard_iron_in_uniform_turns: bool,
    /// Where the field is uniform, the readings steer the heading only once
    /// odometry has turned there by this much since the field became
    /// uniform, rad; until then the heading is odometry's. Default 0.3 (a
    /// window's turning bound, `window_rad`): a skid-steer turn slips by a few
    /// per cent, so after 0.3 rad odometry's heading may be 0.5–1° off, what a
    /// map's field direction is off by where a few tenths of a µT of map or θ
    /// error lie across a 20 µT horizontal field; driving straight, odometry
    /// keeps the heading better. With θ kept out of uniform windows
    /// (`learn_in_uniform_field` off) the field's direction in readings
    /// calibrated elsewhere otherwise steered the flat hall's heading in its
    /// straight flat stretch off dead reckoning's by 2.0 cm (the limit of
    /// `tests/flat_hall.rs`; with this hold 0.3 cm). 0 leaves the heading to the
    /// readings at once.
    pub uniform_field_turn_rad: f64,
    /// Prior of the reading scale σ_r (sensor noise, calibration error and map
    /// error beyond the map's own σ), µT, used until the residuals have taught it
    /// (see [`health`]). Default 0.5: a few times a typical magnetometer's noise,
    /// since an uncalibrated start also misfits.
    pub residual_sigma_ut: f64,
    /// Prior σ on the odometry prediction per centimetre of the array's travel
    /// ([`super::PRIOR_TRAVEL_M`]; a frame's variance grows with its travel, see
    /// `Roslac::frame_prior`), m and rad. Defaults 0.01, 0.003: the first stage's
    /// per-frame σ, set on the warehouse at 1 m/s and 100 Hz, where one frame is
    /// a centimetre.
    pub prior_xy_m: f64,
    pub prior_yaw_rad: f64,
    /// σ of the RLS prior θ = (I, 0): of C's entries (dimensionless) and of b
    /// (µT). In the RLS's units (information per σ_r⁻², σ_r starting at
    /// `residual_sigma_ut`) a parameter of prior σ s has information
    /// (`residual_sigma_ut` / s)². Defaults 0.15 and 30 µT: the range of real soft
    /// and hard iron (scale errors of some per cent to 15 %, cross-axis terms up
    /// to 0.1; a chassis and motors give biases of tens of µT), the range RBPF's
    /// prior states too. The first stage's 0.5 and 0.5 µT (information 1 on every
    /// parameter) held b near zero, so a window that fitted the wrong place moved
    /// C instead and the run was lost for good (the suite's plant, 7.8–22 m).
    /// A free b needs the heading settings below.
    pub prior_c: f64,
    pub prior_b_ut: f64,
    /// Hold the array's mean rotation about base z near the mounting (see
    /// [`super::gauge`]). Default true.
    pub hold_heading_gauge: bool,
    /// How far the long-run (RLS) θ's mean rotation may leave the mounting, rad;
    /// a window's θ keeps the RLS's. Default 1°: the mean of real sensors'
    /// misalignments (cross-axis terms of some per cent and mounting tolerances;
    /// the generator's random distortions give 0.84° RMS over eight sensors, its
    /// default set 0.28°). Measured on the suite and the warehouse (raw and
    /// p-cal, `estimate` + `score`): held at 0, the warehouse runs whose true mean
    /// rotation is 1–1.7° lose 0.4 µT of e_θ (random distortions, seeds 22, 26,
    /// 27: 1.74 / 1.78 / 1.45 µT against 1.37 / 1.32 / 0.93). With the window's θ
    /// bounded alike instead of held at the RLS's, the mild suite warehouse was
    /// 0.13 m (now 0.07 m), the flat hall's error left dead reckoning's in its flat
    /// stretch, and a bound of 2.15° gave the arctic plant 0.38 m (now 0.23 m).
    pub heading_gauge_bound_rad: f64,
    /// The readings move the heading only once odometry has turned the array by
    /// this much since the start (the sum of |Δψ|), rad; until then the heading
    /// is the start pose's carried by odometry. Default π/2: seen from one
    /// direction, a sensor's hard iron b (free under the physical prior) and a
    /// heading error δ give the same readings (b absorbs δ × B_h, B_h the
    /// horizontal field); once the sensor frame has turned by a right angle
    /// against the field, b (fixed in the sensor) and the field's direction
    /// (fixed in the world) are told apart. On the flat hall, whose route drives
    /// 14 m straight before turning, letting the readings steer the heading from
    /// the first frame builds a 1–2° error there and walks the estimate 0.45 m
    /// sideways in the flat stretch (ATE 0.13 m against 0.065 m with the gauge
    /// held at 0; π/4 and π gave 0.065 and 0.066 m; 0.074 m with today's
    /// settings). Past the turn, a uniform field (both floor directions
    /// degenerate) steers the heading only after four more windows of travel:
    /// before the RLS has readings from the new heading, a uniform field's
    /// direction in them cannot tell b from a heading error (the suite's arctic
    /// plant turns its first corner on flat floor; see `Roslac::holds_yaw`).
    /// 0 lets the readings steer the heading from the start (a uniform field's
    /// after the first four windows).
    pub heading_after_turn_rad: f64,
    /// Huber threshold on the normalised residual. Default 2.
    pub huber_k: f64,
    /// RLS forgetting factor per frame of what the RLS learnt while calibrating
    /// (before a learnt θ is confirmed: two snapshots, [`super::SNAPSHOT_WINDOWS`]
    /// windows of tracking travel each). Default 0.9998: a memory of about 5000
    /// frames (50 s, 50 m). The paper keeps every frame (λ = 1) since θ is
    /// constant, but the first metres are estimated with an uncalibrated array and
    /// their biased contributions would then stay for ever; on the warehouse
    /// forgetting them halves e_θ (10-minute run, random distortions: 1.69 → 0.93
    /// µT). The prior and the frames after are never forgotten: θ is constant, and
    /// with everything forgotten the estimate is the last 50 m's, which follow
    /// their own pose and map errors. On the suite's fine-grained arctic plant
    /// that cost 1.5–3.5 µT of e_θ and twice the field error e_B of keeping them
    /// (worst run 0.32 against 0.28 m; README "What the calibration forgets").
    pub rls_forgetting: f64,
    /// A floor direction whose RMS field gradient over the window is below this is
    /// degenerate, µT/m. Default 1.0. Its readings are left out of the pose update
    /// (odometry carries the pose along it), and the RLS does not forget in such
    /// frames, so directions of θ a flat stretch does not excite keep what was
    /// learnt before it. 0 turns the handling off.
    pub degenerate_gradient_ut_per_m: f64,
    /// The consistency test ([`HealthConfig`]).
    pub health: HealthConfig,
    /// The relocalization when lost ([`RecoveryConfig`]).
    pub recovery: RecoveryConfig,
    /// The test of the window's fit against odometry ([`SlideConfig`]).
    pub slide: SlideConfig,
}

impl RoslacConfig {
    /// Settings from a TOML file with any of the fields (the rest keep their
    /// defaults; an unknown key is an error naming the file and line).
    pub fn from_file(path: &std::path::Path) -> crate::Result<Self> {
        crate::settings::from_checked_toml_file(path, Self::check)
    }

    /// Refuse settings RoSLAC cannot run with, naming the first: a window that
    /// holds nothing, a σ or prior that is not a positive number, a forgetting
    /// factor outside (0, 1], thresholds out of order, a search without
    /// particles.
    pub fn check(&self) -> crate::Result<()> {
        use crate::settings::{require_at_least, require_positive};
        for (name, v) in [
            ("window_m", self.window_m),
            ("window_rad", self.window_rad),
            ("learning_rate", self.learning_rate),
            ("residual_sigma_ut", self.residual_sigma_ut),
            ("prior_xy_m", self.prior_xy_m),
            ("prior_yaw_rad", self.prior_yaw_rad),
            ("prior_c", self.prior_c),
            ("prior_b_ut", self.prior_b_ut),
            ("huber_k", self.huber_k),
            ("rls_forgetting", self.rls_forgetting),
            ("health.degraded_q", self.health.degraded_q),
            ("health.scale_memory_m", self.health.scale_memory_m),
            ("recovery.spread_m", self.recovery.spread_m),
            ("recovery.spread_rad", self.recovery.spread_rad),
            ("recovery.give_up_m", self.recovery.give_up_m),
            ("slide.gate_chi2", self.slide.gate_chi2),
            (
                "recovery.particles_per_m2_rad",
                self.recovery.particles_per_m2_rad,
            ),
        ] {
            require_positive(name, v)?;
        }
        for (name, v) in [
            ("l2", self.l2),
            ("heading_gauge_bound_rad", self.heading_gauge_bound_rad),
            ("heading_after_turn_rad", self.heading_after_turn_rad),
            ("uniform_field_turn_rad", self.uniform_field_turn_rad),
            (
                "degenerate_gradient_ut_per_m",
                self.degenerate_gradient_ut_per_m,
            ),
            ("recovery.attempt_memory_m", self.recovery.attempt_memory_m),
            ("recovery.confirm_m", self.recovery.confirm_m),
            ("slide.odometry_drift", self.slide.odometry_drift),
        ] {
            require_at_least(name, v, 0.0)?;
        }
        require_at_least("health.lost_q", self.health.lost_q, self.health.degraded_q)?;
        if self.rls_forgetting > 1.0 {
            return Err(crate::Error::Invalid {
                what: format!(
                    "rls_forgetting must be at most 1 (1 forgets nothing), got {}",
                    self.rls_forgetting
                ),
            });
        }
        for (name, n) in [
            ("window_samples", self.window_samples),
            ("max_window_frames", self.max_window_frames),
            ("alternations", self.alternations),
            ("recovery.max_particles", self.recovery.max_particles),
        ] {
            if n == 0 {
                return Err(crate::Error::Invalid {
                    what: format!("{name} must be at least 1"),
                });
            }
        }
        if let Some(g2) = self.recovery.outlier_chi2 {
            require_positive("recovery.outlier_chi2", g2)?;
        }
        Ok(())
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
            uniform_field_posterior: false,
            learn_in_uniform_field: false,
            hard_iron_in_uniform_turns: true,
            uniform_field_turn_rad: 0.3,
            residual_sigma_ut: 0.5,
            prior_xy_m: 0.01,
            prior_yaw_rad: 0.003,
            prior_c: 0.15,
            prior_b_ut: 30.0,
            hold_heading_gauge: true,
            heading_gauge_bound_rad: 1f64.to_radians(),
            heading_after_turn_rad: std::f64::consts::FRAC_PI_2,
            huber_k: 2.0,
            rls_forgetting: 0.9998,
            degenerate_gradient_ut_per_m: DEGENERATE_GRADIENT_UT_PER_M,
            health: HealthConfig::default(),
            recovery: RecoveryConfig::default(),
            slide: SlideConfig::default(),
        }
    }
}
