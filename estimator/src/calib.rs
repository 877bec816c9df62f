//! Offline pre-calibration ("p-cal", the paper's ref. [23]): each sensor's θ by
//! batch least squares (Eq. 8) from poses known to LiDAR-like accuracy in the map.
//!
//! The poses are the log's ground truth plus the survey's LiDAR-like noise
//! (`gp::GpConfig::pose_sigma_*`), as a LiDAR relocalization on a prebuilt point cloud
//! would give them; samples where the map is unsure are down-weighted. The least
//! squares regresses the reading on the map's field, which neither the readings'
//! noise nor the map's own error (a GP's posterior's) biases
//! ([`crate::reading_on_map`]); each sensor's reading noise, read from its own
//! readings ([`crate::reading_noise`]), weighs its samples.

use std::path::Path;

use nalgebra::Vector3;

use magsim_msgs::calibration::{Calibration, V12};

use crate::error::{Error, Result};
use crate::map::GridMap;
use crate::reading_noise::ReadingNoise;
use crate::reading_on_map::ReadingOnMap;
use crate::sensor_model::field_at;

/// Frames used: one in five (20 Hz at 100 Hz readings); neighbouring frames see
/// nearly the same field, so more add time, not information.
const FRAME_STRIDE: usize = 5;
/// Fewest frames on the map for a calibration: twelve unknowns per sensor need a
/// drive with some turning, not a handful of readings.
const MIN_FRAMES: usize = 100;

/// The prior toward (I, 0): the physical range of soft and hard iron, σ 0.15 on a
/// C entry and 30 µT on a b entry, as RoSLAC's and RBPF's priors state it
/// ([`crate::roslac::RoslacConfig::prior_c`]). A direction the drive leaves
/// unexcited, such as the vertical field on a floor whose B_z hardly varies,
/// confounds a C column with b (C_kz B_z + b_k is all the readings tell); the
/// prior splits it as real sensors do, into a bias rather than a gain far from 1.
/// (The first stage's 1e-6 on every entry, with the readings' noise taken out, put
/// it all in C on such a floor: C_zz 0.7–2.8 and b ≈ 0 where b is up to 24 µT.)
fn prior_information() -> V12 {
    let config = crate::roslac::RoslacConfig::default();
    V12::from_fn(|k, _| {
        if k < 9 {
            config.prior_c.powi(-2)
        } else {
            config.prior_b_ut.powi(-2)
        }
    })
}

/// One sensor's weighted least squares of the reading on the map's field
/// ([`ReadingOnMap`]), each sample weighed by its reading's noise plus the map's
/// variance.
#[derive(Clone, Debug, Default)]
struct NormalEquations {
    sums: ReadingOnMap,
}

impl NormalEquations {
    /// A raw reading against the map's field `g` (µT) where the map's σ is
    /// `map_sigma_ut`, of a sensor whose noise variance per axis is `noise_ut2`.
    fn add(
        &mut self,
        raw: &Vector3<f64>,
        g: &Vector3<f64>,
        map_sigma_ut: f64,
        noise_ut2: &Vector3<f64>,
    ) {
        let w = 1.0 / (noise_ut2.mean() + map_sigma_ut.powi(2));
        self.sums.add(raw, g, w);
    }

    /// θ with the prior toward (I, 0); the prior's θ if the system is singular.
    fn solve(&self) -> Calibration {
        let prior = prior_information();
        self.sums
            .solve(prior[0], prior[9])
            .unwrap_or_else(Calibration::identity)
    }
}

/// What [`precalibrate`] found.
#[derive(Clone, Debug)]
pub struct Precalibration {
    /// θ of every sensor, by frame id.
    pub calibration: Vec<(String, Calibration)>,
    /// Frames used by the least squares.
    pub frames: usize,
    /// Each sensor's reading noise σ per axis as read from its readings, µT (in
    /// `calibration`'s order): what the samples were weighed by and what was taken
    /// out of the least squares.
    pub noise_ut: Vec<Vector3<f64>>,
}

