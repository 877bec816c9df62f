//! The calibration's RLS post-filter (Eq. 22–25), the step that feeds it a
//! trusted window, and the snapshots a loss rolls back to.

use magsim_msgs::calibration::{regressor, Calibration, M12, V12};
use nalgebra::{Matrix3, Vector3};

use super::{Roslac, Sample};
use crate::localizer::{Degeneracy, Planar};
use crate::reading_on_map::ReadingOnMap;
use crate::sensor_model::SensorPrediction;

/// Windows of tracking travel between calibration snapshots (see
/// `Roslac::confirmed`): a loss is declared within a window or two of the drift
/// that causes it, so a snapshot this old predates it.
pub const SNAPSHOT_WINDOWS: f64 = 4.0;

/// How many of the prior's σ (`prior_c`, `prior_b_ut`) a reported θ's entries
/// may stand from (I, 0): 4, so that no real sensor's is refused (at the
/// defaults ±0.6 on C's entries, where real scale and cross-axis errors are
/// some per cent to 15 %, and ±120 µT of hard iron, four times a chassis's and
/// motors' tens of µT; the generator's random distortions stay within 1 σ).
pub const REPORTED_WITHIN_PRIOR_SIGMAS: f64 = 4.0;

/// The RLS post-filter's state.
#[derive(Clone)]
pub(super) struct RlsState {
    pub(super) a: Vec<M12>,
    pub(super) c: Vec<V12>,
    pub(super) theta: Vec<Calibration>,
    pub(super) on_map: Vec<ReadingOnMap>,
    pub(super) early: Vec<RlsPart>,
}

impl RlsState {
    /// `n` sensors at the prior θ = (I, 0) of information `prior` per entry.
    pub(super) fn prior(prior: &V12, n: usize) -> Self {
        let a = M12::from_diagonal(prior);
        Self {
            a: vec![a; n],
            c: vec![a * Calibration::identity().vector(); n],
            theta: vec![Calibration::identity(); n],
            on_map: vec![Default::default(); n],
            early: vec![RlsPart::default(); n],
        }
    }
}

/// A part of one sensor's RLS sums: information and its right-hand side, and
/// the same samples as a regression of the reading on the map's field, from
/// which θ is reported.
#[derive(Clone, Default)]
pub(super) struct RlsPart {
    pub(super) a: M12,
    pub(super) c: V12,
    pub(super) on_map: ReadingOnMap,
}

impl RlsPart {
    pub(super) fn add(&mut self, other: &RlsPart) {
        self.a += other.a;
        self.c += other.c;
        self.on_map.add_sums(&other.on_map);
    }

    fn scale(&mut self, f: f64) {
        self.a *= f;
        self.c *= f;
        self.on_map.scale(f);
    }
}

impl Roslac {
    /// A window trusted for the calibration: the RLS post-filter (Eq. 22–25), the
    /// pose kept as the last good one, and the snapshots' travel.
    pub(super) fn feed_calibration(
        &mut self,
        readings_ut: &[Option<Vector3<f64>>],
        degeneracy: &Degeneracy,
        odom: Planar,
        moved_m: f64,
    ) {
        // With `learn_in_uniform_field` off, a uniform window does not teach θ;
        // with `hard_iron_in_uniform_turns`, while odometry turns there it
        // teaches b's part in the floor's plane alone.
        if self.config.learn_in_uniform_field || !degeneracy.uniform() {
            self.post_filter(readings_ut, degeneracy.degenerate(), None);
        } else if self.config.hard_iron_in_uniform_turns {
            let (turned, frames) = self
                .history
                .window_turn(&odom, self.travelled_m, &self.config);
            if turned >= self.config.window_rad / 2.0 {
                self.post_filter(readings_ut, true, Some(frames as f64));
            }
        }
        self.good = Some((self.pose, odom));
        self.tracked_since_snapshot_m += moved_m;
        if self.tracked_since_snapshot_m >= self.config.window_m * SNAPSHOT_WINDOWS {
            let now = RlsState {
                a: self.rls_a.clone(),
                c: self.rls_c.clone(),
                theta: self.rls.clone(),
                on_map: self.rls_on_map.clone(),
                early: self.rls_early.clone(),
            };
            self.confirmed = std::mem::replace(&mut self.pending, now);
            self.tracked_since_snapshot_m = 0.0;
            self.snapshots += 1;
        }
    }

