//! What is in a log, for `magsim inspect --log`: each topic's type, count, rate,
//! header-stamp vs log-time offset and gaps; the frames on its tf topics; and a
//! suggested [`InputProfile`] for reading it.
//!
//! Stamps are read from the messages of the types that open with a
//! `std_msgs/Header` that magsim decodes (MagneticField, Odometry, PoseStamped,
//! the estimator's messages); for other types the rate is the log time's.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use magsim_msgs as msgs;
use msgs::RosMessage;
use serde::Serialize;

use super::profile::{GroundTruth, InputProfile, Magnetometer, MagnetometerArray, Units};
use super::{read_messages_typed, stamps, ReadReport};
use crate::error::Result;

/// A step longer than this many median periods is a gap (a dropped message or
/// two is not; a stream that stops is).
pub const GAP_PERIODS: u64 = 3;

/// One topic of a log.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TopicSummary {
    pub topic: String,
    pub schema: String,
    pub messages: u64,
    /// From the median step between header stamps (log times if unstamped), Hz.
    pub rate_hz: Option<f64>,
    pub first_log_time_s: f64,
    pub last_log_time_s: f64,
    /// log time − header stamp, ms: median and largest |·| (stamped types only).
    pub stamp_offset_ms_median: Option<f64>,
    pub stamp_offset_ms_max: Option<f64>,
    /// Steps between log times longer than [`GAP_PERIODS`] median periods, and the longest, s.
    pub gaps: u64,
    pub longest_gap_s: Option<f64>,
    /// Header frame ids seen (and an Odometry's child frame).
    pub frame_ids: BTreeSet<String>,
    /// Median |B| of a MagneticField topic (or of a MultiArray's rows of three) in
    /// the message's units (T for ROS).
    pub median_field_norm: Option<f64>,
    /// Median number of values of a Float64/Float32MultiArray topic (3 per sensor
    /// for a magnetometer array).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub values_per_message: Option<usize>,
}