/// θ of every sensor from a log with ground truth and a map.
pub fn precalibrate(log: &Path, map: &GridMap, seed: u64) -> Result<Precalibration> {
    let input = crate::log::read_robot_input(log)?;
    let truth = crate::log::read_truth(log)?;
    let config = crate::gp::GpConfig::default();
    let mut lidar_noise = crate::gp::LidarNoise::new(&config, seed);
    let n = input.sensors.len();
    // Every frame for the noise (it needs consecutive readings), one in
    // FRAME_STRIDE for the least squares.
    let mut noise = vec![ReadingNoise::default(); n];
    for frame in &input.frames {
        for (noise, reading) in noise.iter_mut().zip(&frame.readings_ut) {
            noise.add(*reading);
        }
    }
    let noise: Vec<Vector3<f64>> = noise
        .iter()
        .zip(&input.sensors)
        .map(|(noise, s)| {
            noise.variance_ut2().ok_or_else(|| Error::Missing {
                path: log.into(),
                what: format!(
                    "fewer than three readings of {}: its noise cannot be told",
                    s.frame_id
                ),
            })
        })
        .collect::<Result<_>>()?;
    let mut sums = vec![NormalEquations::default(); n];
    let mut used = 0;
    for frame in input.frames.iter().step_by(FRAME_STRIDE) {
        let Some(pose) = truth.pose_at(frame.t_ns) else {
            continue;
        };
        let p = pose.translation.vector;
        if !map.contains(p.x, p.y) {
            continue;
        }
        let lidar = lidar_noise.perturb(&pose);
        for (i, s) in input.sensors.iter().enumerate() {
            let Some(raw) = frame.readings_ut[i] else {
                continue;
            };
            let (g, map_sigma) = field_at(map, &(lidar * s.base_from_sensor));
            sums[i].add(&raw, &g, map_sigma, &noise[i]);
        }
        used += 1;
    }
    if used < MIN_FRAMES {
        return Err(Error::Missing {
            path: log.into(),
            what: format!("only {used} frames with poses on the map: too few to calibrate"),
        });
    }
    let calib = sums
        .iter()
        .zip(&input.sensors)
        .map(|(sums, s)| (s.frame_id.clone(), sums.solve()))
        .collect();
    Ok(Precalibration {
        calibration: calib,
        frames: used,
        noise_ut: noise.iter().map(|v| v.map(f64::sqrt)).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use magsim_msgs::calibration::{regressor, M12};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// p-cal is not shrunk by the readings' noise: on
    /// [`crate::test_floor::weak_vertical_floor`], whose vertical field varies
    /// by 0.5 µT (amplitude) under −45 µT, 0.2 µT of noise shrinks a least
    /// squares of the map on the reading by about a quarter along C_zz (b_z
    /// taking the rest of the vertical field); regressing the reading on the
    /// map, p-cal's θ keeps C_zz, and b, near the truth (θ = I, 0).
    #[test]
    fn the_readings_noise_does_not_shrink_the_gain() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let noise = Normal::new(0.0, 0.2).expect("σ > 0");
        let noise_ut2 = Vector3::repeat(0.04);
        let mut sums = NormalEquations::default();
        let (mut xx, mut xg) = (M12::zeros(), V12::zeros());
        let map = crate::test_floor::weak_vertical_floor();
        let level = (nalgebra::Matrix3::identity(), Vector3::new(0.0, 0.0, 0.1));
        // 200 s of the Lissajous drive, one frame in five of 100 Hz as p-cal
        // takes them.
        for k in 0..4_000 {
            let pose = crate::test_floor::lissajous(k as f64 * 0.05);
            let (g, _) = crate::sensor_model::field_only(&map, &pose, 0.0, &level);
            let raw = g + Vector3::from_fn(|_, _| noise.sample(&mut rng));
            sums.add(&raw, &g, 0.0, &noise_ut2);
            let h = regressor(&raw);
            xx += h.transpose() * h / 0.04;
            xg += h.transpose() * g / 0.04;
        }
        let prior = M12::from_diagonal(&prior_information());
        let theta0 = Calibration::identity().vector();
        let map_on_reading = (xx + prior)
            .cholesky()
            .expect("positive definite")
            .solve(&(xg + prior * theta0));
        assert!(
            map_on_reading[8] < 0.85,
            "map on reading: C_zz {}",
            map_on_reading[8]
        );
        let theta = sums.solve();
        assert!((theta.c[(2, 2)] - 1.0).abs() < 0.05, "p-cal: {}", theta.c);
        assert!(theta.b_ut.norm() < 2.0, "p-cal: {}", theta.b_ut);
    }
}
