//! Magnetic mapping by Gaussian-process regression over sliding local windows
//! (paper IV-A, its s-GPR idea): the floor is cut into blocks; each block's nodes are
//! predicted from the survey samples within the block and a margin around it, with a
//! squared-exponential kernel whose σ_f each block takes from its own samples, and,
//! as prior mean, a smooth local average of the survey's field (the "local-scale
//! Earth field", `mean_length_m`). Each field component is regressed independently
//! with the same kernel, so one Cholesky factor serves all three.
//!
//! The survey's poses are LiDAR-like: its ground truth plus noise (σ = 2 cm per
//! axis, 0.2° in yaw, seeded), as a LiDAR relocalization on a prebuilt point cloud
//! gives (paper V-A). Its sensors are calibrated: the readings are corrected with the
//! survey log's own calibration (the mapping robot is calibrated beforehand), and
//! the same holds for a survey recorded with `--distortion identity`.

use std::collections::BTreeMap;
use std::path::Path;

use magsim_msgs::Calibration;
use nalgebra::{DMatrix, DVector, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::error::{Error, Result};
use crate::map::GridMap;

mod dense;
pub mod fit;
mod local_length;
pub mod model;
pub mod pipeline;
mod prior_mean;
pub mod validate;

#[cfg(test)]
mod tests;

use prior_mean::PriorMean;

/// GP mapping settings (fixed hyperparameters, chosen for the warehouse's field:
/// anomalies of several µT varying over tens of centimetres).
#[derive(Clone, Copy, Debug)]
pub struct GpConfig {
    /// Kernel length scale, m. Default 0.25.
    pub length_m: f64,
    /// Prior σ of the anomaly, µT: the largest a block may use. Default 6. Each
    /// block takes its own σ_f from its samples' variance about the prior mean
    /// (less the noise variance), between `sigma_f_floor_ut` and this: a block of
    /// flat floor then smooths its noise instead of fitting it.
    pub sigma_f_ut: f64,
    /// Smallest per-block σ_f, µT. Default 0.3.
    pub sigma_f_floor_ut: f64,
    /// Observation noise σ (sensor noise plus pose noise through the gradient), µT. Default 0.4.
    pub sigma_n_ut: f64,
    /// Block side, m. Default 1.5.
    pub block_m: f64,
    /// Margin of training data around a block, m. Default 0.6.
    pub margin_m: f64,
    /// One training sample per sensor every this distance of travel, m. Default 0.05.
    pub sample_spacing_m: f64,
    /// Most training points per block (the nearest are kept). Default 900.
    pub max_points: usize,
    /// Length scale of the prior mean, m: a Gaussian-weighted local average of the
    /// survey's field (a "local-scale Earth field"), so that away from the samples
    /// (between survey lines, at the edges) the map returns to the field nearby
    /// rather than to the whole survey's mean. Default 1.5. 0 uses the global mean.
    pub mean_length_m: f64,
    /// LiDAR-like noise added to the survey's true poses, m per axis and rad in yaw.
    /// Defaults 0.02 and 0.0035 (0.2°).
    pub pose_sigma_m: f64,
    pub pose_sigma_rad: f64,
}

impl Default for GpConfig {
    fn default() -> Self {
        Self {
            length_m: 0.25,
            sigma_f_ut: 6.0,
            sigma_f_floor_ut: 0.3,
            sigma_n_ut: 0.4,
            block_m: 1.5,
            margin_m: 0.6,
            sample_spacing_m: 0.05,
            max_points: 900,
            mean_length_m: 1.5,
            pose_sigma_m: 0.02,
            pose_sigma_rad: 0.0035,
        }
    }
}

/// LiDAR-like pose noise: a true pose perturbed in the robot's own frame (a yaw
/// error turns the robot about itself, not about the map's origin).
pub struct LidarNoise {
    rng: rand_chacha::ChaCha8Rng,
    xy: Normal<f64>,
    yaw: Normal<f64>,
}

impl LidarNoise {
    pub fn new(config: &GpConfig, seed: u64) -> Self {
        let normal = |s: f64| {
            Normal::new(0.0, s.max(0.0))
                .unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("σ = 0 is valid"))
        };
        Self {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            xy: normal(config.pose_sigma_m),
            yaw: normal(config.pose_sigma_rad),
        }
    }

    pub fn perturb(&mut self, pose: &nalgebra::Isometry3<f64>) -> nalgebra::Isometry3<f64> {
        let noise = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(
                self.xy.sample(&mut self.rng),
                self.xy.sample(&mut self.rng),
                0.0,
            ),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw.sample(&mut self.rng)),
        );
        pose * noise
    }
}