/// One transform on a tf topic.
#[derive(Clone, Debug, Serialize, PartialEq, Eq, PartialOrd, Ord)]
pub struct TfEdge {
    pub topic: String,
    pub parent: String,
    pub child: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Inspection {
    pub topics: Vec<TopicSummary>,
    pub tf: Vec<TfEdge>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub damage: Option<String>,
}

#[derive(Default)]
struct Acc {
    schema: String,
    log_times: Vec<u64>,
    stamps: Vec<u64>,
    offsets_ns: Vec<i64>,
    frame_ids: BTreeSet<String>,
    norms: Vec<f64>,
    values: Vec<usize>,
}

/// Header stamp and frame of a message of a type that opens with a Header, and
/// its child frame (Odometry) or field norm (MagneticField).
fn header_of(schema: &str, data: &[u8]) -> Option<(msgs::Header, Option<String>, Option<f64>)> {
    if schema == msgs::MagneticField::SCHEMA.name {
        let m = msgs::decode::<msgs::MagneticField>(data).ok()?;
        let f = m.magnetic_field;
        let norm = (f.x * f.x + f.y * f.y + f.z * f.z).sqrt();
        Some((m.header, None, Some(norm)))
    } else if schema == msgs::Odometry::SCHEMA.name {
        let o = msgs::decode::<msgs::Odometry>(data).ok()?;
        Some((o.header, Some(o.child_frame_id), None))
    } else if schema == msgs::PoseStamped::SCHEMA.name {
        Some((
            msgs::decode::<msgs::PoseStamped>(data).ok()?.header,
            None,
            None,
        ))
    } else if schema == msgs::EstimatorDiagnostics::SCHEMA.name {
        Some((
            msgs::decode::<msgs::EstimatorDiagnostics>(data)
                .ok()?
                .header,
            None,
            None,
        ))
    } else {
        None
    }
}

fn median_step(times: &[u64]) -> Option<u64> {
    let mut t = times.to_vec();
    t.sort_unstable();
    t.dedup();
    let mut steps: Vec<u64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    stamps::median(&mut steps)
}

/// Walk `path` and summarise it.
pub fn inspect(path: &Path) -> Result<Inspection> {
    let mut topics: BTreeMap<String, Acc> = BTreeMap::new();
    let mut tf = BTreeSet::new();
    let report: ReadReport = read_messages_typed(path, |topic, schema, t, data| {
        let acc = topics.entry(topic.to_string()).or_default();
        if acc.schema.is_empty() {
            acc.schema = schema.to_string();
        }
        acc.log_times.push(t);
        if schema == msgs::TfMessage::SCHEMA.name {
            if let Ok(m) = msgs::decode::<msgs::TfMessage>(data) {
                for x in m.transforms {
                    tf.insert(TfEdge {
                        topic: topic.to_string(),
                        parent: x.header.frame_id,
                        child: x.child_frame_id,
                    });
                }
            }
        } else if let Some(values) = super::profiled::multi_array_values(schema, data).flatten() {
            acc.values.push(values.len());
            acc.norms.extend(
                values
                    .chunks_exact(3)
                    .map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
                    .filter(|n| n.is_finite()),
            );
        } else if let Some((header, child, norm)) = header_of(schema, data) {
            if header.stamp != msgs::Time::default() && header.stamp.sec >= 0 {
                let stamp = header.stamp.to_nanos();
                acc.stamps.push(stamp);
                acc.offsets_ns.push(t as i64 - stamp as i64);
            }
            if acc.frame_ids.len() < 64 {
                acc.frame_ids.insert(header.frame_id);
                acc.frame_ids.extend(child);
            }
            if let Some(n) = norm.filter(|n| n.is_finite()) {
                acc.norms.push(n);
            }
        }
    })?;
    let topics = topics
        .into_iter()
        .map(|(topic, acc)| summarise(topic, acc))
        .collect();
    Ok(Inspection {
        topics,
        tf: tf.into_iter().collect(),
        metadata: report.metadata,
        damage: report.damage,
    })
}

fn summarise(topic: String, mut acc: Acc) -> TopicSummary {
    let period = median_step(if acc.stamps.len() > 1 {
        &acc.stamps
    } else {
        &acc.log_times
    });
    let mut by_log = acc.log_times.clone();
    by_log.sort_unstable();
    let log_step = median_step(&by_log);
    let long: Vec<u64> = by_log
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&d| log_step.is_some_and(|p| p > 0 && d > GAP_PERIODS * p))
        .collect();
    let ms = |ns: i64| ns as f64 * 1e-6;
    let median_offset = {
        let mut v = acc.offsets_ns.clone();
        v.sort_unstable();
        v.get(v.len() / 2).copied()
    };
    acc.norms.sort_by(f64::total_cmp);
    acc.values.sort_unstable();
    TopicSummary {
        topic,
        schema: acc.schema,
        messages: acc.log_times.len() as u64,
        rate_hz: period.filter(|&p| p > 0).map(|p| 1e9 / p as f64),
        first_log_time_s: by_log.first().map_or(0.0, |&t| t as f64 * 1e-9),
        last_log_time_s: by_log.last().map_or(0.0, |&t| t as f64 * 1e-9),
        stamp_offset_ms_median: median_offset.map(ms),
        stamp_offset_ms_max: acc.offsets_ns.iter().map(|o| o.abs()).max().map(ms),
        gaps: long.len() as u64,
        longest_gap_s: long.iter().max().map(|&d| d as f64 * 1e-9),
        frame_ids: acc.frame_ids,
        median_field_norm: acc.norms.get(acc.norms.len() / 2).copied(),
        values_per_message: acc.values.get(acc.values.len() / 2).copied(),
    }
}

/// Units of a field whose median norm is `norm`: Earth's field is 25–65 µT, so
/// tesla gives ~5·10⁻⁵, µT tens, gauss about half a unit (the decades between
/// are far apart enough that a strong local anomaly does not blur them).
pub fn units_of(norm: f64) -> Option<Units> {
    match norm {
        n if (1e-6..1e-3).contains(&n) => Some(Units::T),
        n if (0.05..10.0).contains(&n) => Some(Units::G),
        n if (10.0..1000.0).contains(&n) => Some(Units::MicroTesla),
        _ => None,
    }
}

