//! `magsim export csv`: a log's readings, true poses, odometry and mounting as the
//! tables `magsim import csv` reads (lab::import), so a generated log can be handed
//! to tools that take CSV, and an import can be checked against the log it came
//! from (tests/import_csv.rs).
//!
//! Written into a folder: `readings.csv` (every `/mag/<i>` reading at its header
//! stamp, raw, in the sensor frame, µT), `poses.csv` (`/ground_truth/pose`, all six
//! degrees of freedom; absent for a log without truth), `odometry.csv` (`/odom`),
//! `sensors.toml` (`/tf_static`; `calibrated = true` where the log's true θ is the
//! identity). Each file is written atomically.

use std::path::{Path, PathBuf};

use magsim_msgs as msgs;

use crate::error::{Error, Result};
use crate::import::rows::{self, PoseRow, ReadingRow};
use crate::import::{FieldFrame, SensorSpec, SensorsFile};

/// What an export wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Exported {
    pub readings: usize,
    pub poses: usize,
    pub odometry: usize,
    pub sensors: usize,
    pub files: Vec<PathBuf>,
}

/// Export `log` into the folder `dir` (made if missing).
pub fn export_csv(log: &Path, dir: &Path) -> Result<Exported> {
    let input = estimator::log::read_robot_input(log)?;
    let truth = estimator::log::read_truth(log).ok();
    let frames = input.frame_ids();
    let mut readings: Vec<(u64, usize, ReadingRow)> = Vec::new();
    estimator::log::read_messages(log, |topic, t, data| {
        let Some(i) = topic
            .strip_prefix(msgs::topics::MAG_PREFIX)
            .and_then(|s| s.parse::<usize>().ok())
            .filter(|&i| i < frames.len())
        else {
            return;
        };
        if let Ok(m) = msgs::decode::<msgs::MagneticField>(data) {
            let t_ns = estimator::log::stamps::stamp_or_log_time(m.header.stamp, t);
            let b = m.magnetic_field;
            readings.push((
                t_ns,
                i,
                ReadingRow {
                    t_s: rows::seconds_of(t_ns),
                    sensor: frames[i].clone(),
                    bx_ut: b.x * 1e6,
                    by_ut: b.y * 1e6,
                    bz_ut: b.z * 1e6,
                },
            ));
        }
    })?;
    // The import wants time in order; a stable sort keeps a log's duplicates in turn.
    readings.sort_by_key(|r| (r.0, r.1));
    readings.dedup_by_key(|r| (r.0, r.1));
    std::fs::create_dir_all(dir).map_err(Error::file("create folder", dir))?;
    let mut files = Vec::new();
    let mut write = |name: &str, bytes: &[u8]| -> Result<()> {
        let path = dir.join(name);
        msgs::atomic::write_atomic(&path, bytes)?;
        files.push(path);
        Ok(())
    };
    write(
        "readings.csv",
        &rows::csv_text(readings.iter().map(|r| &r.2))?,
    )?;
    let odometry = input.odometry.iter().map(|o| PoseRow {
        t_s: rows::seconds_of(o.t_ns),
        x_m: o.x,
        y_m: o.y,
        yaw_rad: o.yaw,
        z_m: None,
        roll_rad: None,
        pitch_rad: None,
    });
    write("odometry.csv", &rows::csv_text(odometry)?)?;
    let poses = truth.as_ref().map_or(0, |t| t.poses.len());
    if let Some(truth) = &truth {
        let rows = truth.poses.iter().map(|(&t, p)| PoseRow::of_isometry(t, p));
        write("poses.csv", &rows::csv_text(rows)?)?;
    }
    let sensors = SensorsFile {
        sensor: input
            .sensors
            .iter()
            .map(|s| {
                let p = s.base_from_sensor.translation.vector;
                let (r, pitch, y) = s.base_from_sensor.rotation.euler_angles();
                let identity = msgs::Calibration::identity().theta();
                SensorSpec {
                    frame_id: s.frame_id.clone(),
                    translation_m: [p.x, p.y, p.z],
                    rpy_rad: [r, pitch, y],
                    field_frame: FieldFrame::Sensor,
                    calibrated: truth
                        .as_ref()
                        .and_then(|t| t.last_calibration(&s.frame_id))
                        .is_some_and(|c| c.theta() == identity),
                }
            })
            .collect(),
    };
    write("sensors.toml", sensors.to_text()?.as_bytes())?;
    Ok(Exported {
        readings: readings.len(),
        poses,
        odometry: input.odometry.len(),
        sensors: sensors.sensor.len(),
        files,
    })
}