/// A survey's training samples.
pub struct SurveySamples {
    /// Sensor positions in `map`, m.
    pub positions: Vec<Vector3<f64>>,
    /// The calibrated field there, in `map`, µT.
    pub fields: Vec<Vector3<f64>>,
    /// The kept frame each sample comes from (an index into `track`).
    pub frame_of: Vec<usize>,
    /// The (LiDAR-like) pose of every kept frame: x, y (m) and yaw (rad) of
    /// `base_link`, in order of travel: what survey lines are found from.
    pub track: Vec<[f64; 3]>,
    /// What was used, for the user.
    pub report: String,
}

/// Training samples from a survey log.
pub fn survey_samples(
    path: &Path,
    config: &GpConfig,
    seed: u64,
    read: &crate::log::ReadOptions,
) -> Result<SurveySamples> {
    // Two walks of the log, one per core (the survey log is the largest input).
    let (input, truth) = rayon::join(
        || crate::log::read_robot_input_with(path, read),
        || crate::log::read_truth_with(path, read.profile.as_deref()),
    );
    let (input, truth) = (input?, truth?);
    // The mapping robot is calibrated beforehand: its readings are corrected with
    // the survey's true θ (identity for a survey recorded with ideal sensors), the
    // θ of the reading's instant when a sensor model's offsets drift.
    let calibration = |i: usize, t_ns: u64| {
        let frame = &input.sensors[i].frame_id;
        truth
            .sensor_calibration_at(frame, t_ns)
            .unwrap_or_else(Calibration::identity)
    };
    let mut lidar = LidarNoise::new(config, seed);
    let (mut positions, mut fields, mut frame_of, mut track) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    // A sensor's reading is taken once the robot has moved `sample_spacing_m` since
    // that sensor's last one: with frames of all sensors (the usual case) every
    // sensor is due at once; with each reading at its own stamp, one per frame.
    let mut last: Vec<Option<Vector3<f64>>> = vec![None; input.sensors.len()];
    for frame in &input.frames {
        let Some(pose) = truth.pose_at(frame.t_ns) else {
            continue;
        };
        let p = pose.translation.vector;
        let due: Vec<(usize, Vector3<f64>)> = (0..input.sensors.len())
            .filter_map(|i| frame.readings_ut[i].map(|raw| (i, raw)))
            .filter(|&(i, _)| last[i].is_none_or(|l| (p - l).norm() >= config.sample_spacing_m))
            .collect();
        if due.is_empty() {
            continue;
        }
        let lidar_pose = lidar.perturb(&pose);
        let t = lidar_pose.translation.vector;
        let (_, _, yaw) = lidar_pose.rotation.euler_angles();
        track.push([t.x, t.y, yaw]);
        for (i, raw) in due {
            last[i] = Some(p);
            let map_from_sensor = lidar_pose * input.sensors[i].base_from_sensor;
            positions.push(map_from_sensor.translation.vector);
            frame_of.push(track.len() - 1);
            fields.push(map_from_sensor.rotation * calibration(i, frame.t_ns).apply(&raw));
        }
    }
    if positions.is_empty() {
        return Err(Error::Missing {
            path: path.into(),
            what: "no survey readings paired with poses".into(),
        });
    }
    let report = format!(
        "{} training samples from {} frames ({} damaged)",
        positions.len(),
        input.frames.len(),
        if input.report.damage.is_some() {
            "log"
        } else {
            "none"
        }
    );
    Ok(SurveySamples {
        positions,
        fields,
        frame_of,
        track,
        report,
    })
}

