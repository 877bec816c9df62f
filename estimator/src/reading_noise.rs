//! A sensor's reading noise, estimated from its own readings, and least squares
//! for θ corrected for it.
//!
//! Calibration regresses the map's field on the raw reading (Eq. 7–8): the
//! regressor is noisy. Least squares with a noisy regressor shrinks the slope by
//! s / (s + σ²), s the regressor's signal variance along a direction and σ² its
//! noise (errors in variables). Along a direction the drive barely excites, that
//! is severe: on a procedural plant (`world generate --seed 301`) whose route sees
//! a nearly uniform field (the true B_z at the sensors varies by 0.10 µT RMS over
//! the run, against 0.2 µT of noise), p-cal's batch least squares gave C_zz 0.17
//! where the truth is 1.03, b_z taking the vertical field.
//!
//! So each sensor's noise variance is estimated per axis from second differences
//! of consecutive readings (for white noise each component's r_k − 2r_{k−1} +
//! r_{k−2} has variance 6σ²; a field that changes smoothly, even in a turn,
//! cancels to second order), and the data part of the least squares has the
//! noise's expected share taken out ([`solve_compensated`]). The median of the
//! squared differences is used, not their mean: passing close to steel at speed
//! gives a few large second differences that are field, not noise.
//!
//!
//! The map's own error biases the slope too, and is not taken out. With the
//! true field f = f̂ + e (f̂ the map) and the raw reading r = C⁻¹(f − b) + n, the
//! target is f̂ = C r + b − C n − e and r carries e through f; if e does not
//! correlate with f̂ (a GP's posterior mean with the right hyperparameters), the
//! bias is the map's error variance added to the noise's. If the map is the
//! truth plus an error of its own (f̂ = f + u), there is none. Real maps lie
//! between, and a GP's σ is not the error it has at the places driven: taking
//! out σ_map² with the noise (measured, README "The readings' noise out of the
//! filters' θ") helped the suite's worlds and overshot on two unseen plants
//! (p-cal's C_zz 16 % above the truth on one). The noise is the sensor's own and
//! is read from its readings; the callers take out that alone.
//!
//! p-cal and the θ RoSLAC reports regress the reading on the map instead
//! ([`crate::reading_on_map`]), which neither the noise nor a GP map's own
//! error biases; p-cal reads the noise here to weigh its samples. RBPF's
//! reported θ is still [`solve_compensated`]'s: the reading on the map at its
//! set's estimate gave a worse θ on the unseen plants where the set is lost
//! and a worse e_B on the warehouse (README "θ by regressing the reading on the
//! map").

use std::collections::VecDeque;

use magsim_msgs::calibration::{Calibration, M12, V12};
use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};

/// The median of a χ²₁ variable: median(d²) = this × Var(d) for Gaussian d.
const CHI2_1_MEDIAN: f64 = 0.454_936_423_119_572_7;

/// One sensor's second differences, per axis, from which its noise is read.
#[derive(Clone, Debug, Default)]
pub struct ReadingNoise {
    last: [Option<Vector3<f64>>; 2],
    squares: [VecDeque<f64>; 3],
    /// Keep only the last this many second differences (`None`: all).
    capacity: Option<usize>,
    /// Second differences taken in all, kept or not.
    taken: usize,
}

impl ReadingNoise {
    /// Noise read from the last `capacity` second differences only, for a
    /// filter that runs as the readings come: its memory stays bounded, and a
    /// sensor whose noise changes (warming up, a motor starting) is followed.
    pub fn recent(capacity: usize) -> Self {
        Self {
            capacity: Some(capacity.max(1)),
            ..Self::default()
        }
    }

    /// Take the sensor's next reading. A missing or non-finite one (`None`, NaN)
    /// is passed over: a log whose sensors read at their own stamps has most
    /// frames without a given sensor, and over a few frames the field moves
    /// little; the odd gap across which it moved far is one large square, which
    /// the median ignores.
    pub fn add(&mut self, reading: Option<Vector3<f64>>) {
        let Some(r) = reading.filter(|r| r.iter().all(|v| v.is_finite())) else {
            return;
        };
        if let [Some(a), Some(b)] = self.last {
            self.taken += 1;
            let d = r - b * 2.0 + a;
            for (squares, v) in self.squares.iter_mut().zip(d.iter()) {
                if self.capacity.is_some_and(|c| squares.len() >= c) {
                    squares.pop_front();
                }
                squares.push_back(v * v);
            }
        }
        self.last = [self.last[1], Some(r)];
    }

    /// Second differences held (at most the capacity of [`ReadingNoise::recent`]).
    pub fn count(&self) -> usize {
        self.squares[0].len()
    }

    /// Second differences taken in all, including those no longer held.
    pub fn taken(&self) -> usize {
        self.taken
    }

