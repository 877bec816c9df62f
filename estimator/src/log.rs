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
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use nalgebra::{Isometry3, Vector3};

use crate::error::{Error, Result, IN_MEMORY};

pub mod inspect;
pub mod profile;
mod profiled;
pub mod stamps;
mod truth;
pub use profile::InputProfile;
pub use stamps::ReadOptions;
pub use truth::{
    read_first_pose, read_first_pose_with, read_truth, read_truth_bytes, read_truth_with, Truth,
};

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
    /// Messages on a topic read (the contract's, or a profile's) whose channel has
    /// a message type that topic cannot carry (skipped, counted).
    pub wrong_schema: u64,
    /// Messages whose log time is earlier than the one before on the same topic
    /// (used in time order, counted); for robot input, readings and odometry whose
    /// header stamp is earlier than the one before on their topic.
    pub out_of_order: u64,
    /// Readings or odometry with the same stamp as one before on the same topic
    /// (the first is kept, the others counted).
    pub duplicated: u64,
    /// Readings missing (a dropped or late message): the sensor slots of the frames
    /// with no reading; with [`ReadOptions::own_stamps`], the readings lost in gaps
    /// of each sensor's own stamps.
    pub missing_readings: u64,
    /// The tolerance readings were grouped into frames with, ns (robot input).
    pub frame_tolerance_ns: u64,
    /// MagneticField messages on a profile's array topic whose frame is not one
    /// of the array's (skipped, counted).
    pub unknown_frames: u64,
}

impl ReadReport {
    /// What the walk skipped or reordered, for a warning (`None` if nothing).
    pub fn anomalies(&self) -> Option<String> {
        let parts: Vec<String> = [
            (
                self.wrong_schema,
                "of the wrong message type on a topic read (skipped)",
            ),
            (self.out_of_order, "out of time order (used in time order)"),
            (self.duplicated, "duplicated at one time (the first kept)"),
            (
                self.unknown_frames,
                "on a magnetometer array topic in a frame the profile does not list (skipped)",
            ),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} messages {what}"))
        .chain((self.missing_readings > 0).then(|| {
            format!(
                "{} readings missing (dropped, or too late for their frame)",
                self.missing_readings
            )
        }))
        .collect();
        (!parts.is_empty()).then(|| parts.join("; "))
    }
}

/// A channel as the walk knows it: its topic and its schema's name.
struct Channel {
    topic: String,
    schema: String,
    /// The channel's schema is not the one the log contract gives its topic: its
    /// messages are counted and skipped. Decided once, when the channel is read.
    wrong_schema: bool,
    last_log_time: Option<u64>,
}

/// Call `visit(topic, log_time_ns, payload)` for every message, in file order.
pub fn read_messages(path: &Path, mut visit: impl FnMut(&str, u64, &[u8])) -> Result<ReadReport> {
    read_messages_typed(path, |topic, _, t, data| visit(topic, t, data))
}

/// [`read_messages`] that also passes each message's schema name:
/// `visit(topic, schema, log_time_ns, payload)` (for logs not in the contract,
/// e.g. an external estimator's poses on a topic of its own).
pub fn read_messages_typed(
    path: &Path,
    visit: impl FnMut(&str, &str, u64, &[u8]),
) -> Result<ReadReport> {
    let (file, len) = open(path)?;
    read_messages_from(file, len, visit).map_err(|e| e.in_file(path))
}

/// [`read_messages`] on a log's bytes in memory.
pub fn read_messages_bytes(
    bytes: &[u8],
    mut visit: impl FnMut(&str, u64, &[u8]),
) -> Result<ReadReport> {
    read_messages_from(bytes, bytes.len() as u64, |topic, _, t, data| {
        visit(topic, t, data)
    })
}

