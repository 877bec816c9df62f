//! The fitted map models: `se` (a squared-exponential GP per component, with fitted
//! hyperparameters) and `curl-free` (a GP on the scalar potential φ, B = −∇φ, Solin
//! et al. 2018), both regressed over the same local windows as `se-fixed` (blocks
//! of the floor, each from the samples within its margin), so the cost does not
//! grow faster than the floor's area.
//!
//! Both models share a prior: B(x) = b̄ + c + f(x), with b̄ the survey's mean
//! field, c a per-window constant offset with σ `sigma_mean_ut` (marginalised: the
//! window's own constant mean, fitted by generalised least squares in effect) and f
//! the anomaly. For `se` each component of f is an independent SE GP with σ
//! `sigma_f_ut` and length `length_m`. For `curl-free` f = −∇φ, φ an SE GP, whose
//! field covariance is the kernel's Hessian:
//! `Cov(f(x), f(x')) = σ_B² exp(−r²/2ℓ²) (I − r rᵀ/ℓ²)`, r = x − x', with
//! σ_B = σ_φ/ℓ the field's own σ per component (stored as `sigma_f_ut`, so both
//! models' σ_f mean the same thing: the anomaly's σ in µT). The constant offset is
//! the potential's linear term (a uniform field). The kernel is used exactly (no
//! basis truncation): per window a dense 3n × 3n system, n the window's thinned
//! points (see `thin`).

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use nalgebra::{DMatrix, Matrix3, Vector3};

use super::dense::Factor;
use super::{Blocks, GpConfig, Layout};
use crate::map::GridMap;

/// Which regression a map is made with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapModel {
    /// Today's SE model with its fixed, warehouse-chosen settings ([`GpConfig`]).
    SeFixed,
    /// SE per component, hyperparameters fitted by marginal likelihood.
    Se,
    /// The scalar-potential (curl-free) GP, hyperparameters fitted.
    CurlFree,
}

impl MapModel {
    pub const NAMES: &'static str = "se-fixed, se, curl-free";
    /// The model `magsim map` and the recipe use unless told otherwise: the
    /// curl-free GP. It has the lowest held-out |B| RMSE on every survey measured
    /// (README "Maps") and, on the suite's 1 m-pitch hall, turns RoSLAC's
    /// divergence (5.6 m with `se-fixed`) into 0.14 m; on the warehouse it costs
    /// nothing in ATE and about 0.08 µT of e_θ.
    pub const DEFAULT: MapModel = MapModel::CurlFree;
}

impl fmt::Display for MapModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MapModel::SeFixed => "se-fixed",
            MapModel::Se => "se",
            MapModel::CurlFree => "curl-free",
        })
    }
}

impl FromStr for MapModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "se-fixed" => Ok(MapModel::SeFixed),
            "se" => Ok(MapModel::Se),
            "curl-free" => Ok(MapModel::CurlFree),
            _ => Err(format!("unknown map model '{s}' (one of {})", Self::NAMES)),
        }
    }
}

/// A model's hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hyper {
    /// Kernel length scale, m.
    pub length_m: f64,
    /// The anomaly's σ per field component, µT.
    pub sigma_f_ut: f64,
    /// Noise σ of one raw reading (sensor noise plus pose noise through the
    /// gradient), µT.
    pub sigma_n_ut: f64,
    /// Prior σ of a window's constant offset from the survey's mean field, µT.
    pub sigma_mean_ut: f64,
}

