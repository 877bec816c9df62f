//! Hyperparameters by maximum a-posteriori marginal likelihood on the survey.
//!
//! The log marginal likelihood of a model (`model::gram_factor`, the same prior the
//! map uses) is summed over a seeded sample of windows — squares of the block side
//! holding enough samples, each randomly subsampled — and maximised over
//! (ln ℓ, ln σ_f, ln σ_n) by a coordinate search in log space: each coordinate is
//! moved by ±step, the best improving move kept; when no move improves, the step
//! halves, down to 1 %. The objective is smooth and has 3 coordinates, so this is
//! as good as a general optimiser here and needs no gradient.
//!
//! Weak log-normal priors (σ 1.5 in ln, a factor 4.5 either way at 1σ) keep a
//! window of flat floor from driving a value to 0 or ∞; they are not clamps:
//! - ℓ around 0.5 m: a floor's sources (rebar, racks, pipes) are sized in
//!   decimetres to metres;
//! - σ_f around the survey's own spread about its mean (`sigma_mean_ut`);
//! - σ_n around 0.5 µT: consumer and survey-grade magnetometers are 0.01–0.5 µT,
//!   the LiDAR pose noise adds a few tenths through the field's gradient.
//!
//! σ_mean (a window's constant offset) is not fitted: it is the survey's RMS
//! deviation from its mean, a prior as broad as the data.

use nalgebra::Vector3;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rayon::prelude::*;

use super::model::{gram_dim, gram_factor, Hyper, MapModel};

/// Windows the likelihood is summed over, and samples per window.
const FIT_WINDOWS: usize = 12;
const FIT_POINTS_SE: usize = 250;
/// Fewer for curl-free: its system is 3n × 3n.
const FIT_POINTS_CURL_FREE: usize = 110;
/// Least samples a window needs to be used.
const MIN_WINDOW_SAMPLES: usize = 40;
const PRIOR_SIGMA_LN: f64 = 1.5;
const PRIOR_LENGTH_M: f64 = 0.5;
const PRIOR_NOISE_UT: f64 = 0.5;

/// What the fit found, for the user and the map's metadata.
pub struct Fit {
    pub hyper: Hyper,
    /// Log marginal likelihood (plus log prior) at the optimum, and windows used.
    pub objective: f64,
    pub windows: usize,
    pub evaluations: usize,
}

/// Fit `model`'s hyperparameters on the samples (windows of side `window_m`).
pub fn fit(
    model: MapModel,
    positions: &[Vector3<f64>],
    fields: &[Vector3<f64>],
    window_m: f64,
    seed: u64,
) -> Fit {
    let mean = fields.iter().sum::<Vector3<f64>>() / fields.len().max(1) as f64;
    let spread = (fields
        .iter()
        .map(|b| (b - mean).norm_squared())
        .sum::<f64>()
        / (3 * fields.len().max(1)) as f64)
        .sqrt()
        .max(1e-3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut cells: std::collections::BTreeMap<(i64, i64), Vec<usize>> = Default::default();
    for (k, p) in positions.iter().enumerate() {
        cells
            .entry((
                (p.x / window_m).floor() as i64,
                (p.y / window_m).floor() as i64,
            ))
            .or_default()
            .push(k);
    }
    let mut windows: Vec<Vec<usize>> = cells
        .into_values()
        .filter(|w| w.len() >= MIN_WINDOW_SAMPLES)
        .collect();
    windows.shuffle(&mut rng);
    windows.truncate(FIT_WINDOWS);
    let per = if model == MapModel::CurlFree {
        FIT_POINTS_CURL_FREE
    } else {
        FIT_POINTS_SE
    };
    for w in &mut windows {
        w.shuffle(&mut rng);
        w.truncate(per);
    }
    let hyper_of = |t: &[f64; 3]| Hyper {
        length_m: t[0].exp(),
        sigma_f_ut: t[1].exp(),
        sigma_n_ut: t[2].exp(),
        sigma_mean_ut: spread,
    };
    let prior = [PRIOR_LENGTH_M.ln(), spread.ln(), PRIOR_NOISE_UT.ln()];
    // The windows' terms are computed in parallel and summed in order, so the
    // optimum does not depend on the number of threads.
    let objective = |t: &[f64; 3]| -> f64 {
        let h = hyper_of(t);
        let lp: f64 = (0..3)
            .map(|d| -0.5 * ((t[d] - prior[d]) / PRIOR_SIGMA_LN).powi(2))
            .sum();
        let terms: Vec<f64> = windows
            .par_iter()
            .map(|w| {
                let noise = |_: usize| h.sigma_n_ut.powi(2);
                log_marginal(model, &h, w, (positions, fields), &mean, &noise)
            })
            .collect();
        lp + terms.iter().sum::<f64>()
    };
    let mut t = [PRIOR_LENGTH_M.ln(), spread.ln(), PRIOR_NOISE_UT.ln()];
    let mut best = objective(&t);
    let mut evaluations = 1;
    let mut step = std::f64::consts::LN_2;
    while step > 0.01 {
        // The six moves (±step on each coordinate), evaluated together; the
        // first best of them in this order is kept.
        let moves: Vec<[f64; 3]> = (0..3)
            .flat_map(|d| {
                [step, -step].map(|s| {
                    let mut c = t;
                    c[d] += s;
                    c
                })
            })
            .collect();
        let values: Vec<f64> = moves.par_iter().map(&objective).collect();
        evaluations += moves.len();
        let mut improved = None;
        for (v, c) in values.into_iter().zip(moves) {
            if v > improved.map_or(best, |(b, _)| b) {
                improved = Some((v, c));
            }
        }
        match improved {
            Some((v, c)) => {
                best = v;
                t = c;
            }
            None => step /= 2.0,
        }
    }
    Fit {
        hyper: hyper_of(&t),
        objective: best,
        windows: windows.len(),
        evaluations,
    }
}

/// Log marginal likelihood of the samples `idx` (residuals about `mean`), each
/// with noise variance `noise_var(index)`.
pub fn log_marginal(
    model: MapModel,
    h: &Hyper,
    idx: &[usize],
    (positions, fields): (&[Vector3<f64>], &[Vector3<f64>]),
    mean: &Vector3<f64>,
    noise_var: &dyn Fn(usize) -> f64,
) -> f64 {
    let dim = gram_dim(model, idx.len());
    let Some(chol) = gram_factor(model, h, idx, positions, noise_var) else {
        return f64::NEG_INFINITY;
    };
    let log_det = chol.log_det();
    let two_pi = (2.0 * std::f64::consts::PI).ln();
    let n = idx.len();
    if model == MapModel::CurlFree {
        let y = nalgebra::DVector::from_iterator(
            3 * n,
            idx.iter()
                .flat_map(|&t| (fields[t] - mean).iter().copied().collect::<Vec<_>>()),
        );
        -0.5 * y.dot(&chol.solve_vector(&y)) - 0.5 * log_det - 0.5 * dim as f64 * two_pi
    } else {
        (0..3)
            .map(|c| {
                let y = nalgebra::DVector::from_iterator(
                    n,
                    idx.iter().map(|&t| fields[t][c] - mean[c]),
                );
                -0.5 * y.dot(&chol.solve_vector(&y)) - 0.5 * log_det - 0.5 * dim as f64 * two_pi
            })
            .sum()
    }
}