/// Samples used for a node's posterior variance.
const VARIANCE_NEIGHBOURS: usize = 24;

fn local_posterior_variance(
    p: &Vector3<f64>,
    train: &[usize],
    positions: &[Vector3<f64>],
    kernel: &dyn Fn(&Vector3<f64>, &Vector3<f64>) -> f64,
    config: &GpConfig,
) -> f64 {
    let mut near: Vec<(f64, usize)> = train
        .iter()
        .map(|&t| ((positions[t] - p).norm_squared(), t))
        .collect();
    let k = VARIANCE_NEIGHBOURS.min(near.len());
    if k == 0 {
        return config.sigma_f_ut.powi(2);
    }
    near.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    let idx: Vec<usize> = near[..k].iter().map(|&(_, t)| t).collect();
    let mut kmat = DMatrix::from_fn(k, k, |a, b| kernel(&positions[idx[a]], &positions[idx[b]]));
    for d in 0..k {
        kmat[(d, d)] += config.sigma_n_ut.powi(2);
    }
    let kstar = DVector::from_iterator(k, idx.iter().map(|&t| kernel(p, &positions[t])));
    match kmat.cholesky() {
        Some(chol) => (kernel(p, p) - kstar.dot(&chol.solve(&kstar))).max(0.0),
        None => config.sigma_f_ut.powi(2),
    }
}

/// The map extends this far past the survey's samples, m.
const MAP_MARGIN_M: f64 = 1.0;
/// Height at which a block's centre is taken when it has more samples than
/// `max_points` and the nearest are kept, m: the Scout Mini's sensor height (the
/// choice only orders samples; every layer is predicted from the same ones).
const BLOCK_CENTRE_HEIGHT_M: f64 = 0.2;

/// The grid a survey's map covers: the samples' extent plus [`MAP_MARGIN_M`].
struct Layout {
    origin: [f64; 2],
    resolution_m: f64,
    nx: usize,
    ny: usize,
}

impl Layout {
    fn of(positions: &[Vector3<f64>], resolution_m: f64) -> Self {
        let (mut lo, mut hi) = (positions[0], positions[0]);
        for p in positions {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let origin = [
            ((lo.x - MAP_MARGIN_M) / resolution_m).floor() * resolution_m,
            ((lo.y - MAP_MARGIN_M) / resolution_m).floor() * resolution_m,
        ];
        let nx = ((hi.x + MAP_MARGIN_M - origin[0]) / resolution_m).ceil() as usize + 1;
        let ny = ((hi.y + MAP_MARGIN_M - origin[1]) / resolution_m).ceil() as usize + 1;
        Self {
            origin,
            resolution_m,
            nx,
            ny,
        }
    }

    /// The nodes (flat index, position) of the block `[x0, x1) × [y0, y1)` on every layer.
    fn nodes_in(
        &self,
        heights_m: &[f64],
        [x0, y0, x1, y1]: [f64; 4],
    ) -> Vec<(usize, Vector3<f64>)> {
        let (origin, r, nx, ny) = (self.origin, self.resolution_m, self.nx, self.ny);
        let ix0 = ((x0 - origin[0]) / r).ceil() as usize;
        let iy0 = ((y0 - origin[1]) / r).ceil() as usize;
        let mut nodes = Vec::new();
        for (iz, &z) in heights_m.iter().enumerate() {
            let mut iy = iy0;
            while iy < ny && origin[1] + iy as f64 * r < y1 - 1e-9 {
                let mut ix = ix0;
                while ix < nx && origin[0] + ix as f64 * r < x1 - 1e-9 {
                    nodes.push((
                        (iz * ny + iy) * nx + ix,
                        Vector3::new(origin[0] + ix as f64 * r, origin[1] + iy as f64 * r, z),
                    ));
                    ix += 1;
                }
                iy += 1;
            }
        }
        nodes
    }
}

/// The survey's samples bucketed by block, for the window queries.
struct Blocks<'a> {
    positions: &'a [Vector3<f64>],
    config: &'a GpConfig,
    origin: [f64; 2],
    bx: usize,
    by: usize,
    buckets: BTreeMap<(usize, usize), Vec<usize>>,
}