impl Hyper {
    /// The map metadata's entries for these values.
    pub fn metadata(&self, model: MapModel) -> BTreeMap<String, String> {
        [
            ("model", model.to_string()),
            ("length_m", format!("{:.4}", self.length_m)),
            ("sigma_f_ut", format!("{:.4}", self.sigma_f_ut)),
            ("sigma_n_ut", format!("{:.4}", self.sigma_n_ut)),
            ("sigma_mean_ut", format!("{:.4}", self.sigma_mean_ut)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }
}

/// Side of the cells samples are averaged in before regression, as a fraction of
/// ℓ: a cell's mean position and mean field replace its samples (noise variance
/// σ_n²/count). Once positions are averaged too, first-order terms cancel and the
/// field changes by ~(h/ℓ)²/24 of σ_f over a cell (0.3 % at ℓ/4). Coarser cells
/// (ℓ/2 was tried) merge neighbouring sensors of an array, losing the gradient
/// across a line that the array measures: on the dipole property test that made
/// 1.1 % of held-out errors fall outside 3σ.
pub const THIN_CELL_PER_LENGTH: f64 = 0.25;
/// A window's margin around its block, in ℓ: the SE correlation there is
/// exp(−2.5²/2) = 4 %, so samples further out barely move a node in the block.
pub const MARGIN_PER_LENGTH: f64 = 2.5;
/// Most thinned points per window (the nearest to its centre are kept): bounds
/// one window's dense solve, O(n³) for `se` and O((3n)³) for `curl-free`.
const MAX_WINDOW_POINTS_SE: usize = 900;
const MAX_WINDOW_POINTS_CURL_FREE: usize = 350;
/// Points a node's σ is computed from (the nearest to its group of nodes): a
/// posterior on a subset of the data, so σ is an upper bound of the window's.
const SIGMA_POINTS_SE: usize = 32;
const SIGMA_POINTS_CURL_FREE: usize = 16;

/// Samples averaged per cell: positions (m), fields (µT), counts.
pub struct Thinned {
    pub positions: Vec<Vector3<f64>>,
    pub fields: Vec<Vector3<f64>>,
    pub counts: Vec<f64>,
}

/// Average samples over cubic cells of side `cell_m` (deterministic order).
pub fn thin(positions: &[Vector3<f64>], fields: &[Vector3<f64>], cell_m: f64) -> Thinned {
    let mut cells: BTreeMap<[i64; 3], (Vector3<f64>, Vector3<f64>, f64)> = BTreeMap::new();
    for (p, b) in positions.iter().zip(fields) {
        let key = [
            (p.x / cell_m).floor() as i64,
            (p.y / cell_m).floor() as i64,
            (p.z / cell_m).floor() as i64,
        ];
        let e = cells
            .entry(key)
            .or_insert((Vector3::zeros(), Vector3::zeros(), 0.0));
        e.0 += p;
        e.1 += b;
        e.2 += 1.0;
    }
    let mut out = Thinned {
        positions: Vec::with_capacity(cells.len()),
        fields: Vec::with_capacity(cells.len()),
        counts: Vec::with_capacity(cells.len()),
    };
    for (sp, sb, n) in cells.into_values() {
        out.positions.push(sp / n);
        out.fields.push(sb / n);
        out.counts.push(n);
    }
    out
}

/// The SE model's scalar kernel (shared by the three components), constant offset included.
pub fn se_kernel(h: &Hyper, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    h.sigma_mean_ut.powi(2)
        + h.sigma_f_ut.powi(2) * (-(a - b).norm_squared() / (2.0 * h.length_m.powi(2))).exp()
}

/// The curl-free model's 3 × 3 field covariance between `a` and `b`.
pub fn curl_free_kernel(h: &Hyper, a: &Vector3<f64>, b: &Vector3<f64>) -> Matrix3<f64> {
    let r = a - b;
    let l2 = h.length_m.powi(2);
    let e = h.sigma_f_ut.powi(2) * (-r.norm_squared() / (2.0 * l2)).exp();
    Matrix3::identity() * (h.sigma_mean_ut.powi(2) + e) - r * r.transpose() * (e / l2)
}

/// The size of the covariance of the observations at `n` points: n for `se`, 3n
/// for `curl-free`.
pub fn gram_dim(model: MapModel, n: usize) -> usize {
    if model == MapModel::CurlFree {
        3 * n
    } else {
        n
    }
}

/// Every entry (row ≥ column) of the lower triangle of the covariance of the
/// observations at `idx` plus their noise, through `set(row, column, value)`:
/// n × n for `se`, 3n × 3n (point-major) for `curl-free`.
fn fill_gram_lower(
    model: MapModel,
    h: &Hyper,
    idx: &[usize],
    positions: &[Vector3<f64>],
    noise_var: &dyn Fn(usize) -> f64,
    mut set: impl FnMut(usize, usize, f64),
) {
    let n = idx.len();
    for a in 0..n {
        let v = noise_var(idx[a]);
        if model == MapModel::CurlFree {
            for b in 0..=a {
                let blk = curl_free_kernel(h, &positions[idx[a]], &positions[idx[b]]);
                for i in 0..3 {
                    // The diagonal block is symmetric: its upper part is not needed.
                    let j_end = if a == b { i + 1 } else { 3 };
                    for j in 0..j_end {
                        let noise = if a == b && i == j { v } else { 0.0 };
                        set(3 * a + i, 3 * b + j, blk[(i, j)] + noise);
                    }
                }
            }
        } else {
            for b in 0..a {
                set(a, b, se_kernel(h, &positions[idx[a]], &positions[idx[b]]));
            }
            set(
                a,
                a,
                se_kernel(h, &positions[idx[a]], &positions[idx[a]]) + v,
            );
        }
    }
}

/// The dense covariance of the observations at `idx` plus their noise (see
/// [`fill_gram_lower`]), both triangles.
pub fn gram(
    model: MapModel,
    h: &Hyper,
    idx: &[usize],
    positions: &[Vector3<f64>],
    noise_var: &dyn Fn(usize) -> f64,
) -> DMatrix<f64> {
    let dim = gram_dim(model, idx.len());
    let mut k = DMatrix::zeros(dim, dim);
    fill_gram_lower(model, h, idx, positions, noise_var, |i, j, v| {
        k[(i, j)] = v;
        k[(j, i)] = v;
    });
    k
}

/// The Cholesky factor of that covariance, built straight into the factor's own
/// layout from its lower triangle (no second copy of a 1050 × 1050 system);
/// `None` if it is not numerically positive definite.
pub fn gram_factor(
    model: MapModel,
    h: &Hyper,
    idx: &[usize],
    positions: &[Vector3<f64>],
    noise_var: &dyn Fn(usize) -> f64,
) -> Option<Factor> {
    let dim = gram_dim(model, idx.len());
    let mut k = faer::Mat::<f64>::zeros(dim, dim);
    fill_gram_lower(model, h, idx, positions, noise_var, |i, j, v| k[(i, j)] = v);
    Factor::from_lower(k)
}

/// Posterior variance, the mean over the components, at each of `nodes` from a
/// factor of the observations `idx` (for `se` one value serves all three).
fn posterior_vars(
    model: MapModel,
    h: &Hyper,
    nodes: &[(usize, Vector3<f64>)],
    idx: &[usize],
    positions: &[Vector3<f64>],
    chol: &nalgebra::Cholesky<f64, nalgebra::Dyn>,
) -> Vec<f64> {
    let prior = h.sigma_mean_ut.powi(2) + h.sigma_f_ut.powi(2);
    // Every node's cross-covariance with the points as columns of one right-hand
    // side, solved at once. (nalgebra here: these systems are 16–48 wide, too
    // small for faer's blocked solve to pay for copying them into its layout.)
    let per_node = if model == MapModel::CurlFree { 3 } else { 1 };
    let dim = gram_dim(model, idx.len());
    let mut rhs = DMatrix::zeros(dim, per_node * nodes.len());
    for (m, (_, p)) in nodes.iter().enumerate() {
        for (a, &t) in idx.iter().enumerate() {
            if model == MapModel::CurlFree {
                // The block is even in p − x, so symmetric: its transpose is itself.
                let blk = curl_free_kernel(h, p, &positions[t]);
                rhs.fixed_view_mut::<3, 3>(3 * a, 3 * m).copy_from(&blk);
            } else {
                rhs[(a, m)] = se_kernel(h, p, &positions[t]);
            }
        }
    }
    // The factor's upper triangle is never read by the lower-triangular solve.
    let Some(v) = chol.l_dirty().solve_lower_triangular(&rhs) else {
        return vec![prior; nodes.len()];
    };
    (0..nodes.len())
        .map(|m| {
            let explained = v
                .columns(per_node * m, per_node)
                .column_iter()
                .map(|c| c.norm_squared())
                .sum::<f64>()
                / per_node as f64;
            (prior - explained).max(0.0)
        })
        .collect()
}

/// A window's hyperparameters: the fitted ones, with σ_f raised to the window's
/// own anomaly where that is larger. A stationary σ_f fitted over the whole
/// floor understates the field next to a strong source (and so its σ there); the
/// window's spread about its own mean, less the noise, is a moment estimate of
/// its local σ_f. It never goes below the fitted value, so a flat window still
/// smooths with the floor's prior.
fn local_hyper(h: &Hyper, train: &[usize], data: &Thinned) -> Hyper {
    // (`train`: the points of the block itself, not of its margin.)
    let weight: f64 = train.iter().map(|&t| data.counts[t]).sum();
    if train.len() < 2 || weight <= 0.0 {
        return *h;
    }
    let centre = train
        .iter()
        .map(|&t| data.fields[t] * data.counts[t])
        .sum::<Vector3<f64>>()
        / weight;
    let spread = train
        .iter()
        .map(|&t| (data.fields[t] - centre).norm_squared() * data.counts[t])
        .sum::<f64>()
        / (3.0 * weight);
    // Each thinned point's noise variance is σ_n²/count; weighted by count, σ_n²·n/Σcount.
    let noise = h.sigma_n_ut.powi(2) * train.len() as f64 / weight;
    Hyper {
        sigma_f_ut: h.sigma_f_ut.max((spread - noise).max(0.0).sqrt()),
        ..*h
    }
}

/// Nodes to predict: (flat index, position m).
type Nodes = Vec<(usize, Vector3<f64>)>;

/// Nodes of one block: (flat index, value µT, σ µT, Jacobian µT/m row-major).
type BlockOut = Vec<(usize, [f64; 3], f64, [f64; 9])>;

/// One block by a fitted model, with the block's own ℓ ([`super::local_length`]):
/// the posterior mean and its Jacobian at its nodes from the window's thinned
/// points, and σ from the points nearest each group of nodes.
#[allow(clippy::too_many_arguments)]
fn regress_block(
    model: MapModel,
    h: &Hyper,
    nodes: Vec<(usize, Vector3<f64>)>,
    train: &[usize],
    data: &Thinned,
    mean: &Vector3<f64>,
    (group_m, [x0, y0, x1, y1]): (f64, [f64; 4]),
) -> BlockOut {
    let inner: Vec<usize> = train
        .iter()
        .copied()
        .filter(|&t| {
            let p = data.positions[t];
            p.x >= x0 && p.x < x1 && p.y >= y0 && p.y < y1
        })
        .collect();
    let centre = Vector3::new(0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0);
    let block = local_hyper(h, &inner, data);
    let local = super::local_length::choose(model, &block, train, data, mean, &centre);
    let h = &local;
    let prior_sigma = (h.sigma_mean_ut.powi(2) + h.sigma_f_ut.powi(2)).sqrt();
    let prior_only = |nodes: Vec<(usize, Vector3<f64>)>| -> BlockOut {
        nodes
            .into_iter()
            .map(|(k, _)| (k, (*mean).into(), prior_sigma, [0.0; 9]))
            .collect()
    };
    if train.is_empty() {
        return prior_only(nodes);
    }
    let noise = |t: usize| h.sigma_n_ut.powi(2) / data.counts[t];
    let Some(chol) = gram_factor(model, h, train, &data.positions, &noise) else {
        return prior_only(nodes);
    };
    let n = train.len();
    let residual = |t: usize| data.fields[t] - mean;
    let cut2 = (6.0 * h.length_m).powi(2);
    // Weights: per component for `se` (n × 3), stacked for `curl-free` (3n).
    let alpha: DMatrix<f64> = if model == MapModel::CurlFree {
        let y = DMatrix::from_iterator(
            3 * n,
            1,
            train
                .iter()
                .flat_map(|&t| residual(t).iter().copied().collect::<Vec<_>>()),
        );
        chol.solve(&y)
    } else {
        chol.solve(&DMatrix::from_fn(n, 3, |a, c| residual(train[a])[c]))
    };
    // The window's constant offset (posterior mean): it carries on beyond the
    // kernel's reach, where the SE part has died out.
    let offset: Vector3<f64> = if model == MapModel::CurlFree {
        (0..n).fold(Vector3::zeros(), |s, a| {
            s + alpha.fixed_view::<3, 1>(3 * a, 0).into_owned()
        }) * h.sigma_mean_ut.powi(2)
    } else {
        Vector3::from_iterator((0..3).map(|c| alpha.column(c).sum())) * h.sigma_mean_ut.powi(2)
    };
    // The posterior mean and its analytic Jacobian (the constant parts have none):
    // for `se`, ∂k/∂p_c = −k r_c/ℓ²; for `curl-free`, with B = e(α − r (r·α)/ℓ²),
    // ∂B_i/∂p_c = (e/ℓ²)(−r_c α_i − r_i α_c − δ_ic (r·α) + r_i r_c (r·α)/ℓ²), which
    // is symmetric (the field of a potential).
    let l2 = h.length_m.powi(2);
    // The points and their weights as plain arrays: the loop below runs for every
    // node against every point of the window and is the regression's inner loop.
    let points: Vec<[f64; 3]> = train.iter().map(|&t| data.positions[t].into()).collect();
    let weights: Vec<[f64; 3]> = (0..n)
        .map(|a| {
            if model == MapModel::CurlFree {
                [alpha[3 * a], alpha[3 * a + 1], alpha[3 * a + 2]]
            } else {
                [alpha[(a, 0)], alpha[(a, 1)], alpha[(a, 2)]]
            }
        })
        .collect();
    let sf2 = h.sigma_f_ut.powi(2);
    let base = mean + offset;
    // The posterior mean at `p` and its Jacobian, row-major.
    let predict = |p: &Vector3<f64>| -> ([f64; 3], [f64; 9]) {
        let mut b = [base.x, base.y, base.z];
        let mut jac = [[0.0; 3]; 3];
        for (x, al) in points.iter().zip(&weights) {
            let r = [p.x - x[0], p.y - x[1], p.z - x[2]];
            let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
            if r2 > cut2 {
                continue;
            }
            let e = sf2 * (-r2 / (2.0 * l2)).exp();
            let w = e / l2;
            if model == MapModel::CurlFree {
                let s = r[0] * al[0] + r[1] * al[1] + r[2] * al[2];
                let q = s / l2;
                for i in 0..3 {
                    b[i] += (al[i] - r[i] * q) * e;
                    for j in 0..3 {
                        jac[i][j] += (r[i] * r[j] * q - al[i] * r[j] - r[i] * al[j]) * w;
                    }
                    jac[i][i] -= s * w;
                }
            } else {
                for i in 0..3 {
                    b[i] += al[i] * e;
                    for j in 0..3 {
                        jac[i][j] -= al[i] * r[j] * w;
                    }
                }
            }
        }
        (b, std::array::from_fn(|k| jac[k / 3][k % 3]))
    };
    // σ per group of nodes (a square of `group_m` over all layers): one factor of
    // the points nearest the group's centre serves all its nodes.
    let mut groups: BTreeMap<(i64, i64), Nodes> = BTreeMap::new();
    for (k, p) in nodes {
        groups
            .entry((
                (p.x / group_m).floor() as i64,
                (p.y / group_m).floor() as i64,
            ))
            .or_default()
            .push((k, p));
    }
    let k_sigma = if model == MapModel::CurlFree {
        SIGMA_POINTS_CURL_FREE
    } else {
        SIGMA_POINTS_SE
    }
    .min(n);
    let mut out = Vec::new();
    for members in groups.into_values() {
        let c = members.iter().map(|(_, p)| p).sum::<Vector3<f64>>() / members.len() as f64;
        let mut near: Vec<(f64, usize)> = train
            .iter()
            .map(|&t| ((data.positions[t] - c).norm_squared(), t))
            .collect();
        near.select_nth_unstable_by(k_sigma - 1, |a, b| a.0.total_cmp(&b.0));
        let idx: Vec<usize> = near[..k_sigma].iter().map(|&(_, t)| t).collect();
        let local = gram(model, h, &idx, &data.positions, &noise).cholesky();
        let variances = match &local {
            Some(l) => posterior_vars(model, h, &members, &idx, &data.positions, l),
            None => vec![prior_sigma.powi(2); members.len()],
        };
        for ((k, p), var) in members.into_iter().zip(variances) {
            let (b, jac) = predict(&p);
            out.push((k, b, var.sqrt(), jac));
        }
    }
    out
}

/// A map by a fitted model from (unthinned) samples.
pub fn regress_fitted(
    model: MapModel,
    h: &Hyper,
    positions: &[Vector3<f64>],
    fields: &[Vector3<f64>],
    resolution_m: f64,
    heights_m: &[f64],
    config: &GpConfig,
) -> GridMap {
    use rayon::prelude::*;
    let mean = fields.iter().sum::<Vector3<f64>>() / fields.len() as f64;
    let data = thin(positions, fields, THIN_CELL_PER_LENGTH * h.length_m);
    let layout = Layout::of(positions, resolution_m);
    let window = GpConfig {
        margin_m: MARGIN_PER_LENGTH * h.length_m,
        max_points: if model == MapModel::CurlFree {
            MAX_WINDOW_POINTS_CURL_FREE
        } else {
            MAX_WINDOW_POINTS_SE
        },
        ..*config
    };
    let blocks = Blocks::new(&data.positions, &layout, &window);
    let ids: Vec<(usize, usize)> = (0..blocks.by)
        .flat_map(|j| (0..blocks.bx).map(move |i| (i, j)))
        .collect();
    // Nodes share σ in squares of about ℓ/2 (σ changes over ℓ).
    let group_m = (0.5 * h.length_m).max(resolution_m);
    let results: Vec<BlockOut> = ids
        .par_iter()
        .map(|&id| {
            let train = blocks.training(id);
            let nodes = layout.nodes_in(heights_m, blocks.extent(id));
            regress_block(
                model,
                h,
                nodes,
                &train,
                &data,
                &mean,
                (group_m, blocks.extent(id)),
            )
        })
        .collect();
    let prior_sigma = (h.sigma_mean_ut.powi(2) + h.sigma_f_ut.powi(2)).sqrt();
    // Nodes no block wrote keep the prior: the mean field, with no gradient.
    let mut gradient = vec![[0.0; 9]; layout.nx * layout.ny * heights_m.len()];
    let values = results
        .into_iter()
        .map(|block| {
            block
                .into_iter()
                .map(|(k, b, s, g)| {
                    if let Some(slot) = gradient.get_mut(k) {
                        *slot = g;
                    }
                    (k, b, s)
                })
                .collect()
        })
        .collect();
    let mut map = super::assemble(
        &layout,
        heights_m,
        values,
        mean,
        prior_sigma,
        &model.to_string(),
    );
    map.gradient_ut_per_m = Some(gradient);
    map
}