    /// Put the RLS back to `state` (a snapshot, or the prior).
    pub(super) fn restore(&mut self, state: RlsState) {
        let RlsState {
            a,
            c,
            theta,
            on_map,
            early,
        } = state;
        (
            self.rls_a,
            self.rls_c,
            self.rls,
            self.rls_on_map,
            self.rls_early,
        ) = (a, c, theta, on_map, early);
        self.gauge.learn(&self.rls_a);
        self.refresh_reported();
    }

    /// Solve [`Roslac::reported`] again: after the RLS has changed (a frame
    /// added, a snapshot restored), not every frame.
    pub(super) fn refresh_reported(&mut self) {
        self.reported = self.reported();
    }

    /// The θ RoSLAC reports: the RLS's frames solved as a regression of the
    /// reading on the map's field ([`crate::reading_on_map`]), which neither
    /// the readings' noise nor a GP map's own error shrinks, with the RLS's
    /// prior, held to the heading gauge as the RLS's own θ is (the RLS's θ
    /// where that system is singular). The windows keep starting from the
    /// RLS's own θ: reported only, the poses are the same to the bit. Measured
    /// (README "θ by regressing the reading on the map"), against the θ of the
    /// RLS's normal equations with the readings' noise taken out: the suite's
    /// median e_θ 2.69 / 2.74 → 2.25 / 2.28 µT (raw / p-cal), its worst 9.4 →
    /// 4.6 µT.
    ///
    /// A θ of that regression beyond the prior's range of real soft and hard
    /// iron ([`REPORTED_WITHIN_PRIOR_SIGMAS`]) gives way to the RLS's own, whose
    /// prior bounds it: at poses that fit the wrong place the reading no longer
    /// follows the map, the regression's slope A falls toward 0 and C = A⁻¹
    /// grows without bound (unseen plant s303, lost unnoticed: C_zz 10, b_z
    /// 221 µT), where the map on the reading shrinks C toward its prior instead.
    pub(super) fn reported(&self) -> Vec<Calibration> {
        let (prior_c, prior_b) = (self.rls_prior[0], self.rls_prior[9]);
        let mut calib: Vec<Calibration> = (0..self.rls.len())
            .map(|i| {
                self.rls_on_map[i]
                    .solve(prior_c, prior_b)
                    .filter(|theta| self.within_prior(theta))
                    .unwrap_or(self.rls[i])
            })
            .collect();
        if self.config.hold_heading_gauge {
            self.gauge
                .hold(&mut calib, self.config.heading_gauge_bound_rad);
        }
        calib
    }

    /// Whether θ lies within [`REPORTED_WITHIN_PRIOR_SIGMAS`] prior σ of (I, 0)
    /// on every entry (`prior_c`, `prior_b_ut`).
    fn within_prior(&self, theta: &Calibration) -> bool {
        let k = REPORTED_WITHIN_PRIOR_SIGMAS;
        (theta.c - Matrix3::identity()).amax() <= k * self.config.prior_c
            && theta.b_ut.amax() <= k * self.config.prior_b_ut
    }

    /// A sample's weight in the RLS: σ_r² / (σ_r² + `extra_var_ut2`), the
    /// variance its target has beyond the reading scale σ_r.
    fn rls_weight(&self, extra_var_ut2: f64) -> f64 {
        let s2 = self.health.sigma_r_ut().powi(2);
        s2 / (s2 + extra_var_ut2)
    }

