//! Reading a log by an input profile ([`super::profile`]): magnetometers on the
//! profile's topics, placed on the robot by composing tf chains, odometry and
//! ground truth on the profile's topics, the field scaled from its units. Time,
//! frames and counts are as for magsim's own logs ([`super::stamps`]).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use magsim_msgs as msgs;
use nalgebra::{Isometry3, Vector3};

use super::profile::{InputProfile, TfTree};
use super::{read_messages_from, rigid, stamps, Extrinsic, OdomSample, ReadOptions, RobotInput};
use crate::error::{Error, Result, IN_MEMORY};

/// Where a magnetometer topic's readings go: one sensor, or the sensors of an
/// array numbered from `first` (see [`super::profile`]).
enum Route<'a> {
    Sensor(usize),
    Array {
        first: usize,
        frame_ids: &'a [String],
    },
}

/// The readings of one array message: its header stamp (`None`: a MultiArray,
/// which has none) and each reading's sensor (its place in the array) and field.
struct ArrayReadings {
    stamp: Option<msgs::Time>,
    rows: Vec<(usize, Vector3<f64>)>,
}

/// Why an array message gave no readings.
enum ArrayError {
    /// A message type an array topic cannot carry.
    WrongType,
    /// It does not decode, or does not hold 3 values per sensor.
    Undecodable,
}

/// The values after the data offset of a `Float64MultiArray` / `Float32MultiArray`
/// message (`inspect` summarises them too): `None` for another type, `Some(None)`
/// for one that does not decode or whose offset lies beyond its data.
pub(super) fn multi_array_values(schema: &str, data: &[u8]) -> Option<Option<Vec<f64>>> {
    use msgs::RosMessage;
    let decoded = if schema == msgs::Float64MultiArray::SCHEMA.name {
        msgs::decode::<msgs::Float64MultiArray>(data)
            .ok()
            .map(|m| (m.layout.data_offset, m.data))
    } else if schema == msgs::Float32MultiArray::SCHEMA.name {
        msgs::decode::<msgs::Float32MultiArray>(data).ok().map(|m| {
            (
                m.layout.data_offset,
                m.data.iter().map(|&v| f64::from(v)).collect(),
            )
        })
    } else {
        return None;
    };
    Some(decoded.and_then(|(offset, values)| values.get(offset as usize..).map(<[f64]>::to_vec)))
}

/// The readings of one array message, by its type (a MagneticField of a frame
/// the array does not list gives none and is counted in `unknown_frames`).
fn array_readings(
    schema: &str,
    data: &[u8],
    frame_ids: &[String],
    unknown_frames: &mut u64,
) -> std::result::Result<ArrayReadings, ArrayError> {
    use msgs::RosMessage;
    if schema == msgs::MagneticField::SCHEMA.name {
        let m = msgs::decode::<msgs::MagneticField>(data).map_err(|_| ArrayError::Undecodable)?;
        let f = m.magnetic_field;
        let rows = match frame_ids.iter().position(|id| *id == m.header.frame_id) {
            Some(j) => vec![(j, Vector3::new(f.x, f.y, f.z))],
            None => {
                *unknown_frames += 1;
                Vec::new()
            }
        };
        return Ok(ArrayReadings {
            stamp: Some(m.header.stamp),
            rows,
        });
    }
    let values = multi_array_values(schema, data)
        .ok_or(ArrayError::WrongType)?
        .filter(|v| v.len() == 3 * frame_ids.len())
        .ok_or(ArrayError::Undecodable)?;
    let rows = values
        .chunks_exact(3)
        .enumerate()
        .map(|(j, v)| (j, Vector3::new(v[0], v[1], v[2])))
        .collect();
    Ok(ArrayReadings { stamp: None, rows })
}