    /// The noise variance per axis, µT² (`None` before any three consecutive
    /// readings).
    pub fn variance_ut2(&self) -> Option<Vector3<f64>> {
        if self.count() == 0 {
            return None;
        }
        let mut v = Vector3::zeros();
        for (k, squares) in self.squares.iter().enumerate() {
            let mut s: Vec<f64> = squares.iter().copied().collect();
            let mid = s.len() / 2;
            let (_, median, _) = s.select_nth_unstable_by(mid, f64::total_cmp);
            v[k] = *median / (CHI2_1_MEDIAN * 6.0);
        }
        Some(v)
    }
}

/// Second differences a filter reads a sensor's noise from (about 40 s at
/// 100 Hz): enough that the median's own error is about 3 % (the median of n
/// squares has a relative spread of about 1.9 / √n), few enough to follow a
/// sensor whose noise changes as it warms.
pub const NOISE_MEMORY: usize = 4096;

/// Readings between two reads of the noise by [`NoiseTracker`] (each a median
/// over [`NOISE_MEMORY`]): the noise changes slowly, the median costs a pass
/// over the memory.
const NOISE_REFRESH: usize = 256;

/// Second differences needed before [`NoiseTracker`] reads the noise at all
/// (zero until then): the median of 64 squares is within about 25 % of the
/// noise's.
const NOISE_MIN: usize = 64;

/// A sensor's noise as a filter running over the readings knows it: read from
/// the last [`NOISE_MEMORY`] second differences, anew every [`NOISE_REFRESH`].
#[derive(Clone, Debug)]
pub struct NoiseTracker {
    noise: ReadingNoise,
    variance_ut2: Vector3<f64>,
}

impl Default for NoiseTracker {
    fn default() -> Self {
        Self {
            noise: ReadingNoise::recent(NOISE_MEMORY),
            variance_ut2: Vector3::zeros(),
        }
    }
}

impl NoiseTracker {
    /// Take the sensor's next reading (`None` or NaN passed over).
    pub fn add(&mut self, reading: Option<Vector3<f64>>) {
        let before = self.noise.taken();
        self.noise.add(reading);
        let n = self.noise.taken();
        if n > before && n >= NOISE_MIN && (n - NOISE_MIN) % NOISE_REFRESH == 0 {
            if let Some(v) = self.noise.variance_ut2() {
                self.variance_ut2 = v;
            }
        }
    }

    /// The noise variance per axis as last read, µT² (zero before it is read).
    pub fn variance_ut2(&self) -> Vector3<f64> {
        self.variance_ut2
    }
}

/// A direction of the raw readings counts as excited if they vary along it by
/// more than this many times their noise variance: then its signal is at least
/// the noise, and the corrected information the difference of two unequal
/// figures. Below it the correction would subtract nearly all of the data's
/// say, leaving the sampling error of both; the direction keeps its prior.
pub const EXCITED_OVER_NOISE: f64 = 2.0;

