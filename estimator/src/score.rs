//! Scoring an estimate against the ground truth in the log (paper Eq. 26–27).
//!
//! - ATE: RMSE of the estimated `base_link` positions against the true ones at the
//!   same stamps, in the map frame, both as they are and after the rigid (rotation
//!   plus translation, no scale) alignment that minimises it (Umeyama/Kabsch, as
//!   `evo_ape --align` does).
//! - Calibration error per sensor: e_θ = ‖θ_e − θ_g‖₂ over the twelve parameters with
//!   b in µT (Eq. 27), and separately its C part (dimensionless) and b part (µT).

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// The score, as `magsim score --json` prints it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Score {
    /// ATE in the map frame, no alignment, m.
    pub ate_m: f64,
    /// ATE after rigid alignment, m.
    pub ate_aligned_m: f64,
    /// Mean of the per-sensor e_θ at the end of the run, µT (`null` if the method
    /// does not calibrate).
    pub calib_error_ut: Option<f64>,
    pub calib_error_ut_per_sensor: Option<Vec<f64>>,
    /// ‖C_e − C_g‖_F per sensor.
    pub calib_error_c_per_sensor: Option<Vec<f64>>,
    /// ‖b_e − b_g‖ per sensor, µT.
    pub calib_error_b_ut_per_sensor: Option<Vec<f64>>,
    pub frame_ms_mean: f64,
    pub frame_ms_p99: f64,
    /// Frames scored (estimate stamps with a ground-truth pose).
    pub frames: usize,
    /// Readings missing or not finite, skipped by the estimator.
    pub skipped: u64,
    /// Resets to ground truth (magsim's estimators never reset: 0).
    pub resets: u64,
    /// Largest position error, m.
    pub max_error_m: f64,
}

/// ATE (raw, aligned, max) of matched position pairs (estimate, truth).
pub fn ate(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> (f64, f64, f64) {
    if pairs.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let n = pairs.len() as f64;
    let rmse = |f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>| {
        (pairs
            .iter()
            .map(|(e, g)| (f(e) - g).norm_squared())
            .sum::<f64>()
            / n)
            .sqrt()
    };
    let raw = rmse(&|e| *e);
    let max = pairs
        .iter()
        .map(|(e, g)| (e - g).norm())
        .fold(0.0, f64::max);
    let (r, t) = rigid_alignment(pairs);
    let aligned = rmse(&|e| r * e + t);
    (raw, aligned, max)
}

/// The rotation and translation minimising Σ ‖R e + t − g‖² (Kabsch).
pub fn rigid_alignment(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> (Matrix3<f64>, Vector3<f64>) {
    let n = pairs.len() as f64;
    let me = pairs.iter().map(|(e, _)| e).sum::<Vector3<f64>>() / n;
    let mg = pairs.iter().map(|(_, g)| g).sum::<Vector3<f64>>() / n;
    let cov = pairs
        .iter()
        .map(|(e, g)| (g - mg) * (e - me).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return (Matrix3::identity(), mg - me);
    };
    let mut s = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    (r, mg - r * me)
}

/// e_θ, its C and b parts, per sensor.
pub fn calibration_errors(
    estimated: &[([f64; 9], [f64; 3])],
    truth: &BTreeMap<usize, ([f64; 9], [f64; 3])>,
) -> Option<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let mut total = Vec::new();
    let mut c_part = Vec::new();
    let mut b_part = Vec::new();
    for (i, (c, b)) in estimated.iter().enumerate() {
        let (tc, tb) = truth.get(&i)?;
        let dc: f64 = c.iter().zip(tc).map(|(a, b)| (a - b).powi(2)).sum();
        let db: f64 = b.iter().zip(tb).map(|(a, b)| (a - b).powi(2)).sum();
        total.push((dc + db).sqrt());
        c_part.push(dc.sqrt());
        b_part.push(db.sqrt());
    }
    Some((total, c_part, b_part))
}

/// Mean and 99th percentile.
pub fn mean_p99(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let idx = ((s.len() as f64 * 0.99).ceil() as usize).clamp(1, s.len()) - 1;
    (mean, s[idx])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_recovers_a_rigid_motion() {
        let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.0, 0.3).into_inner();
        let t = Vector3::new(1.0, -2.0, 0.0);
        let pairs: Vec<_> = (0..50)
            .map(|k| {
                let g = Vector3::new(k as f64 * 0.3, (k as f64 * 0.2).sin() * 4.0, 0.1);
                (r.transpose() * (g - t), g)
            })
            .collect();
        let (raw, aligned, _) = ate(&pairs);
        assert!(raw > 0.5 && aligned < 1e-9, "{raw} {aligned}");
    }
}
