//! Scoring θ: e_θ per sensor against the truth (paper Eq. 27), and e_θ up to the
//! one rotation of the array no reading can fix.

use std::collections::BTreeMap;

use magsim_msgs as msgs;
use msgs::Calibration;
use nalgebra::Matrix3;

use crate::error::{Error, Result};

/// e_θ and its parts per sensor, each paired with the truth by frame id.
pub fn calibration_errors(
    estimated: &[(String, Calibration)],
    truth: &BTreeMap<String, Calibration>,
) -> Result<Vec<msgs::calibration::ThetaError>> {
    estimated
        .iter()
        .map(|(frame, theta)| {
            truth
                .get(frame)
                .map(|g| theta.error_to(g))
                .ok_or_else(|| Error::Invalid {
                    what: format!("the log has no true calibration of sensor {frame}"),
                })
        })
        .collect()
}

/// What each sensor's θ error does to this run's own readings, µT: the RMS over
/// the log's raw readings B_raw of ‖θ_e(B_raw) − θ_g(B_raw)‖ = ‖δC B_raw + δb‖,
/// from their moments Σ x xᵀ (x = (B_raw, 1), [`crate::log::Truth::reading_moments`]):
/// √(tr(δΘ M δΘᵀ) / n) with δΘ = [C_e − C_g | b_e − b_g].
///
/// e_θ weighs every direction of θ alike, including those the run never excited:
/// on a level robot the raw field's vertical component hardly changes, so a C
/// column error u on it and a bias error −B_z u give the same readings, and no
/// estimator can tell them apart there ([`crate::observability`]; README "Scoring
/// calibration: e_θ and e_B"). This error is zero along such directions and is
/// the calibrated field's error on the readings the run had; with a drifting θ,
/// that of the θ scored (the estimate's instant's) on all of them. `None` if a
/// sensor has no truth or no readings.
pub fn calibration_field_errors(
    estimated: &[(String, Calibration)],
    truth: &BTreeMap<String, Calibration>,
    moments: &BTreeMap<String, nalgebra::Matrix4<f64>>,
) -> Option<Vec<f64>> {
    estimated
        .iter()
        .map(|(frame, theta)| {
            let (g, m) = (truth.get(frame)?, moments.get(frame)?);
            let n = m[(3, 3)];
            if n.is_nan() || n <= 0.0 {
                return None;
            }
            let mut d = nalgebra::Matrix3x4::zeros();
            d.fixed_view_mut::<3, 3>(0, 0).copy_from(&(theta.c - g.c));
            d.set_column(3, &(theta.b_ut - g.b_ut));
            Some(((d * m * d.transpose()).trace() / n).max(0.0).sqrt())
        })
        .collect()
}