impl<'a> Blocks<'a> {
    fn new(positions: &'a [Vector3<f64>], layout: &Layout, config: &'a GpConfig) -> Self {
        let origin = layout.origin;
        let bx = ((layout.nx as f64 * layout.resolution_m) / config.block_m).ceil() as usize;
        let by = ((layout.ny as f64 * layout.resolution_m) / config.block_m).ceil() as usize;
        let mut buckets: BTreeMap<(usize, usize), Vec<usize>> = BTreeMap::new();
        for (k, p) in positions.iter().enumerate() {
            let i = (((p.x - origin[0]) / config.block_m).floor().max(0.0) as usize).min(bx - 1);
            let j = (((p.y - origin[1]) / config.block_m).floor().max(0.0) as usize).min(by - 1);
            buckets.entry((i, j)).or_default().push(k);
        }
        Self {
            positions,
            config,
            origin,
            bx,
            by,
            buckets,
        }
    }

    /// Block (i, j)'s extent `[x0, y0, x1, y1]`.
    fn extent(&self, (i, j): (usize, usize)) -> [f64; 4] {
        let b = self.config.block_m;
        let (x0, y0) = (self.origin[0] + i as f64 * b, self.origin[1] + j as f64 * b);
        [x0, y0, x0 + b, y0 + b]
    }

    /// The training samples of block (i, j): those within the margin around it, the
    /// nearest `max_points` of them if there are more.
    fn training(&self, (i, j): (usize, usize)) -> Vec<usize> {
        let c = self.config;
        let [x0, y0, x1, y1] = self.extent((i, j));
        let reach = (c.margin_m / c.block_m).ceil() as usize;
        let mut train: Vec<usize> = Vec::new();
        for jj in j.saturating_sub(reach)..=(j + reach).min(self.by - 1) {
            for ii in i.saturating_sub(reach)..=(i + reach).min(self.bx - 1) {
                if let Some(b) = self.buckets.get(&(ii, jj)) {
                    train.extend(b.iter().copied().filter(|&k| {
                        let p = self.positions[k];
                        p.x >= x0 - c.margin_m
                            && p.x <= x1 + c.margin_m
                            && p.y >= y0 - c.margin_m
                            && p.y <= y1 + c.margin_m
                    }));
                }
            }
        }
        let centre = Vector3::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, BLOCK_CENTRE_HEIGHT_M);
        if train.len() > c.max_points {
            let positions = self.positions;
            train.sort_by(|&a, &b| {
                (positions[a] - centre)
                    .norm_squared()
                    .total_cmp(&(positions[b] - centre).norm_squared())
            });
            train.truncate(c.max_points);
        }
        train
    }
}

/// The squared-exponential kernel with signal σ `sigma_f` and the config's length.
fn kernel_with(
    config: &GpConfig,
    sigma_f: f64,
) -> impl Fn(&Vector3<f64>, &Vector3<f64>) -> f64 + '_ {
    move |a: &Vector3<f64>, b: &Vector3<f64>| {
        sigma_f * sigma_f * (-(a - b).norm_squared() / (2.0 * config.length_m.powi(2))).exp()
    }
}

