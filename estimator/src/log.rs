//! Streaming log reading over the log contract.
//!
//! [`read_messages`] walks an MCAP file record by record with the mcap crate's
//! sans-io reader, so memory stays bounded and a log cut at any byte or with a
//! corrupt chunk is read up to the damage: the messages before it are delivered and
//! the damage is reported in [`ReadReport::damage`] rather than as an error.
//!
//! [`read_robot_input`] takes what a real robot has: raw readings, wheel odometry,
//! the extrinsics. `/ground_truth/*` and `/truth/*` are not touched there.
//! [`read_truth`] reads them for three kinds of reader, and for nothing else:
//! scoring; the offline steps that stand for a LiDAR-localised robot (the survey
//! map and the p-cal take the true poses plus LiDAR-like noise, see
//! [`crate::gp::LidarNoise`]); and analysis pictures of the true route. The estimators never call it; a session gets only
//! its start pose from the truth ([`read_first_pose`]).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use magsim_msgs as msgs;
use magsim_msgs::Calibration;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use nalgebra::{Isometry3, Vector3};

use crate::error::{Error, Result};

/// What a walk through a log found.
#[derive(Clone, Debug, Default)]
pub struct ReadReport {
    pub messages: u64,
    /// Messages that did not decode as their schema says (skipped, counted).
    pub undecodable: u64,
    /// Where the log was damaged (truncated, corrupt chunk), if it was.
    pub damage: Option<String>,
    /// The metadata records met on the way (name → entries).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// Call `visit(topic, log_time_ns, payload)` for every message, in file order.
pub fn read_messages(path: &Path, mut visit: impl FnMut(&str, u64, &[u8])) -> Result<ReadReport> {
    let mut file = std::fs::File::open(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(1 << 30),
    );
    let mut channels: BTreeMap<u16, String> = BTreeMap::new();
    let mut report = ReadReport::default();
    let mut seen_any_record = false;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) => {
                if !seen_any_record {
                    return Err(Error::Log {
                        path: path.into(),
                        message: e.to_string(),
                    });
                }
                report.damage = Some(e.to_string());
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(|source| Error::Io {
                    path: path.into(),
                    source,
                })?;
                reader.notify_read(n);
                if n == 0 {
                    // End of file before the reader was done: the log is cut short.
                    if reader.next_event().is_some() {
                        report.damage = Some("the log ends early (truncated)".into());
                    }
                    break;
                }
            }
            LinearReadEvent::Record { opcode, data } => {
                seen_any_record = true;
                match mcap::parse_record(opcode, data) {
                    Ok(mcap::records::Record::Channel(c)) => {
                        channels.insert(c.id, c.topic);
                    }
                    Ok(mcap::records::Record::Message { header, data }) => {
                        if let Some(topic) = channels.get(&header.channel_id) {
                            report.messages += 1;
                            visit(topic, header.log_time, &data);
                        }
                    }
                    Ok(mcap::records::Record::Metadata(m)) => {
                        report.metadata.insert(m.name, m.metadata);
                    }
                    Ok(_) => {}
                    Err(e) => {
                        report.damage = Some(e.to_string());
                        break;
                    }
                }
            }
        }
    }
    if !seen_any_record {
        return Err(Error::Log {
            path: path.into(),
            message: "empty file".into(),
        });
    }
    Ok(report)
}

/// One magnetometer's extrinsic, from `/tf_static`.
#[derive(Clone, Debug)]
pub struct Extrinsic {
    pub frame_id: String,
    pub base_from_sensor: Isometry3<f64>,
}

/// One 100 Hz instant: every sensor's raw reading (µT, `None` if missing or not
/// finite).
#[derive(Clone, Debug)]
pub struct Frame {
    pub t_ns: u64,
    pub readings_ut: Vec<Option<Vector3<f64>>>,
}

