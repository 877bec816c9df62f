//! Offline pre-calibration ("p-cal", the paper's ref. [23]): each sensor's θ by
//! batch least squares (Eq. 8) from poses known to LiDAR-like accuracy in the map.
//!
//! The poses are the log's ground truth plus the survey's LiDAR-like noise
//! (`gp::GpConfig::pose_sigma_*`), as a LiDAR relocalization on a prebuilt point cloud
//! would give them; samples where the map is unsure are down-weighted.

use std::path::Path;

use magsim_msgs::calibration::{regressor, Calibration, M12, V12};

use crate::error::{Error, Result};
use crate::map::GridMap;
use crate::sensor_model::field_at;

/// Frames used: one in five (20 Hz at 100 Hz readings); neighbouring frames see
/// nearly the same field, so more add time, not information.
const FRAME_STRIDE: usize = 5;
/// Fewest frames on the map for a calibration: twelve unknowns per sensor need a
/// drive with some turning, not a handful of readings.
const MIN_FRAMES: usize = 100;
/// Reading variance in the weights, µT² (σ = 0.2 µT, the simulated sensors' noise),
/// to which each sample adds the map's own variance.
const READING_VARIANCE_UT2: f64 = 0.04;
/// Prior weight toward (I, 0), so directions the drive leaves unobservable stay finite.
const PRIOR_WEIGHT: f64 = 1e-6;

/// θ of every sensor, by frame id, from a log with ground truth and a map; and the
/// number of frames used.
pub fn precalibrate(
    log: &Path,
    map: &GridMap,
    seed: u64,
) -> Result<(Vec<(String, Calibration)>, usize)> {
    let input = crate::log::read_robot_input(log)?;
    let truth = crate::log::read_truth(log)?;
    let config = crate::gp::GpConfig::default();
    let mut lidar_noise = crate::gp::LidarNoise::new(&config, seed);
    let n = input.sensors.len();
    let mut a = vec![M12::zeros(); n];
    let mut b = vec![V12::zeros(); n];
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
            let w = 1.0 / (READING_VARIANCE_UT2 + map_sigma.powi(2));
            let h = regressor(&raw);
            a[i] += h.transpose() * h * w;
            b[i] += h.transpose() * g * w;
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
    let calib = (0..n)
        .map(|i| {
            let ai = a[i] + M12::identity() * PRIOR_WEIGHT;
            let bi = b[i] + theta0 * PRIOR_WEIGHT;
            let theta = ai.cholesky().map(|c| c.solve(&bi)).unwrap_or(theta0);
            (
                input.sensors[i].frame_id.clone(),
                Calibration::from_vector(&theta),
            )
        })
        .collect();
    Ok((calib, used))
}
