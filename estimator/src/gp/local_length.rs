//! A block's own length scale. One ℓ fitted over the floor suits its typical
//! window; a floor with smooth and sharp parts (a slab mesh ending at a steel-free
//! bay, a rebar edge) has blocks whose field changes over a fraction of it, and a
//! map smoothed there moves the estimate (the flat hall: 0.3 m off at the mesh's
//! edge with ℓ = 0.62 m, where the fixed 0.25 m kept 0.03 m). Each block picks ℓ
//! from the floor's value times [`FACTORS`] by its window's own marginal
//! likelihood (the points nearest the block, the same prior the map uses), with a
//! log-normal prior of σ [`PRIOR_SIGMA_LN`] around the floor's ℓ, so a block
//! moves only when its own data say so.
//!
//! The cost, measured: the window's likelihood sees the field along survey lines,
//! not across them, so a block that shortens ℓ for detail along its lines also
//! interpolates less between them. Held-out |B| RMSE on lines between the kept
//! ones rose on the southern suite warehouse from 1.31 to 1.93 µT (mild: 0.51 to
//! 0.56; the paper's warehouse fell from 0.78 to 0.75), while RoSLAC's suite runs
//! there did not change (0.075 / 0.076 m). Longer values (1.41) are not offered:
//! with them the dipole test's 3σ coverage fell to 97.5 %. Only the shortening
//! of a sharp edge is wanted; a choice by cross-validation between lines would
//! separate the two and is not built.

use nalgebra::Vector3;

use super::fit::log_marginal;
use super::model::{Hyper, MapModel, Thinned};

/// Candidate multiples of the floor's ℓ.
const FACTORS: [f64; 3] = [0.5, std::f64::consts::FRAC_1_SQRT_2, 1.0];
/// Prior σ of ln(ℓ_block/ℓ_floor): a factor 2 is 1.4σ.
const PRIOR_SIGMA_LN: f64 = 0.5;
/// Points the choice is made on (the nearest to the block's centre): a system of
/// n (se) or 3n (curl-free), a tenth of the block's own solve or less.
const POINTS_SE: usize = 250;
const POINTS_CURL_FREE: usize = 110;

/// The block's hyperparameters with ℓ chosen from its window `train` (its
/// centre `centre`); `h` as given when the window is too small to tell.
pub fn choose(
    model: MapModel,
    h: &Hyper,
    train: &[usize],
    data: &Thinned,
    mean: &Vector3<f64>,
    centre: &Vector3<f64>,
) -> Hyper {
    let limit = if model == MapModel::CurlFree {
        POINTS_CURL_FREE
    } else {
        POINTS_SE
    };
    if train.len() < 8 {
        return *h;
    }
    let mut near: Vec<(f64, usize)> = train
        .iter()
        .map(|&t| ((data.positions[t] - centre).xy().norm_squared(), t))
        .collect();
    let k = limit.min(near.len());
    near.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    let idx: Vec<usize> = near[..k].iter().map(|&(_, t)| t).collect();
    let score = |f: f64| {
        let candidate = Hyper {
            length_m: h.length_m * f,
            ..*h
        };
        // A thinned point averages `counts` samples: noise σ_n²/count.
        let noise = |t: usize| candidate.sigma_n_ut.powi(2) / data.counts[t];
        let data = (data.positions.as_slice(), data.fields.as_slice());
        log_marginal(model, &candidate, &idx, data, mean, &noise)
            - 0.5 * (f.ln() / PRIOR_SIGMA_LN).powi(2)
    };
    let best = FACTORS
        .iter()
        .map(|&f| (score(f), f))
        .fold(
            (f64::NEG_INFINITY, 1.0),
            |b, c| if c.0 > b.0 { c } else { b },
        );
    Hyper {
        length_m: h.length_m * best.1,
        ..*h
    }
}
