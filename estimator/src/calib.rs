//! Offline pre-calibration ("p-cal", the paper's ref. [23]): each sensor's θ by
//! batch least squares (Eq. 8) from poses known to LiDAR-like accuracy in the map.
//!
//! The poses are the log's ground truth plus the survey's LiDAR-like noise
//! (`gp::GpConfig::pose_sigma_*`), as a LiDAR relocalization on a prebuilt point cloud
//! would give them; samples where the map is unsure are down-weighted.

use std::path::Path;

use nalgebra::{SMatrix, SVector, Vector3};

use crate::error::{Error, Result};
use crate::localizer::Calibration;
use crate::map::GridMap;

/// θ of every sensor from a log with ground truth and a map.
pub fn precalibrate(log: &Path, map: &GridMap, seed: u64) -> Result<(Vec<Calibration>, usize)> {
    let input = crate::log::read_robot_input(log)?;
    let truth = crate::log::read_truth(log)?;
    let config = crate::gp::GpConfig::default();
    let mut lidar_noise = crate::gp::LidarNoise::new(&config, seed);
    let n = input.sensors.len();
    let mut a = vec![SMatrix::<f64, 12, 12>::zeros(); n];
    let mut b = vec![SVector::<f64, 12>::zeros(); n];
    let mut used = 0;
    for frame in input.frames.iter().step_by(5) {
        let Some(pose) = truth.poses.get(&frame.t_ns) else {
            continue;
        };
        let p = pose.translation.vector;
        if !map.contains(p.x, p.y) {
            continue;
        }
        let lidar = lidar_noise.perturb(pose);
        for (i, s) in input.sensors.iter().enumerate() {
            let Some(raw) = frame.readings_ut[i] else {
                continue;
            };
            let map_from_sensor = lidar * s.base_from_sensor;
            let q = map_from_sensor.translation.vector;
            let m = map.sample_at([q.x, q.y, q.z]);
            let g: Vector3<f64> = map_from_sensor.rotation.inverse() * m.b_ut;
            let w = 1.0 / (0.04 + m.sigma_ut.powi(2));
            let h = crate::localizer::regressor(&raw);
            a[i] += h.transpose() * h * w;
            b[i] += h.transpose() * g * w;
        }
        used += 1;
    }
    if used < 100 {
        return Err(Error::Missing {
            path: log.into(),
            what: format!("only {used} frames with poses on the map: too few to calibrate"),
        });
    }
    let theta0 = Calibration::identity().vector();
    let calib = (0..n)
        .map(|i| {
            // A whisper of prior toward (I, 0) keeps unobservable directions finite.
            let ai = a[i] + SMatrix::<f64, 12, 12>::identity() * 1e-6;
            let bi = b[i] + theta0 * 1e-6;
            Calibration::from_vector(&ai.cholesky().map(|c| c.solve(&bi)).unwrap_or(theta0))
        })
        .collect();
    Ok((calib, used))
}