/// The mean e_θ over the sensors after the common base-z rotation α of the
/// estimate that minimises Σ e_θ², and α (rad). e_θ² is ‖[C_e | b_e] −
/// [C_g | b_g]‖²_F, unchanged by expressing both in `base_link` (X_i = R_i
/// [C_e | b_e], Y_i likewise), so α maximises tr(R_z(α) Σ X_i Y_iᵀ): α =
/// atan2(S₀₁ − S₁₀, S₀₀ + S₁₁). `None` if a sensor has no truth or no mounting.
pub fn aligned_calibration_error(
    estimated: &[(String, Calibration)],
    truth: &BTreeMap<String, Calibration>,
    mountings: &BTreeMap<String, Matrix3<f64>>,
) -> Option<(f64, f64)> {
    let in_base = |r: &Matrix3<f64>, c: &Calibration| -> nalgebra::Matrix3x4<f64> {
        let mut m = nalgebra::Matrix3x4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(r * c.c));
        m.set_column(3, &(r * c.b_ut));
        m
    };
    let mut s = Matrix3::zeros();
    let mut sensors = Vec::new();
    for (frame, theta) in estimated {
        let (g, r) = (truth.get(frame)?, mountings.get(frame)?);
        s += in_base(r, theta) * in_base(r, g).transpose();
        sensors.push((theta, g, r));
    }
    if sensors.is_empty() {
        return None;
    }
    let alpha = (s[(0, 1)] - s[(1, 0)]).atan2(s[(0, 0)] + s[(1, 1)]);
    let turn = crate::localizer::rot_z(alpha);
    let mean = sensors
        .iter()
        .map(|(theta, g, r)| {
            let q = r.transpose() * turn * *r;
            Calibration {
                c: q * theta.c,
                b_ut: q * theta.b_ut,
            }
            .error_to(g)
            .total_ut
        })
        .sum::<f64>()
        / sensors.len() as f64;
    Some((mean, alpha))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// An estimate whose every sensor is the truth turned by 2° about base z
    /// (any mounting) scores e_θ > 0 but aligned e_θ 0 at −2°; a bias error
    /// is not aligned away.
    #[test]
    fn a_common_heading_rotation_of_theta_is_aligned_away() {
        let (s, c) = 0.4f64.sin_cos();
        let tilted = Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c);
        let mountings: BTreeMap<String, Matrix3<f64>> = [
            ("mag_0".to_string(), Matrix3::identity()),
            ("mag_1".to_string(), tilted),
        ]
        .into();
        let truth: BTreeMap<String, Calibration> = mountings
            .keys()
            .map(|k| {
                let c = Matrix3::new(1.05, 0.02, 0.0, -0.03, 0.97, 0.01, 0.0, 0.02, 1.02);
                (
                    k.clone(),
                    Calibration {
                        c,
                        b_ut: Vector3::new(12.0, -8.0, 5.0),
                    },
                )
            })
            .collect();
        let turn = crate::localizer::rot_z(2f64.to_radians());
        let estimated: Vec<(String, Calibration)> = truth
            .iter()
            .map(|(k, g)| {
                let r = mountings[k];
                let q = r.transpose() * turn * r;
                (
                    k.clone(),
                    Calibration {
                        c: q * g.c,
                        b_ut: q * g.b_ut,
                    },
                )
            })
            .collect();
        let raw = calibration_errors(&estimated, &truth).unwrap();
        assert!(raw.iter().all(|e| e.total_ut > 0.4));
        let (aligned, alpha) = aligned_calibration_error(&estimated, &truth, &mountings).unwrap();
        assert!(aligned < 1e-9, "aligned e_θ {aligned}");
        assert!(
            (alpha.to_degrees() + 2.0).abs() < 1e-9,
            "α {}",
            alpha.to_degrees()
        );
        let mut biased = estimated.clone();
        biased[0].1.b_ut.x += 3.0;
        let (aligned, _) = aligned_calibration_error(&biased, &truth, &mountings).unwrap();
        assert!(aligned > 1.0, "aligned e_θ {aligned}");
        let no_mounting: BTreeMap<String, Matrix3<f64>> = BTreeMap::new();
        assert!(aligned_calibration_error(&estimated, &truth, &no_mounting).is_none());
    }

    /// Readings of a level sensor turning in a uniform field: the horizontal
    /// part sweeps a circle, the vertical stays −40 µT. A θ error along the
    /// direction those readings cannot see (a C column error u on z with a bias
    /// error 40 u) has e_θ > 1 µT and no field error; a bias error of 3 µT is
    /// 3 µT in both.
    #[test]
    fn the_field_error_ignores_what_the_readings_did_not_excite() {
        let mut m = nalgebra::Matrix4::zeros();
        for k in 0..360 {
            let a = (k as f64).to_radians();
            let x = nalgebra::Vector4::new(20.0 * a.cos(), 20.0 * a.sin(), -40.0, 1.0);
            m += x * x.transpose();
        }
        let moments = BTreeMap::from([("mag_0".to_string(), m)]);
        let truth_theta = Calibration {
            c: Matrix3::new(1.05, 0.02, 0.0, -0.03, 0.97, 0.01, 0.0, 0.02, 1.02),
            b_ut: Vector3::new(12.0, -8.0, 5.0),
        };
        let truth = BTreeMap::from([("mag_0".to_string(), truth_theta)]);
        let u = Vector3::new(0.03, -0.02, 0.04);
        let mut unseen = truth_theta;
        unseen.c.set_column(2, &(truth_theta.c.column(2) + u));
        unseen.b_ut += u * 40.0;
        let estimated = vec![("mag_0".to_string(), unseen)];
        assert!(calibration_errors(&estimated, &truth).unwrap()[0].total_ut > 1.0);
        let field = calibration_field_errors(&estimated, &truth, &moments).unwrap();
        // Zero up to the rounding of the moments' sum (terms of ~|B_raw|² n).
        assert!(field[0] < 1e-6, "field error {}", field[0]);
        let mut biased = truth_theta;
        biased.b_ut.y += 3.0;
        let estimated = vec![("mag_0".to_string(), biased)];
        let field = calibration_field_errors(&estimated, &truth, &moments).unwrap();
        assert!((field[0] - 3.0).abs() < 1e-9, "field error {}", field[0]);
        let none = BTreeMap::new();
        assert!(calibration_field_errors(&estimated, &truth, &none).is_none());
    }
}
