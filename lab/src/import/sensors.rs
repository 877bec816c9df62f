//! The sensors file of `magsim import csv` (TOML): each magnetometer's mounting on
//! `base_link`, the frame its readings are in and whether they are calibrated.
//!
//! ```toml
//! [[sensor]]
//! frame_id = "imu_mag"          # the dataset's name; the log calls it mag_<i>
//! translation_m = [0.0, 0.0, 0.2]
//! rpy_rad = [0.0, 0.0, 0.0]     # roll, pitch, yaw of the sensor in base_link
//! field_frame = "sensor"        # or "map": the readings are already in the map frame
//! calibrated = false            # true: the log's true θ is the identity
//! ```

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The frame a dataset's readings are given in.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum FieldFrame {
    /// In the sensor's own axes, as a magnetometer reads (the default).
    #[default]
    Sensor,
    /// Already rotated into `map` (some public data is published so); the importer
    /// rotates each reading back into the sensor with the pose at its stamp.
    Map,
}

/// One `[[sensor]]` entry.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    pub frame_id: String,
    /// Position of the sensor in `base_link`, m.
    pub translation_m: [f64; 3],
    /// Orientation of the sensor in `base_link` (roll, pitch, yaw; rad).
    pub rpy_rad: [f64; 3],
    /// Default `sensor`.
    #[serde(default)]
    pub field_frame: FieldFrame,
    /// The readings are calibrated (θ = identity). Default false: θ unknown, the log
    /// carries no `/truth/calibration` for the sensor.
    #[serde(default)]
    pub calibrated: bool,
}

impl SensorSpec {
    pub fn base_from_sensor(&self) -> Isometry3<f64> {
        let [x, y, z] = self.translation_m;
        let [r, p, w] = self.rpy_rad;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(r, p, w),
        )
    }
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsFile {
    pub sensor: Vec<SensorSpec>,
}

impl SensorsFile {
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(Error::file("read", path))?;
        Self::from_text(&text).map_err(|(line, message)| Error::Input {
            path: path.into(),
            line,
            message,
        })
    }

    /// Parsed and checked: at least one sensor, frame ids unique and not empty,
    /// every number finite. Errors are (line, message).
    pub fn from_text(text: &str) -> std::result::Result<Self, (Option<usize>, String)> {
        let file: SensorsFile = toml::from_str(text).map_err(|e| {
            (
                e.span().map(|s| magsim_msgs::error::line_of(text, s.start)),
                e.message().trim().to_string(),
            )
        })?;
        let line_of_frame = |frame: &str| {
            text.find(&format!("\"{frame}\""))
                .map(|i| magsim_msgs::error::line_of(text, i))
        };
        if file.sensor.is_empty() {
            return Err((None, "no [[sensor]] entries".into()));
        }
        for (i, s) in file.sensor.iter().enumerate() {
            if s.frame_id.is_empty() {
                return Err((None, format!("sensor {i} has an empty frame_id")));
            }
            if file.sensor[..i].iter().any(|o| o.frame_id == s.frame_id) {
                return Err((
                    line_of_frame(&s.frame_id),
                    format!("sensor '{}' appears twice", s.frame_id),
                ));
            }
            if !s
                .translation_m
                .iter()
                .chain(&s.rpy_rad)
                .all(|v| v.is_finite())
            {
                return Err((
                    line_of_frame(&s.frame_id),
                    format!(
                        "sensor '{}': translation_m and rpy_rad must be finite",
                        s.frame_id
                    ),
                ));
            }
        }
        Ok(file)
    }

    /// The index of the sensor a reading names: its `frame_id`, else its 0-based index.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.sensor
            .iter()
            .position(|s| s.frame_id == name)
            .or_else(|| name.parse().ok().filter(|&i: &usize| i < self.sensor.len()))
    }

    /// The file's text (for `magsim export csv`).
    pub fn to_text(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::invalid(format!("writing sensors TOML: {e}")))
    }
}