/// One block: its nodes' posterior mean (prior mean plus the GP on the residuals)
/// and σ, from its training samples.
fn regress_block(
    nodes: Vec<(usize, Vector3<f64>)>,
    train: &[usize],
    (positions, fields): (&[Vector3<f64>], &[Vector3<f64>]),
    prior: &PriorMean,
    config: &GpConfig,
) -> Vec<(usize, [f64; 3], f64)> {
    let prior_only = |nodes: Vec<(usize, Vector3<f64>)>| {
        nodes
            .into_iter()
            .map(|(k, p)| (k, prior.at(&p).into(), config.sigma_f_ut))
            .collect()
    };
    if train.is_empty() {
        return prior_only(nodes);
    }
    let m = train.len();
    let residuals: Vec<Vector3<f64>> = train
        .iter()
        .map(|&k| fields[k] - prior.at(&positions[k]))
        .collect();
    // This block's signal σ: its samples' spread about the prior mean, less the
    // noise (moment matching), within [floor, sigma_f].
    let spread = residuals.iter().map(|r| r.norm_squared()).sum::<f64>() / (3 * m) as f64;
    let sigma_f = (spread - config.sigma_n_ut.powi(2))
        .max(0.0)
        .sqrt()
        .clamp(config.sigma_f_floor_ut, config.sigma_f_ut);
    let kernel = kernel_with(config, sigma_f);
    let mut kmat = DMatrix::from_fn(m, m, |a, b| {
        kernel(&positions[train[a]], &positions[train[b]])
    });
    for d in 0..m {
        kmat[(d, d)] += config.sigma_n_ut.powi(2);
    }
    let Some(chol) = dense::Factor::new(&kmat) else {
        return prior_only(nodes);
    };
    let alphas: Vec<DVector<f64>> = (0..3)
        .map(|c| chol.solve_vector(&DVector::from_iterator(m, residuals.iter().map(|r| r[c]))))
        .collect();
    nodes
        .into_iter()
        .map(|(k, p)| {
            let kstar = DVector::from_iterator(m, train.iter().map(|&t| kernel(&p, &positions[t])));
            // σ: the exact posterior of a GP on the nearest samples, which carry
            // nearly all of the information about a node.
            let var = local_posterior_variance(&p, train, positions, &kernel, config);
            let mu = prior.at(&p);
            (
                k,
                [
                    mu.x + kstar.dot(&alphas[0]),
                    mu.y + kstar.dot(&alphas[1]),
                    mu.z + kstar.dot(&alphas[2]),
                ],
                var.max(0.0).sqrt(),
            )
        })
        .collect()
}

/// The sliding-window regression: every block of the grid from its own window of
/// samples, in parallel.
pub fn regress(
    positions: &[Vector3<f64>],
    fields: &[Vector3<f64>],
    resolution_m: f64,
    heights_m: &[f64],
    config: &GpConfig,
) -> GridMap {
    use rayon::prelude::*;
    let mean = fields.iter().sum::<Vector3<f64>>() / fields.len() as f64;
    let layout = Layout::of(positions, resolution_m);
    let (nx, ny) = (layout.nx, layout.ny);
    let prior = PriorMean::new(
        positions,
        fields,
        layout.origin,
        [nx as f64 * resolution_m, ny as f64 * resolution_m],
        config.mean_length_m,
    );
    let blocks = Blocks::new(positions, &layout, config);
    let ids: Vec<(usize, usize)> = (0..blocks.by)
        .flat_map(|j| (0..blocks.bx).map(move |i| (i, j)))
        .collect();
    let results: Vec<Vec<(usize, [f64; 3], f64)>> = ids
        .par_iter()
        .map(|&id| {
            let train = blocks.training(id);
            let nodes = layout.nodes_in(heights_m, blocks.extent(id));
            regress_block(nodes, &train, (positions, fields), &prior, config)
        })
        .collect();
    assemble(&layout, heights_m, results, mean, config.sigma_f_ut, "gp")
}

/// The grid map from every block's nodes (nodes no block wrote keep `mean` and `sigma_ut`).
fn assemble(
    layout: &Layout,
    heights_m: &[f64],
    results: Vec<Vec<(usize, [f64; 3], f64)>>,
    mean: Vector3<f64>,
    sigma_ut: f64,
    source: &str,
) -> GridMap {
    let (nx, ny) = (layout.nx, layout.ny);
    let mut values = vec![[mean.x, mean.y, mean.z]; nx * ny * heights_m.len()];
    let mut sigma = vec![sigma_ut; nx * ny * heights_m.len()];
    for block in results {
        for (k, v, s) in block {
            if let (Some(slot), Some(sig)) = (values.get_mut(k), sigma.get_mut(k)) {
                *slot = v;
                *sig = s;
            }
        }
    }
    GridMap {
        origin_m: layout.origin,
        resolution_m: layout.resolution_m,
        nx,
        ny,
        heights_m: heights_m.to_vec(),
        values_ut: values,
        source: source.into(),
        sigma_ut: Some(sigma),
        gradient_ut_per_m: None,
    }
}
