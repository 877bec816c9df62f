//! θ by regressing the raw reading on the map's field, not the map's field on
//! the reading.
//!
//! Eq. 7–8 fit the map's field f̂ = C r + b to the raw readings r. A map made by
//! regression (magsim's GP, any smoother) is a conditional mean: the true field
//! is f = f̂ + e with an error e that does not correlate with f̂, but does with
//! r, which measures f. The map's field then varies less than the field the
//! readings saw, and f̂ on r has its slope shrunk by Var f̂ / Var f along each
//! direction: on the suite's parking deck (12 µT of steel, a GP from a 0.8 m
//! survey) p-cal's C_zz came out 0.047 low on average, b_z taking the rest of a
//! 52 µT vertical field (2.5 µT). Taking the map's σ² out as an error of the
//! regressor helped where the GP's σ was right and overshot where it was not
//! (README "The readings' noise out of the filters' θ").
//!
//! Turned around, r = A f̂ + c + (A e + n) with A = C⁻¹ and c = −C⁻¹ b: the
//! regressor is the map's field, whose error e does not correlate with it (a
//! Berkson error, which leaves least squares unbiased), and the reading's noise
//! n is in the target, where it biases nothing either; neither the map's σ nor
//! the noise's needs to be known. What is left biases it the other way: an error
//! of the map's value that is its own (an interpolation's, the pose's through
//! the field's gradient) shrinks A and so inflates C. Measured with p-cal on the
//! calibration drives of the suite and the eight unseen worlds (README "θ by
//! regressing the reading on the map"), its θ was the better on 27 of 28 cells
//! (mean e_θ 0.15–2.6 µT against 0.17–3.6 µT), C_zz's mean error −0.036 to
//! +0.044 against −0.053 to −0.006.
//!
//! The sums are one 4 × 4 system shared by the three rows of A (regressor
//! (f̂, 1)), and the prior is the physical one RoSLAC and RBPF state on θ,
//! carried over to (A, c) as it stands (A near I as C is, c near −b): σ 0.15 on
//! an A entry and 30 µT on a c entry ([`crate::roslac::RoslacConfig::prior_c`]).

use magsim_msgs::calibration::Calibration;
use nalgebra::{Matrix3, Matrix4, Matrix4x3, Vector3, Vector4};

/// One sensor's weighted sums of the reading-on-map regression: Σ w x xᵀ and
/// Σ w x rᵀ with x = (f̂, 1).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReadingOnMap {
    xx: Matrix4<f64>,
    xr: Matrix4x3<f64>,
}

impl ReadingOnMap {
    /// A raw reading `raw` where the map's field in the sensor frame is `map`
    /// (both µT), with weight `w`.
    pub fn add(&mut self, raw: &Vector3<f64>, map: &Vector3<f64>, w: f64) {
        let x = Vector4::new(map.x, map.y, map.z, 1.0);
        self.xx += x * x.transpose() * w;
        self.xr += x * raw.transpose() * w;
    }

    /// Add another set of sums.
    pub fn add_sums(&mut self, other: &ReadingOnMap) {
        self.xx += other.xx;
        self.xr += other.xr;
    }

    /// Subtract `f` times another set of sums (what a forgetting RLS drops).
    pub fn sub_scaled(&mut self, other: &ReadingOnMap, f: f64) {
        self.xx -= other.xx * f;
        self.xr -= other.xr * f;
    }

    /// Scale the sums by `f`.
    pub fn scale(&mut self, f: f64) {
        self.xx *= f;
        self.xr *= f;
    }

    /// θ = (A⁻¹, −A⁻¹ c) from the sums and a prior of information `prior_a` on
    /// each entry of A (toward I) and `prior_c` on each of c (toward 0), in the
    /// weights' units. `None` if the system or A is singular, or θ is not one a
    /// real sensor can have ([`Calibration::checked`]).
    pub fn solve(&self, prior_a: f64, prior_c: f64) -> Option<Calibration> {
        let p = Matrix4::from_diagonal(&Vector4::new(prior_a, prior_a, prior_a, prior_c));
        let factor = (self.xx + p).cholesky()?;
        let mut a = Matrix3::zeros();
        let mut c = Vector3::zeros();
        for j in 0..3 {
            let mut toward = Vector4::zeros();
            toward[j] = prior_a;
            let row = factor.solve(&(self.xr.column(j) + toward));
            for k in 0..3 {
                a[(j, k)] = row[k];
            }
            c[j] = row[3];
        }
        let c_matrix = a.try_inverse()?;
        Calibration::checked(c_matrix, -(c_matrix * c)).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// A map that is the conditional mean of the field: the true field is the
    /// map's plus an error drawn independently of it (σ 1 µT against 2 µT of
    /// the map's own variation on each axis). The reading on the map recovers θ;
    /// the map on the reading shrinks C by about Var f̂ / Var f = 4 / 5.
    #[test]
    fn a_conditional_mean_map_does_not_shrink_the_gain() {
        let truth = Calibration {
            c: Matrix3::new(1.05, 0.02, -0.01, 0.0, 0.95, 0.03, 0.01, -0.02, 1.1),
            b_ut: Vector3::new(12.0, -7.0, 20.0),
        };
        let inverse = truth.c.try_inverse().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (signal, error, noise) = (
            Normal::new(0.0, 2.0).unwrap(),
            Normal::new(0.0, 1.0).unwrap(),
            Normal::new(0.0, 0.2).unwrap(),
        );
        let earth = Vector3::new(5.0, 18.0, -42.0);
        let mut sums = ReadingOnMap::default();
        let mut direct = (
            nalgebra::Matrix4::<f64>::zeros(),
            nalgebra::Matrix4x3::<f64>::zeros(),
        );
        for _ in 0..20_000 {
            let map = earth + Vector3::from_fn(|_, _| signal.sample(&mut rng));
            let field = map + Vector3::from_fn(|_, _| error.sample(&mut rng));
            let raw =
                inverse * (field - truth.b_ut) + Vector3::from_fn(|_, _| noise.sample(&mut rng));
            sums.add(&raw, &map, 1.0);
            let x = Vector4::new(raw.x, raw.y, raw.z, 1.0);
            direct.0 += x * x.transpose();
            direct.1 += x * map.transpose();
        }
        let theta = sums.solve(0.0, 0.0).unwrap();
        assert!((theta.c - truth.c).abs().max() < 0.02, "C {}", theta.c);
        assert!(
            (theta.b_ut - truth.b_ut).abs().max() < 1.0,
            "b {}",
            theta.b_ut
        );
        // The other way round: f̂ on r, each row's slope shrunk toward 4/5.
        let rows = direct.0.cholesky().unwrap().solve(&direct.1);
        let shrunk = rows.fixed_view::<3, 3>(0, 0).transpose();
        for k in 0..3 {
            let ratio = shrunk[(k, k)] / truth.c[(k, k)];
            assert!((ratio - 0.8).abs() < 0.03, "axis {k}: {ratio}");
        }
    }

    /// With no readings the prior's θ, and a degenerate system is refused.
    #[test]
    fn no_readings_give_the_prior_and_a_singular_system_none() {
        let theta = ReadingOnMap::default().solve(1.0, 1e-3).unwrap();
        assert!((theta.c - Matrix3::identity()).abs().max() < 1e-12);
        assert!(theta.b_ut.abs().max() < 1e-12);
        let mut sums = ReadingOnMap::default();
        sums.add(
            &Vector3::new(1.0, 2.0, 3.0),
            &Vector3::new(1.0, 2.0, 3.0),
            1.0,
        );
        assert_eq!(sums.solve(0.0, 0.0), None);
    }
}