/// Planar wheel odometry sample: pose of `base_link` in `odom`.
#[derive(Clone, Copy, Debug)]
pub struct OdomSample {
    pub t_ns: u64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl RobotInput {
    /// The sensors' frame ids, in order.
    pub fn frame_ids(&self) -> Vec<String> {
        self.sensors.iter().map(|s| s.frame_id.clone()).collect()
    }

    /// Each sensor's mounting as (rotation, position) in `base_link`, the form the
    /// localizers and the observability analysis take.
    pub fn extrinsics(&self) -> Vec<crate::sensor_model::Mounting> {
        self.sensors
            .iter()
            .map(|s| crate::sensor_model::mounting_of(&s.base_from_sensor))
            .collect()
    }
}

/// What the estimator sees of a run.
#[derive(Clone, Debug)]
pub struct RobotInput {
    pub sensors: Vec<Extrinsic>,
    pub frames: Vec<Frame>,
    pub odometry: Vec<OdomSample>,
    pub report: ReadReport,
    /// Readings that were NaN or infinite (dropped, counted).
    pub non_finite: u64,
}

/// Read raw readings, odometry and extrinsics.
pub fn read_robot_input(path: &Path) -> Result<RobotInput> {
    let mut sensors: Vec<Extrinsic> = Vec::new();
    let mut by_time: BTreeMap<u64, BTreeMap<usize, Option<Vector3<f64>>>> = BTreeMap::new();
    let mut odometry = Vec::new();
    let (mut undecodable, mut non_finite) = (0, 0);
    let mut report = read_messages(path, |topic, t, data| {
        if let Some(index) = topic
            .strip_prefix(msgs::topics::MAG_PREFIX)
            .and_then(|s| s.parse::<usize>().ok())
        {
            match msgs::decode::<msgs::MagneticField>(data) {
                Ok(m) => {
                    let b =
                        Vector3::new(m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z)
                            * 1e6;
                    let finite = b.iter().all(|v| v.is_finite());
                    if !finite {
                        non_finite += 1;
                    }
                    by_time
                        .entry(t)
                        .or_default()
                        .insert(index, finite.then_some(b));
                }
                Err(_) => undecodable += 1,
            }
        } else if topic == msgs::topics::ODOM {
            match msgs::decode::<msgs::Odometry>(data) {
                Ok(o) => {
                    let q = o.pose.pose.orientation;
                    let yaw =
                        (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
                    let (x, y) = (o.pose.pose.position.x, o.pose.pose.position.y);
                    if x.is_finite() && y.is_finite() && yaw.is_finite() {
                        odometry.push(OdomSample { t_ns: t, x, y, yaw });
                    } else {
                        non_finite += 1;
                    }
                }
                Err(_) => undecodable += 1,
            }
        } else if topic == msgs::topics::TF_STATIC {
            match msgs::decode::<msgs::TfMessage>(data) {
                Ok(tf) => {
                    for t in tf.transforms {
                        if msgs::parse_mag_index(&t.child_frame_id).is_some()
                            && t.child_frame_id.starts_with("mag_")
                            && t.header.frame_id == "base_link"
                        {
                            let pose = msgs::Pose {
                                position: t.transform.translation,
                                orientation: t.transform.rotation,
                            };
                            sensors.push(Extrinsic {
                                frame_id: t.child_frame_id.clone(),
                                base_from_sensor: pose.to_isometry(),
                            });
                        }
                    }
                }
                Err(_) => undecodable += 1,
            }
        }
    })?;
    report.undecodable = undecodable;
    sensors.sort_by_key(|s| msgs::parse_mag_index(&s.frame_id));
    sensors.dedup_by(|a, b| a.frame_id == b.frame_id);
    if sensors.is_empty() {
        return Err(Error::Missing {
            path: path.into(),
            what: "no magnetometer extrinsics (base_link → mag_<i> on /tf_static)".into(),
        });
    }
    if sensors
        .iter()
        .enumerate()
        .any(|(i, s)| msgs::parse_mag_index(&s.frame_id) != Some(i))
    {
        return Err(Error::Missing {
            path: path.into(),
            what: "the extrinsics on /tf_static must name mag_0 … mag_<n-1>".into(),
        });
    }
    if odometry.len() < 2 {
        return Err(Error::Missing {
            path: path.into(),
            what: "no wheel odometry on /odom".into(),
        });
    }
    let n = sensors.len();
    let frames: Vec<Frame> = by_time
        .into_iter()
        .map(|(t_ns, readings)| Frame {
            t_ns,
            readings_ut: (0..n)
                .map(|i| readings.get(&i).copied().flatten())
                .collect(),
        })
        .collect();
    if frames.is_empty() {
        return Err(Error::Missing {
            path: path.into(),
            what: "no magnetometer readings on /mag/<i>".into(),
        });
    }
    odometry.sort_by_key(|o| o.t_ns);
    Ok(RobotInput {
        sensors,
        frames,
        odometry,
        report,
        non_finite,
    })
}

/// The first ground-truth pose: a start pose, the one piece of truth an estimate
/// may be given (as a robot is placed at a known spot). Read by the program, noised.
pub fn read_first_pose(path: &Path) -> Result<(u64, Isometry3<f64>)> {
    let mut first = None;
    read_messages(path, |topic, t, data| {
        if first.is_none() && topic == msgs::topics::GROUND_TRUTH_POSE {
            if let Ok(p) = msgs::decode::<msgs::PoseStamped>(data) {
                first = Some((t, p.pose.to_isometry()));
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
    pub poses: BTreeMap<u64, Isometry3<f64>>,
    /// Each sensor's true θ, by frame id.
    pub calibration: BTreeMap<String, Calibration>,
    pub report: ReadReport,
}

pub fn read_truth(path: &Path) -> Result<Truth> {
    let mut truth = Truth::default();
    let mut poses = BTreeMap::new();
    let mut calibration = BTreeMap::new();
    let report = read_messages(path, |topic, t, data| {
        if topic == msgs::topics::GROUND_TRUTH_POSE {
            if let Ok(p) = msgs::decode::<msgs::PoseStamped>(data) {
                poses.insert(t, p.pose.to_isometry());
            }
        } else if topic == msgs::topics::TRUTH_CALIBRATION {
            if let Ok(c) = msgs::decode::<msgs::MagnetometerCalibration>(data) {
                calibration.insert(c.frame_id.clone(), Calibration::from_msg(&c));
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
    truth.calibration = calibration;
    truth.report = report;
    Ok(truth)
}
