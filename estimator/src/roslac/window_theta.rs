//! The window's θ of each sensor (paper Eq. 15–17): the preconditioned descent
//! from the RLS's θ, and the RLS's posterior updated with the window that
//! `RoslacConfig::uniform_field_posterior` uses on a uniform field instead.

use nalgebra::{Matrix3, Vector3};

use magsim_msgs::calibration::Calibration;

use super::window::Sample;
use super::Roslac;
use crate::localizer::Planar;

/// Gradient of ½ Σ ‖C B_raw + b − g‖² / n with respect to C and b (Eq. 17 without
/// the regularisation).
pub fn calibration_gradient(
    theta: &Calibration,
    raw_ut: &[Vector3<f64>],
    targets_ut: &[Vector3<f64>],
) -> (Matrix3<f64>, Vector3<f64>) {
    let n = raw_ut.len().max(1) as f64;
    let (mut grad_c, mut grad_b) = (Matrix3::zeros(), Vector3::zeros());
    for (b, g) in raw_ut.iter().zip(targets_ut) {
        let r = theta.apply(b) - g;
        grad_c += r * b.transpose();
        grad_b += r;
    }
    (grad_c / n, grad_b / n)
}

impl Roslac {
    /// Eq. 15–17: preconditioned mini-batch descent of one sensor's θ on the window.
    pub(super) fn descend(&self, theta: &mut Calibration, samples: &[Sample], pose: &Planar) {
        if samples.is_empty() {
            return;
        }
        let targets: Vec<Vector3<f64>> = samples
            .iter()
            .map(|s| self.predict(pose, s).field_ut)
            .collect();
        let n = samples.len() as f64;
        let b2 = samples.iter().map(|s| s.raw_ut.norm_squared()).sum::<f64>() / n / 3.0;
        let raw: Vec<Vector3<f64>> = samples.iter().map(|s| s.raw_ut).collect();
        for _ in 0..self.config.sgd_iterations {
            let (mut grad_c, grad_b) = calibration_gradient(theta, &raw, &targets);
            grad_c += (theta.c - Matrix3::identity()) * (self.config.l2 * b2);
            theta.c -= grad_c * (self.config.learning_rate / (b2 * 3.0).max(1e-9));
            theta.b_ut -= grad_b * self.config.learning_rate;
        }
    }

    /// Sensor `i`'s θ on the window: the RLS's posterior (its θ, held to the
    /// gauge, in its information) updated with the window's samples at `pose`,
    /// weighted as the RLS weighs a frame ([`Roslac::rls_part`]). Once the RLS has learnt from many
    /// frames the window moves θ little, so a uniform window's common offset
    /// is left for the heading to explain; while the RLS is still at its prior
    /// the window's samples decide, as the descent's would.
    pub(super) fn window_posterior(
        &self,
        i: usize,
        samples: &[Sample],
        pose: &Planar,
    ) -> Calibration {
        let theta = self.rls[i].vector();
        let mut a = self.rls_a[i];
        let mut c = a * theta;
        for s in samples {
            let part = self.rls_part(s, pose);
            a += part.a;
            c += part.c;
        }
        a.cholesky()
            .map(|f| Calibration::from_vector(&f.solve(&c)))
            .unwrap_or(self.rls[i])
    }
}
