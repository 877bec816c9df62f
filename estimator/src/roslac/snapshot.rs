//! The calibration's RLS post-filter (Eq. 22–25), the step that feeds it a
//! trusted window, and the snapshots a loss rolls back to.

use magsim_msgs::calibration::{regressor, Calibration, M12};
use nalgebra::Vector3;

use super::{Roslac, Sample};
use crate::localizer::{Degeneracy, Planar};
use crate::sensor_model::SensorPrediction;

/// Windows of tracking travel between calibration snapshots (see
/// `Roslac::confirmed`): a loss is declared within a window or two of the drift
/// that causes it, so a snapshot this old predates it.
pub const SNAPSHOT_WINDOWS: f64 = 4.0;

/// The RLS post-filter's state.
#[derive(Clone)]
pub(super) struct RlsState {
    pub(super) a: Vec<M12>,
    pub(super) c: Vec<magsim_msgs::calibration::V12>,
    pub(super) theta: Vec<Calibration>,
    pub(super) early: Vec<(M12, magsim_msgs::calibration::V12)>,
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
        self.post_filter(readings_ut, degeneracy.degenerate());
        self.good = Some((self.pose, odom));
        self.tracked_since_snapshot_m += moved_m;
        if self.tracked_since_snapshot_m >= self.config.window_m * SNAPSHOT_WINDOWS {
            let now = RlsState {
                a: self.rls_a.clone(),
                c: self.rls_c.clone(),
                theta: self.rls.clone(),
                early: self.rls_early.clone(),
            };
            self.confirmed = std::mem::replace(&mut self.pending, now);
            self.tracked_since_snapshot_m = 0.0;
            self.snapshots += 1;
        }
    }

    /// Eq. 22–25: add the current frame to each sensor's least squares at the
    /// optimized pose.
    pub(super) fn post_filter(&mut self, readings: &[Option<Vector3<f64>>], degenerate: bool) {
        let pose = self.pose;
        let calibrating = self.calibrating();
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
            let s2 = self.health.sigma_r_ut().powi(2);
            let weight = s2 / (s2 + map_sigma * map_sigma);
            let hm = regressor(&raw); // Eq. 7
                                      // In a flat stretch the readings excite only some directions of θ;
                                      // forgetting there would let the others decay to the prior.
            let f = if degenerate {
                1.0
            } else {
                self.config.rls_forgetting
            };
            let (da, dc) = (hm.transpose() * hm * weight, hm.transpose() * g * weight);
            // Forgotten are the frames learnt while calibrating, never the prior
            // nor the frames after: see `Roslac::rls_early`.
            let (early_a, early_c) = &mut self.rls_early[i];
            self.rls_a[i] -= *early_a * (1.0 - f);
            self.rls_c[i] -= *early_c * (1.0 - f);
            *early_a *= f;
            *early_c *= f;
            if calibrating {
                *early_a += da;
                *early_c += dc;
            }
            self.rls_a[i] += da;
            self.rls_c[i] += dc;
            let factor = self.rls_a[i].cholesky();
            if let Some(c) = &factor {
                self.rls[i] = Calibration::from_vector(&c.solve(&self.rls_c[i]));
            }
            if self.config.hold_heading_gauge {
                self.gauge.learn_sensor(i, factor.as_ref());
            }
        }
        if self.config.hold_heading_gauge {
            self.gauge
                .hold(&mut self.rls, self.config.heading_gauge_bound_rad);
        }
    }
}