/// θ from the normal equations `a` θ = `c` of Eq. 8 (data plus a diagonal prior
/// `prior` on θ's twelve entries, centred on `theta0`), with the regressor's
/// error taken out of the data part: `error_ut2` is Σ w σ² over the samples,
/// per axis (µT², each sample's variance times the weight it has in `a`), so
/// that samples of unequal weight and error are averaged as `a` averages them.
///
/// Each output row k of θ (C_k1, C_k2, C_k3, b_k) is its own 4 × 4 problem: the
/// regressor couples no two rows. Its data part is Σ w x xᵀ with x = (raw, 1):
/// the weighted mean of the raw readings, which noise does not bias, and their
/// weighted covariance S, which noise inflates by N = diag(σ²). In N's whitened
/// coordinates S's eigenvalues are 1 + signal-to-noise; each is reduced by 1, and
/// one at or below [`EXCITED_OVER_NOISE`] is dropped with the readings'
/// covariance with the target along it (the same barely excited signal), so the
/// prior decides there. `None` if a row's system is not positive definite.
pub fn solve_compensated(
    a: &M12,
    c: &V12,
    prior: &V12,
    theta0: &V12,
    error_ut2: &Vector3<f64>,
) -> Option<Calibration> {
    let mut theta = V12::zeros();
    for k in 0..3 {
        let idx = [3 * k, 3 * k + 1, 3 * k + 2, 9 + k];
        let p = Matrix4::from_diagonal(&Vector4::from_fn(|r, _| prior[idx[r]]));
        let p_rhs = Vector4::from_fn(|r, _| prior[idx[r]] * theta0[idx[r]]);
        let mut data = Matrix4::from_fn(|r, s| a[(idx[r], idx[s])]) - p;
        let mut rhs = Vector4::from_fn(|r, _| c[idx[r]]) - p_rhs;
        // Σ w over the readings: the b entry's regressor is 1.
        let weight = data[(3, 3)];
        let noise = error_ut2 / weight;
        let noisy = weight > 0.0 && noise.iter().all(|&v| v > 0.0 && v.is_finite());
        let root = noise.map(f64::sqrt);
        if noisy {
            let mean = data.fixed_view::<3, 1>(0, 3) / weight;
            let target = rhs[3] / weight;
            let cov = data.fixed_view::<3, 3>(0, 0) / weight - mean * mean.transpose();
            let cross = rhs.fixed_rows::<3>(0) / weight - mean * target;
            // Whitened by the noise: W S W, W = N^(−1/2).
            let white = Matrix3::from_fn(|r, s| cov[(r, s)] / (root[r] * root[s]));
            let eig = white.symmetric_eigen();
            let (mut signal, mut kept) = (Matrix3::zeros(), Matrix3::zeros());
            for j in 0..3 {
                let v = eig.eigenvectors.column(j);
                if eig.eigenvalues[j] > EXCITED_OVER_NOISE {
                    signal += v * v.transpose() * (eig.eigenvalues[j] - 1.0);
                    kept += v * v.transpose();
                }
            }
            // Back from whitened coordinates: S' = W⁻¹ signal W⁻¹, and the cross
            // covariance projected onto the kept directions (W⁻¹ P W).
            let unwhite = Matrix3::from_diagonal(&root);
            let white_of = Matrix3::from_diagonal(&root.map(|r| 1.0 / r));
            let signal = unwhite * signal * unwhite;
            let cross = unwhite * kept * white_of * cross;
            data.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&((signal + mean * mean.transpose()) * weight));
            rhs.fixed_rows_mut::<3>(0)
                .copy_from(&((cross + mean * target) * weight));
        }
        let row = (data + p).cholesky()?.solve(&(rhs + p_rhs));
        for (r, &i) in idx.iter().enumerate() {
            theta[i] = row[r];
        }
    }
    Some(Calibration::from_vector(&theta))
}

#[cfg(test)]
mod tests {
    use super::*;
    use magsim_msgs::calibration::regressor;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// RoSLAC's RLS prior at σ_r = 0.5 µT: σ 0.15 on a C entry, 30 µT on a b entry.
    fn physical_prior() -> V12 {
        V12::from_fn(|k, _| {
            if k < 9 {
                (0.5f64 / 0.15).powi(2)
            } else {
                (0.5f64 / 30.0).powi(2)
            }
        })
    }

