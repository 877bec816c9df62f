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
    let index: BTreeMap<&str, usize> = profile
        .magnetometers
        .iter()
        .enumerate()
        .map(|(i, m)| (m.topic.as_str(), i))
        .collect();
    let n = profile.magnetometers.len();
    let to_ut = profile.units.to_ut();
    let mut header_frames: Vec<Option<String>> = vec![None; n];
    let mut readings = Vec::new();
    let mut odometry = Vec::new();
    let mut tree = TfTree::default();
    let mut order = stamps::StampOrder::default();
    let (mut undecodable, mut non_finite) = (0, 0);
    let odom_key = usize::MAX;
    let mut report = read_messages_from(reader, len, |topic, _, t, data| {
        if let Some(&i) = index.get(topic) {
            let Ok(m) = msgs::decode::<msgs::MagneticField>(data) else {
                undecodable += 1;
                return;
            };
            let f = m.magnetic_field;
            let b = Vector3::new(f.x, f.y, f.z) * to_ut;
            let finite = b.iter().all(|v| v.is_finite());
            non_finite += u64::from(!finite);
            if header_frames[i].is_none() {
                header_frames[i] = Some(m.header.frame_id.clone());
            }
            let t_ns = stamps::stamp_or_log_time(m.header.stamp, t);
            order.see(i, t_ns);
            readings.push(stamps::Reading {
                t_ns,
                sensor: i,
                value_ut: finite.then_some(b),
            });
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
    report.out_of_order = order.out_of_order;
    let mut sensors = Vec::with_capacity(n);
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
        let base_from_sensor = tree.resolve(&profile.base_frame, &frame).ok_or_else(|| {
            missing(format!(
                "no tf chain {} → {frame} for {} on {} (frames on tf: {})",
                profile.base_frame,
                m.topic,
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
