//! Holding the heading gauge: keep the array's mean rotation about the base's z
//! axis within a bound of the mounting (C = I; a pre-calibration has already
//! been applied to the readings, so its mounting stays as it was).
//!
//! Rotating every sensor's calibrated output by one angle about base z changes
//! the readings exactly as a heading error does, in any field, up to the lever
//! arms' small share: from the readings alone the heading and that common
//! rotation are one unknown, fixed only by the start pose and odometry. Left
//! free, map errors and the early, uncalibrated windows move θ along it and the
//! heading follows (on the suite's arctic plant, 4–19° within two minutes, and
//! 1 m off). The extrinsics state the mounting, so the calibration may turn the
//! array only as far as real misalignments go (`heading_gauge_bound_rad`), and a
//! window's descent, which cannot tell the two apart at all, not at all.
//! Each sensor's base-z rotation ω_i = ½(M₁₀ − M₀₁), M = R_i C_i R_iᵀ (R_i its
//! rotation in `base_link`), is linear in θ_i: ω_i = g_iᵀ θ_i. θ is moved to
//! a mean rotation ω* least-squares in each sensor's information `a_i` (the
//! RLS's): θ_i − a_i⁻¹ g_i λ, λ = (Σ g_iᵀ θ_i − n ω*) / Σ g_iᵀ a_i⁻¹ g_i, so the
//! move goes where the data constrain θ least. (A rigid turn of every
//! sensor instead fights what the data do fix: each frame the RLS turns back and
//! the heading runs away, 4–16 m off on the warehouse.)

use magsim_msgs::calibration::{Calibration, M12, V12};
use nalgebra::{Cholesky, Const, Matrix3};

/// The gauge's row g_i of every sensor and its move a_i⁻¹ g_i in the current
/// information (`None` where that is singular).
#[derive(Clone, Debug)]
pub struct HeadingGauge {
    rows: Vec<V12>,
    moves: Vec<Option<V12>>,
    /// Σ g_iᵀ a_i⁻¹ g_i.
    spread: f64,
}

impl HeadingGauge {
    /// For sensors of rotations `rotations` in `base_link`; it holds nothing
    /// until it has learnt their θ's information or covariance.
    pub fn new(rotations: &[Matrix3<f64>]) -> Self {
        Self {
            rows: rotations.iter().map(row).collect(),
            moves: vec![None; rotations.len()],
            spread: 0.0,
        }
    }

    /// The moves in a new information of every sensor.
    pub fn learn(&mut self, information: &[M12]) {
        for (i, a) in information.iter().enumerate() {
            self.moves[i] = a.cholesky().map(|c| c.solve(&self.rows[i]));
        }
        self.spread = self.spread_of_moves();
    }

    /// Sensor `i`'s move from the Cholesky factor of its new information (`None`
    /// if singular): the RLS has just factored it to solve for θ.
    pub fn learn_sensor(&mut self, i: usize, factor: Option<&Cholesky<f64, Const<12>>>) {
        self.moves[i] = factor.map(|c| c.solve(&self.rows[i]));
        self.spread = self.spread_of_moves();
    }

    /// The moves in a covariance (a Kalman filter's: a_i⁻¹ = P_i).
    pub fn learn_covariance(&mut self, covariance: &[M12]) {
        for (i, p) in covariance.iter().enumerate() {
            self.moves[i] = Some(p * self.rows[i]);
        }
        self.spread = self.spread_of_moves();
    }

    /// Σ g_iᵀ a_i⁻¹ g_i.
    fn spread_of_moves(&self) -> f64 {
        self.rows
            .iter()
            .zip(&self.moves)
            .filter_map(|(g, m)| m.map(|m| g.dot(&m)))
            .sum()
    }

    /// The mean base-z rotation of `calib`, rad (small-angle).
    pub fn rotation(&self, calib: &[Calibration]) -> f64 {
        let thetas: Vec<V12> = calib.iter().map(Calibration::vector).collect();
        self.mean_rotation(&thetas)
    }