    #[test]
    fn the_noise_is_read_per_axis_from_second_differences_whatever_the_field_does() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let sigma = Vector3::new(0.2, 0.3, 0.5);
        let noise = Normal::new(0.0, 1.0).unwrap();
        let mut n = ReadingNoise::default();
        for k in 0..20_000 {
            // A horizontal field of 25 µT turning at 1 rad/s, read at 100 Hz.
            let a = k as f64 * 0.01;
            let field = Vector3::new(25.0 * a.cos(), 25.0 * a.sin(), -40.0);
            let e = Vector3::from_fn(|i, _| sigma[i] * noise.sample(&mut rng));
            // Every 500th reading passes a steel post: 20 µT for one reading.
            let post = if k % 500 == 0 { 20.0 } else { 0.0 };
            n.add(Some(field + e + Vector3::repeat(post)));
        }
        let v = n.variance_ut2().unwrap().map(f64::sqrt);
        for i in 0..3 {
            assert!(
                (v[i] / sigma[i] - 1.0).abs() < 0.03,
                "axis {i}: {} against {}",
                v[i],
                sigma[i]
            );
        }
    }

    #[test]
    fn missing_and_non_finite_readings_are_passed_over() {
        let mut n = ReadingNoise::default();
        let r = Vector3::new(1.0, 2.0, 3.0);
        for reading in [Some(r), None, Some(r * f64::NAN), Some(r * 2.0)] {
            n.add(reading);
        }
        assert_eq!(n.count(), 0);
        assert!(n.variance_ut2().is_none());
        n.add(Some(r * 3.0));
        // r, 2r, 3r: a straight line, no noise.
        assert_eq!(n.count(), 1);
        assert_eq!(n.variance_ut2(), Some(Vector3::zeros()));
    }

    /// A level sensor driving straight over a field whose vertical part varies by
    /// 0.05 µT, read with 0.2 µT of noise: plain least squares shrinks C_zz toward
    /// 0, the compensated solve keeps it near the truth.
    #[test]
    fn a_barely_excited_direction_is_not_shrunk_by_the_readings_noise() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let noise = Normal::new(0.0, 0.2).unwrap();
        let theta0 = Calibration::identity().vector();
        let prior = physical_prior();
        let mut a = M12::from_diagonal(&prior);
        let mut c = a * theta0;
        let mut estimate = ReadingNoise::default();
        for k in 0..12_000 {
            let t = k as f64 * 0.01;
            let field = Vector3::new(
                20.0 + 2.0 * (0.7 * t).sin(),
                5.0 + 2.0 * (0.5 * t).cos(),
                -40.0 + 0.05 * (0.9 * t).sin(),
            );
            let raw = field + Vector3::from_fn(|_, _| noise.sample(&mut rng));
            estimate.add(Some(raw));
            let h = regressor(&raw);
            a += h.transpose() * h;
            c += h.transpose() * field;
        }
        let plain = Calibration::from_vector(&a.cholesky().unwrap().solve(&c));
        let noise = estimate.variance_ut2().unwrap();
        // Every sample has weight 1.
        let fixed = solve_compensated(&a, &c, &prior, &theta0, &(noise * 12_000.0)).unwrap();
        assert!(plain.c[(2, 2)] < 0.5, "plain: {}", plain.c[(2, 2)]);
        assert!(
            (fixed.c[(2, 2)] - 1.0).abs() < 0.1,
            "compensated: {}",
            fixed.c[(2, 2)]
        );
        // An excited direction (2 µT amplitude, variance 2 µT²) is shrunk by
        // σ² / (s + σ²) = 2 % by plain least squares; compensated, it is not.
        assert!((plain.c[(0, 0)] - 0.98).abs() < 0.005, "{}", plain.c);
        assert!((fixed.c[(0, 0)] - 1.0).abs() < 0.005, "{}", fixed.c);
        // Without noise the solve is plain least squares.
        let zero = solve_compensated(&a, &c, &prior, &theta0, &Vector3::zeros()).unwrap();
        assert!((zero.vector() - plain.vector()).norm() < 1e-9);
    }

    /// A regressor error known per sample is taken out as the samples' weights
    /// average it: here a target whose error does not correlate with it (as a
    /// GP's posterior error, of 0.7 µT) and the readings' noise, over a field
    /// whose vertical part varies by 1.5 µT RMS under a strong B_z. Plain least
    /// squares shrinks C_zz by σ² / (s + σ²) ≈ 19 % and puts 0.19 × 45 µT into
    /// b_z; the noise alone taken out leaves most of it; the whole error taken
    /// out, both are within a few per cent of the truth.
    #[test]
    fn a_regressor_error_known_per_sample_is_taken_out() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let unit = Normal::new(0.0, 1.0).unwrap();
        let theta0 = Calibration::identity().vector();
        let prior = physical_prior();
        let (noise_sd, map_sd) = (0.2, 0.7);
        let mut a = M12::from_diagonal(&prior);
        let mut c = a * theta0;
        let mut error = Vector3::zeros();
        for k in 0..20_000 {
            let t = k as f64 * 0.01;
            // What the map says, and the truth beside it.
            let map = Vector3::new(
                20.0 + 4.0 * (0.7 * t).sin(),
                5.0 + 4.0 * (0.5 * t).cos(),
                -45.0 + 2.1 * (0.3 * t).sin(),
            );
            let truth = map + Vector3::from_fn(|_, _| map_sd * unit.sample(&mut rng));
            let raw = truth + Vector3::from_fn(|_, _| noise_sd * unit.sample(&mut rng));
            let w = 1.0 / (noise_sd * noise_sd + map_sd * map_sd);
            let h = regressor(&raw);
            a += h.transpose() * h * w;
            c += h.transpose() * map * w;
            error += Vector3::repeat(noise_sd * noise_sd + map_sd * map_sd) * w;
        }
        let plain = Calibration::from_vector(&a.cholesky().unwrap().solve(&c));
        let noise_only =
            solve_compensated(&a, &c, &prior, &theta0, &(error * (0.04 / 0.53))).unwrap();
        let fixed = solve_compensated(&a, &c, &prior, &theta0, &error).unwrap();
        assert!(plain.c[(2, 2)] < 0.85, "plain: {}", plain.c);
        assert!(plain.b_ut.z < -5.0, "plain: {}", plain.b_ut);
        // The readings' noise alone is a small part of it.
        assert!(noise_only.c[(2, 2)] < 0.86, "noise only: {}", noise_only.c);
        assert!((fixed.c[(2, 2)] - 1.0).abs() < 0.03, "fixed: {}", fixed.c);
        assert!(fixed.b_ut.z.abs() < 1.5, "fixed: {}", fixed.b_ut);
        for k in 0..2 {
            assert!((fixed.c[(k, k)] - 1.0).abs() < 0.02, "fixed: {}", fixed.c);
        }
    }
}