/// A log file and its length.
pub(crate) fn open(path: &Path) -> Result<(std::fs::File, u64)> {
    let io = |source| Error::Io {
        path: path.into(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    Ok((file, len))
}

/// Longest record the reader accepts, for a file of `len` bytes: no record is longer
/// than the file, and a chunk's uncompressed records may be at most 64 MiB more
/// (zstd packs a chunk of mcap's default 768 KiB far smaller than that). A
/// damaged length is refused at once instead of being read for (a limit of 1 GiB
/// let a 16 KB file cost a second and a gigabyte of memory).
fn record_length_limit(len: u64) -> usize {
    const CHUNK_SLACK: u64 = 64 << 20;
    const MOST: u64 = 1 << 30;
    len.saturating_add(CHUNK_SLACK).min(MOST) as usize
}

/// Most bytes read from the file at once, 1 MiB.
const READ_BLOCK: usize = 1 << 20;

/// [`read_messages`] over a reader of `len` bytes, a file or bytes in memory
/// (errors name the input as [`IN_MEMORY`]; the path readers replace it).
pub(crate) fn read_messages_from(
    mut file: impl Read,
    len: u64,
    mut visit: impl FnMut(&str, &str, u64, &[u8]),
) -> Result<ReadReport> {
    let path = Path::new(IN_MEMORY);
    let limit = record_length_limit(len);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(limit),
    );
    let mut channels: BTreeMap<u16, Channel> = BTreeMap::new();
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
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
                // Read in blocks: the reader zero-fills what it is asked to insert,
                // and a damaged length can ask for up to the record length limit.
                let block = need.min(READ_BLOCK);
                let n = file
                    .read(reader.insert(block))
                    .map_err(|source| Error::Io {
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
                let mut record = |opcode: u8, data: &[u8]| {
                    on_record(
                        opcode,
                        data,
                        (&mut schemas, &mut channels),
                        &mut report,
                        &mut visit,
                    )
                };
                // Chunks are unpacked here, not by the reader: its walk through an
                // uncompressed chunk underflows on a record longer than the chunk
                // (found by the fuzz `log` harness), and every record inside must
                // pass the same length checks as those outside.
                let result = if opcode == mcap::records::op::CHUNK {
                    crate::mcap_chunk::records(data, limit, &mut record)
                } else {
                    record(opcode, data)
                };
                if let Err(e) = result {
                    report.damage = Some(e);
                    break;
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

/// One record of a log (outside or inside a chunk): channels are remembered,
/// messages visited, metadata kept; `Err` is damage, which ends the walk.
fn on_record(
    opcode: u8,
    data: &[u8],
    (schemas, channels): (&mut BTreeMap<u16, String>, &mut BTreeMap<u16, Channel>),
    report: &mut ReadReport,
    visit: &mut impl FnMut(&str, &str, u64, &[u8]),
) -> std::result::Result<(), String> {
    crate::mcap_check::record(opcode, data)?;
    match mcap::parse_record(opcode, data).map_err(|e| e.to_string())? {
        mcap::records::Record::Schema { header, .. } => {
            schemas.insert(header.id, header.name);
        }
        mcap::records::Record::Channel(c) => {
            let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
            let wrong_schema = msgs::contract_schema(&c.topic).is_some_and(|e| e != schema);
            channels.insert(
                c.id,
                Channel {
                    topic: c.topic,
                    schema,
                    wrong_schema,
                    last_log_time: None,
                },
            );
        }
        mcap::records::Record::Message { header, data } => {
            if let Some(channel) = channels.get_mut(&header.channel_id) {
                report.messages += 1;
                if channel.wrong_schema {
                    report.wrong_schema += 1;
                    return Ok(());
                }
                if channel
                    .last_log_time
                    .is_some_and(|last| header.log_time < last)
                {
                    report.out_of_order += 1;
                }
                channel.last_log_time = Some(header.log_time);
                visit(&channel.topic, &channel.schema, header.log_time, &data);
            }
        }
        mcap::records::Record::Metadata(m) => {
            report.metadata.insert(m.name, m.metadata);
        }
        _ => {}
    }
    Ok(())
}

/// One magnetometer's extrinsic, from `/tf_static`.
#[derive(Clone, Debug)]
pub struct Extrinsic {
    pub frame_id: String,
    pub base_from_sensor: Isometry3<f64>,
}

/// One sampling instant: every sensor's raw reading (µT, `None` if missing or not
/// finite), stamped with the mean header stamp of its readings.
#[derive(Clone, Debug)]
pub struct Frame {
    pub t_ns: u64,
    pub readings_ut: Vec<Option<Vector3<f64>>>,
    /// Readings this frame lacks or cannot use: empty or not finite slots; with
    /// [`ReadOptions::own_stamps`], not finite readings and the drops found just
    /// before it (an empty slot is then another instant's, not a loss).
    pub skipped: u32,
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

/// Read raw readings, odometry and extrinsics, frames grouped by the default
/// [`ReadOptions`].
pub fn read_robot_input(path: &Path) -> Result<RobotInput> {
    read_robot_input_with(path, &ReadOptions::default())
}

/// [`read_robot_input`] with frames grouped by `options`.
pub fn read_robot_input_with(path: &Path, options: &ReadOptions) -> Result<RobotInput> {
    let (file, len) = open(path)?;
    robot_input_from(file, len, options).map_err(|e| e.in_file(path))
}

/// [`read_robot_input`] on a log's bytes in memory.
pub fn read_robot_input_bytes(bytes: &[u8]) -> Result<RobotInput> {
    robot_input_from(bytes, bytes.len() as u64, &ReadOptions::default())
}

/// Key of `/odom` in the stamp-order count (readings use their sensor index).
const ODOM_KEY: usize = usize::MAX;

/// Both readers stream: a file is never held whole in memory. Readings and
/// odometry are placed by their header stamps (see [`stamps`]).
fn robot_input_from(reader: impl Read, len: u64, options: &ReadOptions) -> Result<RobotInput> {
    if let Some(profile) = options.profile.as_deref().filter(|p| !p.is_contract()) {
        return profiled::robot_input(reader, len, options, profile);
    }
    let path = Path::new(IN_MEMORY);
    let mut sensors: Vec<Extrinsic> = Vec::new();
    let mut readings: Vec<stamps::Reading> = Vec::new();
    let mut odometry = Vec::new();
    let mut order = stamps::StampOrder::default();
    let (mut undecodable, mut non_finite) = (0, 0);
    let mut bad_extrinsic = None;
    let mut report = read_messages_from(reader, len, |topic, _, t, data| {
        if let Some(index) = topic
            .strip_prefix(msgs::topics::MAG_PREFIX)
            .and_then(|s| s.parse::<usize>().ok())
        {
            match msgs::decode::<msgs::MagneticField>(data) {
                Ok(m) => {
                    let b = m.field_ut();
                    let finite = b.iter().all(|v| v.is_finite());
                    if !finite {
                        non_finite += 1;
                    }
                    let t_ns = stamps::stamp_or_log_time(m.header.stamp, t);
                    order.see(index, t_ns);
                    readings.push(stamps::Reading {
                        t_ns,
                        sensor: index,
                        value_ut: finite.then_some(b),
                    });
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
                    let t_ns = stamps::stamp_or_log_time(o.header.stamp, t);
                    order.see(ODOM_KEY, t_ns);
                    if x.is_finite() && y.is_finite() && yaw.is_finite() {
                        odometry.push(OdomSample { t_ns, x, y, yaw });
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
                            match rigid(&pose) {
                                Some(base_from_sensor) => sensors.push(Extrinsic {
                                    frame_id: t.child_frame_id.clone(),
                                    base_from_sensor,
                                }),
                                None => bad_extrinsic = Some(t.child_frame_id.clone()),
                            }
                        }
                    }
                }
                Err(_) => undecodable += 1,
            }
        }
    })?;
    report.undecodable = undecodable;
    // Readings and odometry are used in stamp order: going back is counted by
    // stamp (the log-time count of the walk is replaced).
    report.out_of_order = order.out_of_order;
    if let Some(frame) = bad_extrinsic {
        return Err(Error::Missing {
            path: path.into(),
            what: format!(
                "the extrinsic base_link → {frame} on /tf_static is not a rigid transform (non-finite, or a zero quaternion)"
            ),
        });
    }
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
    // Readings of a sensor without an extrinsic have no place in a frame.
    readings.retain(|r| r.sensor < n);
    let frames = stamps::group(readings, n, options, &mut report);
    if frames.is_empty() {
        return Err(Error::Missing {
            path: path.into(),
            what: "no magnetometer readings on /mag/<i>".into(),
        });
    }
    // Stamp order (a stable sort keeps the first of equal stamps first), then one
    // sample per instant.
    odometry.sort_by_key(|o| o.t_ns);
    let before = odometry.len();
    odometry.dedup_by_key(|o| o.t_ns);
    report.duplicated += (before - odometry.len()) as u64;
    Ok(RobotInput {
        sensors,
        frames,
        odometry,
        report,
        non_finite,
    })
}

/// A pose as a rigid transform, if it is one: finite, with a quaternion that can
/// be normalised (a zero or non-finite one would give NaN rotations).
pub(crate) fn rigid(pose: &msgs::Pose) -> Option<Isometry3<f64>> {
    let (p, q) = (pose.position, pose.orientation);
    let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    let finite = [p.x, p.y, p.z].iter().all(|v| v.is_finite());
    (finite && norm.is_finite() && norm > 1e-9).then(|| pose.to_isometry())
}

#[cfg(test)]
mod tests;