    fn mean_rotation(&self, thetas: &[V12]) -> f64 {
        let sum: f64 = self.rows.iter().zip(thetas).map(|(g, t)| g.dot(t)).sum();
        sum / self.rows.len().max(1) as f64
    }

    /// `calib` moved, least-squares in the information, to within `bound_rad`
    /// of the mounting (0: onto it).
    pub fn hold(&self, calib: &mut [Calibration], bound_rad: f64) {
        let omega = self.rotation(calib);
        self.hold_at(calib, omega.clamp(-bound_rad, bound_rad));
    }

    /// `calib` moved, least-squares in the information, to the mean rotation
    /// `target_rad`.
    pub fn hold_at(&self, calib: &mut [Calibration], target_rad: f64) {
        let mut thetas: Vec<V12> = calib.iter().map(Calibration::vector).collect();
        self.move_to(&mut thetas, target_rad);
        for (c, t) in calib.iter_mut().zip(&thetas) {
            *c = Calibration::from_vector(t);
        }
    }

    /// [`HeadingGauge::hold`] on θ vectors (a Kalman filter's means, one per
    /// sensor), without going through [`Calibration`].
    pub fn hold_vectors(&self, thetas: &mut [V12], bound_rad: f64) {
        let omega = self.mean_rotation(thetas);
        self.move_to(thetas, omega.clamp(-bound_rad, bound_rad));
    }

    fn move_to(&self, thetas: &mut [V12], target_rad: f64) {
        if self.spread <= 0.0 {
            return;
        }
        let excess = self.mean_rotation(thetas) - target_rad;
        if excess == 0.0 {
            return;
        }
        let lambda = excess * self.rows.len() as f64 / self.spread;
        for (t, m) in thetas.iter_mut().zip(&self.moves) {
            if let Some(m) = m {
                *t -= m * lambda;
            }
        }
    }
}

/// g with ω = gᵀ θ for a sensor of rotation `r` in `base_link`: ω = ½(M₁₀ − M₀₁)
/// of M = r C rᵀ, θ's twelve numbers being the rows of C, then b.
fn row(r: &Matrix3<f64>) -> V12 {
    let mut g = V12::zeros();
    for j in 0..3 {
        for k in 0..3 {
            g[3 * j + k] = 0.5 * (r[(1, j)] * r[(0, k)] - r[(0, j)] * r[(1, k)]);
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localizer::rot_z;

    fn rx(a: f64) -> Matrix3<f64> {
        let (s, c) = a.sin_cos();
        Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
    }

    /// Every sensor's output turned by one angle about base z is measured as
    /// that angle, whatever the mounting, and held back to zero; a change that
    /// does not turn the array (a scale, a bias) is left alone.
    #[test]
    fn a_common_base_z_rotation_is_measured_and_removed() {
        let rotations = [
            Matrix3::identity(),
            rx(std::f64::consts::FRAC_PI_2),
            rot_z(0.7) * rx(0.3),
        ];
        let mut gauge = HeadingGauge::new(&rotations);
        gauge.learn(&[M12::identity(); 3]);
        let turn = 0.01;
        let mut calib: Vec<Calibration> = rotations
            .iter()
            .map(|r| Calibration {
                c: r.transpose() * rot_z(turn) * r,
                b_ut: nalgebra::Vector3::new(5.0, -3.0, 2.0),
            })
            .collect();
        assert!((gauge.rotation(&calib) - turn.sin()).abs() < 1e-12);
        let mut bounded = calib.clone();
        gauge.hold(&mut bounded, 0.004);
        assert!((gauge.rotation(&bounded) - 0.004).abs() < 1e-12);
        gauge.hold(&mut calib, 0.0);
        assert!(gauge.rotation(&calib).abs() < 1e-12);
        let mut plain = vec![
            Calibration {
                c: Matrix3::from_diagonal(&nalgebra::Vector3::new(1.1, 0.9, 1.05)),
                b_ut: nalgebra::Vector3::new(20.0, 0.0, -7.0),
            };
            3
        ];
        let before = plain.clone();
        gauge.hold(&mut plain, 0.0);
        for (a, b) in plain.iter().zip(&before) {
            assert!(a.error_to(b).total_ut < 1e-12);
        }
    }
}
