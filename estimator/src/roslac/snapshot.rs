//! The calibration snapshots a loss rolls back to, and the step that feeds a
//! trusted window to the RLS and takes them.

use magsim_msgs::calibration::{Calibration, M12};
use nalgebra::Vector3;

use super::Roslac;
use crate::localizer::{Degeneracy, Planar};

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
            };
            self.confirmed = std::mem::replace(&mut self.pending, now);
            self.tracked_since_snapshot_m = 0.0;
            self.snapshots += 1;
        }
    }
}
