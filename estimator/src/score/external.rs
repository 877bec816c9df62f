//! Estimates from any estimator, for `magsim score --estimate FILE`: magsim's
//! estimate log, any MCAP with `geometry_msgs/msg/PoseStamped` or
//! `nav_msgs/msg/Odometry` (ROS 2 CDR) on a topic, or a TUM trajectory.
//!
//! The kind is decided by content: a file that begins with the MCAP magic is an
//! MCAP (so is one named `*.mcap`, whose reading error then says what is wrong);
//! anything else is read as TUM text. An MCAP is magsim's estimate log when it has
//! `/estimate/pose` or a `magsim_estimate` metadata record and no other topic is
//! named; otherwise its poses are those of `topic`, or of its only PoseStamped or
//! Odometry topic. Poses are taken as `base_link` in `map`, stamped with their
//! header stamp (log time when the stamp is unset). An external estimate carries no
//! calibration, timing or skipped-reading counts: its [`EstimateTrack`] has
//! `calibration: None` (scored as absent, not zero) and `external` set.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use magsim_msgs as msgs;
use msgs::RosMessage;
use nalgebra::Isometry3;

use super::EstimateTrack;
use crate::error::{Error, Result};
use crate::log::stamps::stamp_or_log_time;
use crate::log::ReadReport;

/// The first bytes of every MCAP file.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// The message types an external estimate's poses may have.
const POSE_TYPES: [&str; 2] = [msgs::PoseStamped::SCHEMA.name, msgs::Odometry::SCHEMA.name];

/// An estimate of any of the three kinds, with the walk's report for an MCAP.
pub fn read_estimate(path: &Path, topic: Option<&str>) -> Result<(EstimateTrack, ReadReport)> {
    if !is_mcap(path)? {
        if let Some(topic) = topic {
            return Err(Error::Invalid {
                what: format!(
                    "{}: --estimate-topic {topic} names an MCAP topic, but this is a TUM trajectory (not an MCAP file)",
                    path.display()
                ),
            });
        }
        let track = EstimateTrack {
            method: "external".into(),
            poses: super::tum::read_tum(path)?,
            external: Some(format!("TUM trajectory {}", path.display())),
            ..Default::default()
        };
        return Ok((track, ReadReport::default()));
    }
    let mut topics: BTreeMap<String, PoseTopic> = BTreeMap::new();
    let mut undecodable = 0;
    let mut report = crate::log::read_messages_typed(path, |name, schema, t, data| {
        if !POSE_TYPES.contains(&schema) {
            return;
        }
        let entry = topics.entry(name.to_string()).or_insert_with(|| PoseTopic {
            schema: schema.to_string(),
            ..Default::default()
        });
        let stamped = if schema == msgs::Odometry::SCHEMA.name {
            msgs::decode::<msgs::Odometry>(data).map(|o| {
                (
                    o.header.stamp,
                    o.pose.pose,
                    (o.header.frame_id, o.child_frame_id),
                )
            })
        } else {
            msgs::decode::<msgs::PoseStamped>(data)
                .map(|p| (p.header.stamp, p.pose, (p.header.frame_id, String::new())))
        };
        match stamped {
            Ok((stamp, pose, frames)) => {
                if entry.frames.len() < 8 {
                    entry.frames.insert(frames);
                }
                let stamp = stamp_or_log_time(stamp, t);
                // The first pose of a stamp is kept, a repeat counted.
                match entry.poses.entry(stamp) {
                    std::collections::btree_map::Entry::Occupied(_) => entry.duplicated += 1,
                    std::collections::btree_map::Entry::Vacant(v) => {
                        v.insert(pose.to_isometry());
                    }
                }
            }
            Err(_) => undecodable += 1,
        }
    })?;
    report.undecodable += undecodable;
    let magsim_log = topics.contains_key(msgs::topics::ESTIMATE_POSE)
        || report.metadata.contains_key("magsim_estimate");
    if magsim_log && topic.is_none_or(|t| t == msgs::topics::ESTIMATE_POSE) {
        return EstimateTrack::read(path);
    }
    let name = choose_topic(path, &topics, topic)?;
    let chosen = topics.remove(&name).expect("chosen among the topics");
    report.duplicated += chosen.duplicated;
    let track = EstimateTrack {
        method: "external".into(),
        external: Some(format!("{} on {name} of {}", chosen.schema, path.display())),
        warnings: frame_warning(&name, &chosen).into_iter().collect(),
        poses: chosen.poses,
        ..Default::default()
    };
    Ok((track, report))
}