    /// Sample `s`'s part of its sensor's RLS sums at `pose` (Eq. 7–8) and of
    /// its reading-on-map sums, each weighed by σ_r² / (σ_r² + the map's σ²), so
    /// that samples where the map is unsure teach the calibration little.
    pub(super) fn rls_part(&self, s: &Sample, pose: &Planar) -> RlsPart {
        let SensorPrediction {
            field_ut: g,
            map_sigma_ut: map_sigma,
            ..
        } = self.predict(pose, s);
        let weight = self.rls_weight(map_sigma * map_sigma);
        let hm = regressor(&s.raw_ut);
        let mut on_map = ReadingOnMap::default();
        on_map.add(&s.raw_ut, &g, weight);
        RlsPart {
            a: hm.transpose() * hm * weight,
            c: hm.transpose() * g * weight,
            on_map,
        }
    }

    /// Sample `s`'s part of sensor `i`'s RLS sums at `pose` as a measurement of
    /// b's part in the floor's plane alone, C at the RLS's: P b = P (g − C·raw),
    /// P the projection onto the base's horizontal in the sensor's frame. A
    /// turn on a uniform field turns only the field's horizontal part; along
    /// the vertical, b and C's column for the constant vertical field are one
    /// unknown (planar motion does not tell them apart), and a b learnt there
    /// would pin that direction to whatever error the target has (unseen plant
    /// s304: C_zz 0.2–0.6 off). Weighed by σ_r² over σ_r² + the map's σ² + what
    /// the RLS does not know of C times the reading (C's covariance in the
    /// RLS's information, mean over the axes), so that while C is still the
    /// prior's the frames that teach C and b together decide; that last part
    /// is one error for all of the window's `window_frames` frames (the same
    /// C), so it counts once per window, not once per frame (counted per
    /// frame the suite's arctic plant's worst run was 0.294 m, now 0.255 m).
    /// It adds nothing to the reading-on-map sums (C is not held there), so
    /// the θ reported is what the frames that teach C and b together say.
    pub(super) fn hard_iron_part(
        &self,
        i: usize,
        s: &Sample,
        pose: &Planar,
        window_frames: f64,
    ) -> RlsPart {
        let SensorPrediction {
            field_ut: g,
            map_sigma_ut: map_sigma,
            ..
        } = self.predict(pose, s);
        let mut part = RlsPart::default();
        let Some(cov) = self.rls_a[i].cholesky().map(|c| c.inverse()) else {
            return part;
        };
        let s2 = self.health.sigma_r_ut().powi(2);
        let c_var = (0..3)
            .map(|k| {
                let c_block = cov.fixed_view::<3, 3>(3 * k, 3 * k);
                s2 * (s.raw_ut.transpose() * c_block * s.raw_ut)[0]
            })
            .sum::<f64>()
            / 3.0;
        let weight = self.rls_weight(map_sigma * map_sigma + c_var * window_frames.max(1.0));
        let r = self.extrinsics[i].0;
        let horizontal = r.transpose() * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0)) * r;
        let target = horizontal * (g - self.rls[i].c * s.raw_ut);
        part.a
            .fixed_view_mut::<3, 3>(9, 9)
            .copy_from(&(horizontal * weight));
        part.c.fixed_rows_mut::<3>(9).copy_from(&(target * weight));
        part
    }

    /// Eq. 22–25: add the current frame to each sensor's least squares at the
    /// optimized pose; with `hard_iron_only` (the window's frames), as a
    /// measurement of b's part in the floor's plane alone
    /// ([`Roslac::hard_iron_part`]).
    pub(super) fn post_filter(
        &mut self,
        readings: &[Option<Vector3<f64>>],
        degenerate: bool,
        hard_iron_only: Option<f64>,
    ) {
        let pose = self.pose;
        let calibrating = self.calibrating();
        for (i, reading) in readings.iter().enumerate().take(self.extrinsics.len()) {
            let Some(raw) = *reading else { continue };
            let (r_m, p_m) = self.extrinsics[i];
            let s = Sample {
                r_in_base: r_m,
                p_in_base: p_m,
                raw_ut: raw,
            };
            let part = match hard_iron_only {
                Some(frames) => self.hard_iron_part(i, &s, &pose, frames),
                None => self.rls_part(&s, &pose),
            };
            // In a flat stretch the readings excite only some directions of θ;
            // forgetting there would let the others decay to the prior.
            let f = if degenerate {
                1.0
            } else {
                self.config.rls_forgetting
            };
            // Forgotten are the frames learnt while calibrating, never the prior
            // nor the frames after: see `Roslac::rls_early`.
            let early = &mut self.rls_early[i];
            self.rls_a[i] -= early.a * (1.0 - f);
            self.rls_c[i] -= early.c * (1.0 - f);
            self.rls_on_map[i].sub_scaled(&early.on_map, 1.0 - f);
            early.scale(f);
            self.add_to_rls(i, &part, calibrating);
        }
        self.hold_and_report();
    }

    /// Add sensor `i`'s sums `part` to its RLS (and to what it forgets, while
    /// `calibrating`) and solve for its θ.
    fn add_to_rls(&mut self, i: usize, part: &RlsPart, calibrating: bool) {
        if calibrating {
            self.rls_early[i].add(part);
        }
        self.rls_a[i] += part.a;
        self.rls_c[i] += part.c;
        self.rls_on_map[i].add_sums(&part.on_map);
        let factor = self.rls_a[i].cholesky();
        if let Some(c) = &factor {
            self.rls[i] = Calibration::from_vector(&c.solve(&self.rls_c[i]));
        }
        if self.config.hold_heading_gauge {
            self.gauge.learn_sensor(i, factor.as_ref());
        }
    }

    /// The RLS's θ held to the heading gauge, and the θ reported from it.
    fn hold_and_report(&mut self) {
        if self.config.hold_heading_gauge {
            self.gauge
                .hold(&mut self.rls, self.config.heading_gauge_bound_rad);
        }
        self.refresh_reported();
    }

    /// Add each sensor's sums `parts` to its RLS (a search's frames along the
    /// trajectory it handed over, [`super::recovery`]), as tracking frames
    /// would be, without forgetting.
    pub(super) fn learn(&mut self, parts: &[RlsPart]) {
        let calibrating = self.calibrating();
        for (i, part) in parts.iter().enumerate() {
            self.add_to_rls(i, part, calibrating);
        }
        self.hold_and_report();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::GridMap;
    use crate::roslac::RoslacConfig;

    /// At poses that fit the wrong place the reading stops following the map:
    /// here it moves by a tenth of the map's field, so the reading-on-map slope
    /// is 0.1 and its C ≈ 10 I, b_z ≈ 360 µT. The θ reported is the RLS's,
    /// within the prior's range.
    #[test]
    fn a_reading_that_stops_following_the_map_does_not_report_a_runaway_gain() {
        let mean = Vector3::new(10.0, 0.0, -40.0);
        let map = GridMap::sample([0.0, 0.0], 0.5, 4, 4, vec![0.2], "flat", |_| mean.into());
        let one_sensor = vec![(Matrix3::identity(), Vector3::zeros())];
        let start = Planar::new(0.5, 0.5, 0.0);
        let mut roslac = Roslac::new(RoslacConfig::default(), map, one_sensor, start, 0.12);
        for k in 0..2000 {
            let t = k as f64;
            let wave = Vector3::new((0.37 * t).sin(), (0.91 * t).cos(), (1.3 * t).sin()) * 5.0;
            roslac.rls_on_map[0].add(&(mean + wave * 0.1), &(mean + wave), 1.0);
        }
        let (prior_c, prior_b) = (roslac.rls_prior[0], roslac.rls_prior[9]);
        let own = roslac.rls_on_map[0].solve(prior_c, prior_b).unwrap();
        assert!(own.c[(2, 2)] > 5.0 && own.b_ut.z > 200.0, "{own:?}");
        let reported = &roslac.reported()[0];
        let k = REPORTED_WITHIN_PRIOR_SIGMAS;
        assert!(
            (reported.c - Matrix3::identity()).amax() <= k * 0.15,
            "{reported:?}"
        );
        assert!(reported.b_ut.amax() <= k * 30.0, "{reported:?}");
    }
}
