//! Ground truth ([`read_truth`]): true poses by header stamp and each sensor's true
//! θ over time. Read for scoring and for the LiDAR stand-in of the survey and
//! p-cal only; the estimators never call it (see the parent module).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use magsim_msgs as msgs;
use magsim_msgs::Calibration;
use nalgebra::Isometry3;

use super::{open, read_messages, read_messages_from, rigid, stamps, InputProfile, ReadReport};
use crate::error::{Error, Result, IN_MEMORY};

/// The first ground-truth pose: a start pose, the one piece of truth an estimate
/// may be given (as a robot is placed at a known spot). Read by the program, noised.
pub fn read_first_pose(path: &Path) -> Result<(u64, Isometry3<f64>)> {
    read_first_pose_with(path, None)
}

/// [`read_first_pose`] of a log read by an input profile (`None`: the contract).
pub fn read_first_pose_with(
    path: &Path,
    profile: Option<&InputProfile>,
) -> Result<(u64, Isometry3<f64>)> {
    if let Some(profile) = profile.filter(|p| !p.is_contract_truth()) {
        let truth = read_truth_with(path, Some(profile))?;
        return truth
            .poses
            .into_iter()
            .next()
            .ok_or_else(|| Error::Missing {
                path: path.into(),
                what: "no ground truth to take a start pose from".into(),
            });
    }
    let mut first = None;
    read_messages(path, |topic, t, data| {
        if first.is_none() && topic == msgs::topics::GROUND_TRUTH_POSE {
            if let Some(pose) = msgs::decode::<msgs::PoseStamped>(data).ok().and_then(|p| {
                rigid(&p.pose).map(|pose| (stamps::stamp_or_log_time(p.header.stamp, t), pose))
            }) {
                first = Some(pose);
            }
        }
    })?;
    first.ok_or_else(|| Error::Missing {
        path: path.into(),
        what: "no /ground_truth/pose to take a start pose from".into(),
    })
}

/// Ground truth: for scoring, and for the LiDAR stand-in of the survey and p-cal.
#[derive(Clone, Debug, Default)]
pub struct Truth {
    /// By header stamp, ns ([`Truth::pose_at`] interpolates between them).
    pub poses: BTreeMap<u64, Isometry3<f64>>,
    /// Each sensor's true θ over time (log time ns), by frame id: one entry, or one
    /// a second while a sensor model's offsets drift (docs/log-contract.md). The
    /// one place θ is held: [`Truth::calibration`] and [`Truth::calibration_at`]
    /// read it, [`Truth::set_calibration`] replaces it.
    pub calibration_history: BTreeMap<String, BTreeMap<u64, Calibration>>,
    /// Each sensor's rotation in `base_link` (`/tf_static`), by frame id: what
    /// scoring needs to align θ by a common heading rotation.
    pub mountings: BTreeMap<String, nalgebra::Matrix3<f64>>,
    /// Each sensor's raw readings over the log (`/mag/<i>`, µT), by frame id, as
    /// the sum of x xᵀ with x = (B_raw, 1): entry (3, 3) counts the readings. What
    /// scoring needs to say what a θ error does to this run's readings
    /// ([`crate::score::calibration_field_errors`]).
    pub reading_moments: BTreeMap<String, nalgebra::Matrix4<f64>>,
    pub report: ReadReport,
    /// Poses and θ that were not finite (a NaN, a zero quaternion): dropped, counted.
    pub non_finite: u64,
}

impl Truth {
    /// Each sensor's true θ, by frame id: the last one the log gives.
    pub fn calibration(&self) -> BTreeMap<String, Calibration> {
        self.calibration_history
            .keys()
            .filter_map(|frame| Some((frame.clone(), self.last_calibration(frame)?)))
            .collect()
    }

    /// One sensor's last true θ, if the log gives it one.
    pub fn last_calibration(&self, frame: &str) -> Option<Calibration> {
        let history = self.calibration_history.get(frame)?;
        history.values().next_back().copied()
    }

    /// Replaces the readings' moments with those of `input`'s frames: a test that
    /// changes a log's readings in memory scores e_B on the readings it changed.
    pub fn set_readings(&mut self, input: &super::RobotInput) {
        let frames = input.frame_ids();
        let mut moments = BTreeMap::new();
        for frame in &input.frames {
            for (id, reading) in frames.iter().zip(&frame.readings_ut) {
                if let Some(b) = reading {
                    add_reading(&mut moments, id, b);
                }
            }
        }
        self.reading_moments = moments;
    }

    /// Replaces the true θ with one θ per sensor for the whole log (a test that
    /// distorts a log's readings itself says here what it applied).
    pub fn set_calibration(
        &mut self,
        calibration: impl IntoIterator<Item = (String, Calibration)>,
    ) {
        self.calibration_history = calibration
            .into_iter()
            .map(|(frame, theta)| (frame, BTreeMap::from([(0, theta)])))
            .collect();
    }

    /// Each sensor's true θ at `t_ns`: the last one written at or before it (the
    /// first, if all are later).
    pub fn calibration_at(&self, t_ns: u64) -> BTreeMap<String, Calibration> {
        self.calibration_history
            .keys()
            .filter_map(|frame| Some((frame.clone(), self.sensor_calibration_at(frame, t_ns)?)))
            .collect()
    }

    /// One sensor's true θ at `t_ns`, as [`Truth::calibration_at`] gives it.
    pub fn sensor_calibration_at(&self, frame: &str, t_ns: u64) -> Option<Calibration> {
        let history = self.calibration_history.get(frame)?;
        let (_, theta) = history
            .range(..=t_ns)
            .next_back()
            .or_else(|| history.iter().next())?;
        Some(*theta)
    }
}