/// Yaw of a quaternion (ZYX).
fn yaw_of(q: &msgs::Quaternion) -> f64 {
    (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
}

/// Add a TF message's transforms to `tree` (non-rigid ones are counted in `bad`).
fn add_transforms(tree: &mut TfTree, tf: &msgs::TfMessage, bad: &mut u64) {
    for t in &tf.transforms {
        let pose = msgs::Pose {
            position: t.transform.translation,
            orientation: t.transform.rotation,
        };
        match rigid(&pose) {
            Some(p) => tree.insert(&t.header.frame_id, &t.child_frame_id, p),
            None => *bad += 1,
        }
    }
}

pub(super) fn robot_input(
    reader: impl Read,
    len: u64,
    options: &ReadOptions,
    profile: &InputProfile,
) -> Result<RobotInput> {
    let path = Path::new(IN_MEMORY);
    let missing = |what: String| Error::Missing {
        path: path.into(),
        what,
    };
    let mut index: BTreeMap<&str, Route> = profile
        .magnetometers
        .iter()
        .enumerate()
        .map(|(i, m)| (m.topic.as_str(), Route::Sensor(i)))
        .collect();
    let mut first = profile.magnetometers.len();
    for a in &profile.arrays {
        index.insert(
            &a.topic,
            Route::Array {
                first,
                frame_ids: &a.frame_ids,
            },
        );
        first += a.frame_ids.len();
    }
    let n = profile.sensor_count();
    let to_ut = profile.units.to_ut();
    let mut header_frames: Vec<Option<String>> = vec![None; n];
    let mut readings = Vec::new();
    let mut odometry = Vec::new();
    let mut tree = TfTree::default();
    let mut order = stamps::StampOrder::default();
    let (mut undecodable, mut non_finite, mut wrong_schema, mut unknown_frames) = (0, 0, 0, 0);
    let odom_key = usize::MAX;
    let mut report = read_messages_from(reader, len, |topic, schema, t, data| {
        let mut push = |i: usize, stamp: Option<msgs::Time>, field: Vector3<f64>| {
            let b = field * to_ut;
            let finite = b.iter().all(|v| v.is_finite());
            non_finite += u64::from(!finite);
            let t_ns = stamp.map_or(t, |s| stamps::stamp_or_log_time(s, t));
            order.see(i, t_ns);
            readings.push(stamps::Reading {
                t_ns,
                sensor: i,
                value_ut: finite.then_some(b),
            });
        };
        if let Some(route) = index.get(topic) {
            match *route {
                Route::Sensor(i) => {
                    let Ok(m) = msgs::decode::<msgs::MagneticField>(data) else {
                        undecodable += 1;
                        return;
                    };
                    if header_frames[i].is_none() {
                        header_frames[i] = Some(m.header.frame_id.clone());
                    }
                    let f = m.magnetic_field;
                    push(i, Some(m.header.stamp), Vector3::new(f.x, f.y, f.z));
                }
                Route::Array { first, frame_ids } => {
                    match array_readings(schema, data, frame_ids, &mut unknown_frames) {
                        Ok(ArrayReadings { stamp, rows }) => {
                            for (j, b) in rows {
                                push(first + j, stamp, b);
                            }
                        }
                        Err(ArrayError::WrongType) => wrong_schema += 1,
                        Err(ArrayError::Undecodable) => undecodable += 1,
                    }
                }
            }
        } else if topic == profile.odometry_topic {
            let Ok(o) = msgs::decode::<msgs::Odometry>(data) else {
                undecodable += 1;
                return;
            };
            let (p, yaw) = (o.pose.pose.position, yaw_of(&o.pose.pose.orientation));
            let t_ns = stamps::stamp_or_log_time(o.header.stamp, t);
            order.see(odom_key, t_ns);
            if p.x.is_finite() && p.y.is_finite() && yaw.is_finite() {
                odometry.push(OdomSample {
                    t_ns,
                    x: p.x,
                    y: p.y,
                    yaw,
                });
            } else {
                non_finite += 1;
            }
        } else if profile.tf_topics.iter().any(|t| t == topic) {
            match msgs::decode::<msgs::TfMessage>(data) {
                Ok(tf) => add_transforms(&mut tree, &tf, &mut non_finite),
                Err(_) => undecodable += 1,
            }
        }
    })?;
    report.undecodable = undecodable;
    report.wrong_schema += wrong_schema;
    report.unknown_frames = unknown_frames;
    report.out_of_order = order.out_of_order;
    let mut placed: Vec<(String, &str)> = Vec::with_capacity(n);
    for (i, m) in profile.magnetometers.iter().enumerate() {
        let frame = m
            .frame_id
            .clone()
            .or_else(|| header_frames[i].clone().filter(|f| !f.is_empty()))
            .ok_or_else(|| {
                missing(format!(
                    "no messages on {} to take its frame from (give frame_id in the profile)",
                    m.topic
                ))
            })?;
        placed.push((frame, &m.topic));
    }
    for a in &profile.arrays {
        placed.extend(a.frame_ids.iter().map(|f| (f.clone(), a.topic.as_str())));
    }
    let mut sensors = Vec::with_capacity(n);
    for (frame, topic) in placed {
        let base_from_sensor = tree.resolve(&profile.base_frame, &frame).ok_or_else(|| {
            missing(format!(
                "no tf chain {} → {frame} for {} on {} (frames on tf: {})",
                profile.base_frame,
                topic,
                profile.tf_topics.join(", "),
                tree.edges
                    .iter()
                    .map(|(c, (p, _))| format!("{p} → {c}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?;
        sensors.push(Extrinsic {
            frame_id: frame,
            base_from_sensor,
        });
    }
    if odometry.len() < 2 {
        return Err(missing(format!(
            "no wheel odometry on {} (fewer than two messages)",
            profile.odometry_topic
        )));
    }
    let frames = stamps::group(readings, n, options, &mut report);
    if frames.is_empty() {
        return Err(missing(format!(
            "no magnetometer readings on {}",
            profile
                .magnetometers
                .iter()
                .map(|m| m.topic.as_str())
                .chain(profile.arrays.iter().map(|a| a.topic.as_str()))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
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

/// True poses by the profile: its PoseStamped/Odometry topic, or its tf edge.
pub(super) fn truth_poses(
    reader: impl Read,
    len: u64,
    profile: &InputProfile,
) -> Result<(BTreeMap<u64, Isometry3<f64>>, super::ReadReport, u64)> {
    let gt = &profile.ground_truth;
    let mut poses = BTreeMap::new();
    let mut non_finite = 0;
    let report = read_messages_from(reader, len, |topic, schema, t, data| {
        let mut put = |stamp: msgs::Time, pose: &msgs::Pose| match rigid(pose) {
            Some(p) => {
                poses.insert(stamps::stamp_or_log_time(stamp, t), p);
            }
            None => non_finite += 1,
        };
        if let (Some(parent), Some(child)) = (&gt.tf_parent, &gt.tf_child) {
            if profile.tf_topics.iter().any(|t| t == topic) {
                if let Ok(tf) = msgs::decode::<msgs::TfMessage>(data) {
                    for x in tf
                        .transforms
                        .iter()
                        .filter(|x| x.header.frame_id == *parent && x.child_frame_id == *child)
                    {
                        let pose = msgs::Pose {
                            position: x.transform.translation,
                            orientation: x.transform.rotation,
                        };
                        put(x.header.stamp, &pose);
                    }
                }
            }
        } else if topic == gt.topic {
            use msgs::RosMessage;
            if schema == msgs::Odometry::SCHEMA.name {
                if let Ok(o) = msgs::decode::<msgs::Odometry>(data) {
                    put(o.header.stamp, &o.pose.pose);
                }
            } else if let Ok(p) = msgs::decode::<msgs::PoseStamped>(data) {
                put(p.header.stamp, &p.pose);
            }
        }
    })?;
    if poses.is_empty() {
        let source = match (&gt.tf_parent, &gt.tf_child) {
            (Some(p), Some(c)) => format!("tf {p} → {c}"),
            _ => gt.topic.clone(),
        };
        return Err(Error::Missing {
            path: Path::new(IN_MEMORY).into(),
            what: format!("no ground truth on {source} (the profile's [ground_truth])"),
        });
    }
    Ok((poses, report, non_finite))
}