/// The poses of one topic of an external MCAP.
#[derive(Default)]
struct PoseTopic {
    schema: String,
    poses: BTreeMap<u64, Isometry3<f64>>,
    duplicated: u64,
    /// The (header frame, child frame) pairs its messages name (child: Odometry only).
    frames: std::collections::BTreeSet<(String, String)>,
}

/// A warning if a topic's poses name frames other than `map` (or none) and, for
/// Odometry, a child other than `base_link` (or none): the score compares them with
/// `base_link` in `map` all the same.
fn frame_warning(name: &str, topic: &PoseTopic) -> Option<String> {
    let odd: Vec<String> = topic
        .frames
        .iter()
        .filter(|(frame, child)| {
            !(frame.is_empty() || frame == "map") || !(child.is_empty() || child == "base_link")
        })
        .map(|(frame, child)| {
            if child.is_empty() {
                format!("'{frame}'")
            } else {
                format!("'{frame}' → '{child}'")
            }
        })
        .collect();
    (!odd.is_empty()).then(|| {
        format!(
            "{name}: poses in frame {} are scored as base_link in map (no transform between them is applied)",
            odd.join(", ")
        )
    })
}

/// `named`, if it is a pose topic of the file; else the file's only pose topic.
fn choose_topic(
    path: &Path,
    topics: &BTreeMap<String, PoseTopic>,
    named: Option<&str>,
) -> Result<String> {
    let candidates = || {
        if topics.is_empty() {
            return "it has none".to_string();
        }
        let listed: Vec<String> = topics
            .iter()
            .map(|(name, t)| format!("{name} ({}, {} poses)", t.schema, t.poses.len()))
            .collect();
        format!("candidates: {}", listed.join(", "))
    };
    let fail = |what: String| Error::Invalid {
        what: format!("{}: {what}", path.display()),
    };
    match named {
        Some(name) if topics.contains_key(name) => Ok(name.to_string()),
        Some(name) => Err(fail(format!(
            "no {} or {} messages on --estimate-topic {name}; {}",
            POSE_TYPES[0],
            POSE_TYPES[1],
            candidates()
        ))),
        None if topics.len() == 1 => Ok(topics.keys().next().cloned().expect("one topic")),
        None => Err(fail(format!(
            "not a magsim estimate log, and {} topics of type {} or {}: name one with --estimate-topic; {}",
            if topics.is_empty() { "no" } else { "several" },
            POSE_TYPES[0],
            POSE_TYPES[1],
            candidates()
        ))),
    }
}

/// Whether `path` is an MCAP: it begins with the magic, or is named `*.mcap`.
fn is_mcap(path: &Path) -> Result<bool> {
    let io = |source| Error::Io {
        path: path.into(),
        source,
    };
    let mut head = Vec::with_capacity(MCAP_MAGIC.len());
    std::fs::File::open(path)
        .map_err(io)?
        .take(MCAP_MAGIC.len() as u64)
        .read_to_end(&mut head)
        .map_err(io)?;
    let named = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    Ok(named || head == MCAP_MAGIC)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_in_other_frames_are_warned_about() {
        let topic = |pairs: &[(&str, &str)]| PoseTopic {
            frames: pairs
                .iter()
                .map(|(f, c)| (f.to_string(), c.to_string()))
                .collect(),
            ..Default::default()
        };
        assert_eq!(frame_warning("/p", &topic(&[("map", ""), ("", "")])), None);
        assert_eq!(frame_warning("/o", &topic(&[("map", "base_link")])), None);
        let w = frame_warning("/o", &topic(&[("odom", "base_link")])).unwrap();
        assert!(w.contains("'odom' → 'base_link'"), "{w}");
        let w = frame_warning("/p", &topic(&[("map", "imu_link")])).unwrap();
        assert!(w.contains("imu_link"), "{w}");
    }
}
