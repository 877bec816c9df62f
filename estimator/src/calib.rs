//! Offline pre-calibration ("p-cal", the paper's ref. [23]): each sensor's θ by
//! batch least squares (Eq. 8) from poses known to LiDAR-like accuracy in the map.
//!
//! The poses are the log's ground truth plus the survey's LiDAR-like noise
//! (`gp::GpConfig::pose_sigma_*`), as a LiDAR relocalization on a prebuilt point cloud
//! would give them; samples where the map is unsure are down-weighted. Each
//! sensor's reading noise is read from its own readings, and the least squares is
//! corrected for it (errors in variables, [`crate::reading_noise`]).

use std::path::Path;

use nalgebra::Vector3;

use magsim_msgs::calibration::{regressor, Calibration, M12, V12};

use crate::error::{Error, Result};
use crate::map::GridMap;
use crate::reading_noise::{solve_compensated, ReadingNoise};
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
    let mut a = vec![M12::zeros(); n];
    let mut b = vec![V12::zeros(); n];
    // Σ w σ² per axis: the readings' noise as the weights average it.
    let mut error = vec![Vector3::zeros(); n];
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
            // The reading's variance (its axes' mean) plus the map's own.
            let w = 1.0 / (noise[i].mean() + map_sigma.powi(2));
            let h = regressor(&raw);
            a[i] += h.transpose() * h * w;
            b[i] += h.transpose() * g * w;
            error[i] += noise[i] * w;
        }
        used += 1;
    }
    if used < MIN_FRAMES {
        return Err(Error::Missing {
            path: log.into(),
            what: format!("only {used} frames with poses on the map: too few to calibrate"),
        });
    }
    let theta0 = Calibration::identity().vector();
    let prior = prior_information();
    let calib = (0..n)
        .map(|i| {
            let ai = a[i] + M12::from_diagonal(&prior);
            let bi = b[i] + prior.component_mul(&theta0);
            let theta = solve_compensated(&ai, &bi, &prior, &theta0, &error[i])
                .unwrap_or_else(|| Calibration::from_vector(&theta0));
            (input.sensors[i].frame_id.clone(), theta)
        })
        .collect();
    Ok(Precalibration {
        calibration: calib,
        frames: used,
        noise_ut: noise.iter().map(|v| v.map(f64::sqrt)).collect(),
    })
}