pub fn read_truth(path: &Path) -> Result<Truth> {
    read_truth_with(path, None)
}

/// [`read_truth`] of a log read by an input profile (`None`: the contract): the
/// profile's poses; no θ (a recorded robot's true calibration is not in its bag).
pub fn read_truth_with(path: &Path, profile: Option<&InputProfile>) -> Result<Truth> {
    let (file, len) = open(path)?;
    match profile.filter(|p| !p.is_contract_truth()) {
        Some(profile) => {
            let (poses, report, non_finite) =
                super::profiled::truth_poses(file, len, profile).map_err(|e| e.in_file(path))?;
            Ok(Truth {
                poses,
                report,
                non_finite,
                ..Default::default()
            })
        }
        None => truth_from(file, len).map_err(|e| e.in_file(path)),
    }
}

/// [`read_truth`] on a log's bytes in memory.
pub fn read_truth_bytes(bytes: &[u8]) -> Result<Truth> {
    truth_from(bytes, bytes.len() as u64)
}

/// Adds a finite raw reading (µT) of sensor `frame` to its moments Σ x xᵀ, x = (b, 1).
fn add_reading(
    moments: &mut BTreeMap<String, nalgebra::Matrix4<f64>>,
    frame: &str,
    b: &nalgebra::Vector3<f64>,
) {
    let x = b.push(1.0);
    if x.iter().all(|v| v.is_finite()) {
        *moments.entry(frame.to_string()).or_default() += x * x.transpose();
    }
}

fn truth_from(reader: impl Read, len: u64) -> Result<Truth> {
    let path = Path::new(IN_MEMORY);
    let mut truth = Truth::default();
    let mut poses = BTreeMap::new();
    let mut history: BTreeMap<String, BTreeMap<u64, Calibration>> = BTreeMap::new();
    let mut non_finite = 0;
    let mut mountings = BTreeMap::new();
    let mut moments: BTreeMap<String, nalgebra::Matrix4<f64>> = BTreeMap::new();
    let report = read_messages_from(reader, len, |topic, _, t, data| {
        if topic.starts_with(msgs::topics::MAG_PREFIX) {
            if let Ok(m) = msgs::decode::<msgs::MagneticField>(data) {
                add_reading(&mut moments, &m.header.frame_id, &m.field_ut());
            }
        } else if topic == msgs::topics::TF_STATIC {
            if let Ok(tf) = msgs::decode::<msgs::TfMessage>(data) {
                for t in tf.transforms {
                    let pose = msgs::Pose {
                        position: t.transform.translation,
                        orientation: t.transform.rotation,
                    };
                    if t.header.frame_id == "base_link" && t.child_frame_id.starts_with("mag_") {
                        if let Some(p) = rigid(&pose) {
                            let r = p.rotation.to_rotation_matrix().into_inner();
                            mountings.insert(t.child_frame_id.clone(), r);
                        }
                    }
                }
            }
        } else if topic == msgs::topics::GROUND_TRUTH_POSE {
            if let Ok(p) = msgs::decode::<msgs::PoseStamped>(data) {
                match rigid(&p.pose) {
                    Some(pose) => {
                        poses.insert(stamps::stamp_or_log_time(p.header.stamp, t), pose);
                    }
                    None => non_finite += 1,
                }
            }
        } else if topic == msgs::topics::TRUTH_CALIBRATION {
            if let Ok(c) = msgs::decode::<msgs::MagnetometerCalibration>(data) {
                let theta = Calibration::from_msg(&c);
                if theta.theta().iter().all(|v| v.is_finite()) {
                    history
                        .entry(c.frame_id.clone())
                        .or_default()
                        .insert(t, theta);
                } else {
                    non_finite += 1;
                }
            }
        }
    })?;
    if poses.is_empty() {
        return Err(Error::Missing {
            path: path.into(),
            what: "no /ground_truth/pose (scoring needs a simulated log)".into(),
        });
    }
    truth.poses = poses;
    truth.calibration_history = history;
    truth.mountings = mountings;
    truth.reading_moments = moments;
    truth.report = report;
    truth.non_finite = non_finite;
    Ok(truth)
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Vector3};

    use super::*;

    fn theta(b_ut: f64) -> Calibration {
        Calibration {
            c: Matrix3::identity(),
            b_ut: Vector3::new(b_ut, 0.0, 0.0),
        }
    }

    #[test]
    fn the_last_theta_and_the_theta_at_an_instant_come_from_one_history() {
        let mut truth = Truth::default();
        let history = (1..=3)
            .map(|s| (s * 1_000_000_000, theta(s as f64)))
            .collect();
        truth.calibration_history.insert("mag_0".into(), history);
        assert_eq!(truth.calibration()["mag_0"], theta(3.0));
        assert_eq!(truth.last_calibration("mag_0"), Some(theta(3.0)));
        assert_eq!(truth.calibration_at(2_500_000_000)["mag_0"], theta(2.0));
        assert_eq!(
            truth.calibration_at(0)["mag_0"],
            theta(1.0),
            "before the first: the first"
        );
        assert_eq!(truth.last_calibration("mag_1"), None);
        assert_eq!(
            truth.sensor_calibration_at("mag_0", 1_999_999_999),
            Some(theta(1.0))
        );
        assert_eq!(truth.sensor_calibration_at("mag_1", 0), None);
        // A caller's θ replaces the history: one θ at every instant.
        truth.set_calibration([("mag_1".to_string(), theta(7.0))]);
        assert_eq!(truth.last_calibration("mag_0"), None);
        assert_eq!(truth.calibration_at(5_000_000_000)["mag_1"], theta(7.0));
    }
}