/// A profile for reading the inspected log: its MagneticField topics (not
/// `/truth/*`) in name order — a topic with one frame a `[[magnetometer]]`, one
/// with several a `[[magnetometer_array]]` of them — and a MultiArray topic named
/// `mag…` as an array of the tf tree's leaf frames named `mag…` when they are as
/// many as its rows of three; the Odometry topic not named as truth, the tf topics,
/// the robot frame the odometry moves, a pose topic named as truth, the units from
/// the field's size.
pub fn suggest_profile(inspection: &Inspection) -> InputProfile {
    let of_type = |name: &str| {
        inspection
            .topics
            .iter()
            .filter(move |t| t.schema == name)
            .collect::<Vec<_>>()
    };
    let truthy = |t: &str| {
        let t = t.to_lowercase();
        ["truth", "ground", "gt", "vicon", "mocap"]
            .iter()
            .any(|w| t.contains(w))
    };
    let mags: Vec<&TopicSummary> = of_type(msgs::MagneticField::SCHEMA.name)
        .into_iter()
        .filter(|t| !t.topic.starts_with("/truth/"))
        .collect();
    let mut profile = InputProfile {
        tf_topics: of_type(msgs::TfMessage::SCHEMA.name)
            .iter()
            .map(|t| t.topic.clone())
            .collect(),
        ..Default::default()
    };
    if profile.tf_topics.is_empty() {
        profile.tf_topics = InputProfile::default().tf_topics;
    }
    let odometry: Vec<&TopicSummary> = of_type(msgs::Odometry::SCHEMA.name);
    if let Some(o) = odometry.iter().find(|t| !truthy(&t.topic)) {
        profile.odometry_topic = o.topic.clone();
        // The Odometry's frames are its parent and its child: the child is the robot.
        if let Some(child) = o
            .frame_ids
            .iter()
            .find(|f| !f.contains("odom") && !f.is_empty())
        {
            profile.base_frame = child.clone();
        }
    }
    let poses: Vec<&TopicSummary> = of_type(msgs::PoseStamped::SCHEMA.name)
        .into_iter()
        .chain(odometry.iter().copied())
        .filter(|t| truthy(&t.topic))
        .collect();
    if let Some(gt) = poses.first() {
        profile.ground_truth = GroundTruth {
            topic: gt.topic.clone(),
            ..Default::default()
        };
    }
    let multi: Vec<&TopicSummary> = of_type(msgs::Float64MultiArray::SCHEMA.name)
        .into_iter()
        .chain(of_type(msgs::Float32MultiArray::SCHEMA.name))
        .filter(|t| t.topic.to_lowercase().contains("mag"))
        .collect();
    let contract = multi.is_empty()
        && mags
            .iter()
            .all(|t| t.topic.starts_with(msgs::topics::MAG_PREFIX) && t.frame_ids.len() <= 1)
        && profile.odometry_topic == msgs::topics::ODOM
        && profile.base_frame == "base_link";
    if !contract {
        let (single, several): (Vec<&TopicSummary>, Vec<&TopicSummary>) =
            mags.iter().partition(|t| t.frame_ids.len() <= 1);
        profile.magnetometers = single
            .iter()
            .map(|t| Magnetometer {
                topic: t.topic.clone(),
                frame_id: t.frame_ids.iter().next().cloned(),
            })
            .collect();
        profile.arrays = several
            .iter()
            .map(|t| MagnetometerArray {
                topic: t.topic.clone(),
                frame_ids: t.frame_ids.iter().cloned().collect(),
            })
            .collect();
        let claimed: BTreeSet<String> = mags.iter().flat_map(|t| t.frame_ids.clone()).collect();
        let parents: BTreeSet<&str> = inspection.tf.iter().map(|e| e.parent.as_str()).collect();
        let leaves: Vec<String> = inspection
            .tf
            .iter()
            .map(|e| &e.child)
            .filter(|c| !parents.contains(c.as_str()) && !claimed.contains(*c))
            .filter(|c| c.to_lowercase().contains("mag"))
            .cloned()
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect();
        for t in &multi {
            if t.values_per_message == Some(3 * leaves.len()) && !leaves.is_empty() {
                profile.arrays.push(MagnetometerArray {
                    topic: t.topic.clone(),
                    frame_ids: leaves.clone(),
                });
            }
        }
        profile.units = mags
            .iter()
            .chain(multi.iter())
            .filter_map(|t| t.median_field_norm)
            .map(units_of)
            .next()
            .flatten()
            .unwrap_or_default();
    }
    profile
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_follow_the_size_of_earths_field() {
        assert_eq!(units_of(4.8e-5), Some(Units::T));
        assert_eq!(units_of(48.0), Some(Units::MicroTesla));
        assert_eq!(units_of(0.48), Some(Units::G));
        assert_eq!(units_of(0.0), None);
    }
}
