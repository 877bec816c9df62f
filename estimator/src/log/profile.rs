//! Input profiles: how a log that is not magsim's maps onto what the estimators
//! read — magnetometer topics (one per sensor), the robot's frame and the tf chains
//! that place each sensor on it, the odometry topic, the ground-truth topic and the
//! field's units. `magsim inspect --log` suggests one; `--profile FILE` on
//! `estimate` and `score` uses it.
//!
//! ```toml
//! base_frame = "base_link"                   # default
//! odometry_topic = "/wheel/odometry"         # default /odom
//! tf_topics = ["/tf_static", "/tf"]          # default both
//! units = "T"                                # T (ROS), uT or G; default T
//!
//! [[magnetometer]]                           # sensor 0, 1, … in this order
//! topic = "/sensors/mag_array/a"
//! frame_id = "mag_a"                         # default: the messages' header frame_id
//!
//! [[magnetometer_array]]                     # then these sensors, in this order
//! topic = "/mag_array"                       # several sensors on one topic:
//! frame_ids = ["mag_b", "mag_c"]             # their frames on the tf tree
//!
//! [ground_truth]                             # for score (and the start pose)
//! topic = "/vicon/pose"                      # PoseStamped or Odometry (by the channel's type)
//! # or: tf_parent = "map", tf_child = "base_link" on the tf topics
//! ```
//!
//! A `[[magnetometer_array]]` topic carries either `sensor_msgs/MagneticField`
//! messages of several sensors, each message one sensor by its header `frame_id`,
//! or `std_msgs/Float64MultiArray` / `Float32MultiArray` messages holding x, y, z
//! of every sensor in `frame_ids` order (3 values per sensor after `data_offset`).
//! A MultiArray has no header: its readings are stamped with their log time.
//!
//! No profile (or one without magnetometers) is magsim's own contract:
//! `/mag/<i>` with `base_link → mag_<i>` on `/tf_static`, `/odom`,
//! `/ground_truth/pose` (docs/log-contract.md). Each sensor's extrinsic is the
//! composition of the transforms from `base_frame` down to its frame
//! (`base_link → board → mag_a`), the first of each edge on the tf topics (sensor
//! mounts are static).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Units of the magnetometer messages' field.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
pub enum Units {
    /// Tesla, as `sensor_msgs/MagneticField` specifies.
    #[default]
    T,
    #[serde(rename = "uT")]
    MicroTesla,
    /// Gauss (1 G = 100 µT), as some drivers publish.
    G,
}

impl Units {
    /// Factor from these units to µT.
    pub fn to_ut(self) -> f64 {
        match self {
            Units::T => 1e6,
            Units::MicroTesla => 1.0,
            Units::G => 100.0,
        }
    }
}

/// One magnetometer of a profile.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Magnetometer {
    pub topic: String,
    /// Its frame on the tf tree; default the messages' header `frame_id`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_id: Option<String>,
}

/// Several magnetometers on one topic (see the module doc).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MagnetometerArray {
    pub topic: String,
    /// The sensors' frames on the tf tree, in the order they are numbered (and,
    /// for a MultiArray, the order of their x, y, z in `data`).
    pub frame_ids: Vec<String>,
}

/// Where the ground truth is.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct GroundTruth {
    /// A `geometry_msgs/msg/PoseStamped` or `nav_msgs/msg/Odometry` topic of
    /// `base_frame` in `map`. Default `/ground_truth/pose`; ignored with `tf_child`.
    pub topic: String,
    /// Truth from the tf topics instead: the transform `tf_parent → tf_child`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tf_parent: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tf_child: Option<String>,
}

impl Default for GroundTruth {
    fn default() -> Self {
        Self {
            topic: magsim_msgs::topics::GROUND_TRUTH_POSE.into(),
            tf_parent: None,
            tf_child: None,
        }
    }
}

/// An input profile (see the module doc).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct InputProfile {
    /// The robot's frame, default `base_link`.
    pub base_frame: String,
    /// Odometry (`nav_msgs/msg/Odometry`, planar pose used), default `/odom`.
    pub odometry_topic: String,
    /// `tf2_msgs/msg/TFMessage` topics the extrinsics (and a TF truth) come from.
    pub tf_topics: Vec<String>,
    pub units: Units,
    #[serde(rename = "magnetometer", skip_serializing_if = "Vec::is_empty")]
    pub magnetometers: Vec<Magnetometer>,
    /// Topics carrying several sensors; numbered after `magnetometers`.
    #[serde(rename = "magnetometer_array", skip_serializing_if = "Vec::is_empty")]
    pub arrays: Vec<MagnetometerArray>,
    pub ground_truth: GroundTruth,
}

impl Default for InputProfile {
    fn default() -> Self {
        Self {
            base_frame: "base_link".into(),
            odometry_topic: magsim_msgs::topics::ODOM.into(),
            tf_topics: vec![magsim_msgs::topics::TF_STATIC.into(), "/tf".into()],
            units: Units::T,
            magnetometers: Vec::new(),
            arrays: Vec::new(),
            ground_truth: GroundTruth::default(),
        }
    }
}

impl InputProfile {
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        Self::from_text(&text).map_err(|what| Error::Invalid {
            what: format!("{}{what}", path.display()),
        })
    }

    /// Parsed and checked; the error is `:LINE: message` or `: message`, to follow
    /// the file's name.
    pub fn from_text(text: &str) -> std::result::Result<Self, String> {
        let profile: InputProfile = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| format!(":{}", magsim_msgs::error::line_of(text, s.start)))
                .unwrap_or_default();
            format!("{line}: {}", e.message().trim())
        })?;
        let topics: Vec<&str> = profile
            .magnetometers
            .iter()
            .map(|m| m.topic.as_str())
            .chain(profile.arrays.iter().map(|a| a.topic.as_str()))
            .collect();
        for (i, t) in topics.iter().enumerate() {
            if topics[..i].contains(t) {
                return Err(format!(": magnetometer topic {t} appears twice"));
            }
        }
        let frames: Vec<&str> = profile
            .magnetometers
            .iter()
            .filter_map(|m| m.frame_id.as_deref())
            .chain(
                profile
                    .arrays
                    .iter()
                    .flat_map(|a| a.frame_ids.iter().map(String::as_str)),
            )
            .collect();
        for (i, f) in frames.iter().enumerate() {
            if frames[..i].contains(f) {
                return Err(format!(": magnetometer frame {f} appears twice"));
            }
        }
        if let Some(a) = profile.arrays.iter().find(|a| a.frame_ids.is_empty()) {
            return Err(format!(
                ": [[magnetometer_array]] {} needs its sensors' frame_ids",
                a.topic
            ));
        }
        let default = InputProfile::default();
        let input_keys_set = profile.base_frame != default.base_frame
            || profile.odometry_topic != default.odometry_topic
            || profile.units != default.units;
        if profile.is_contract() && input_keys_set {
            return Err(": base_frame, odometry_topic and units need [[magnetometer]] or [[magnetometer_array]] entries (without them the log is read as magsim's contract: /mag/<i>, /odom, /tf_static)".into());
        }
        if profile.ground_truth.tf_parent.is_some() != profile.ground_truth.tf_child.is_some() {
            return Err(": [ground_truth] needs both tf_parent and tf_child, or neither".into());
        }
        Ok(profile)
    }

    /// The robot input is magsim's own contract (no magnetometers named): read by
    /// the contract's reader.
    pub fn is_contract(&self) -> bool {
        self.magnetometers.is_empty() && self.arrays.is_empty()
    }

    /// How many sensors the profile names.
    pub fn sensor_count(&self) -> usize {
        self.magnetometers.len() + self.arrays.iter().map(|a| a.frame_ids.len()).sum::<usize>()
    }

    /// The ground truth is the contract's `/ground_truth/pose` (and `/truth/calibration`).
    pub fn is_contract_truth(&self) -> bool {
        self.ground_truth == GroundTruth::default()
    }

    /// The profile as TOML text.
    pub fn to_text(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

/// Transforms of a tf tree, child → (parent, parent_from_child); the first of each
/// edge is kept.
#[derive(Clone, Debug, Default)]
pub struct TfTree {
    pub edges: BTreeMap<String, (String, Isometry3<f64>)>,
}

impl TfTree {
    pub fn insert(&mut self, parent: &str, child: &str, pose: Isometry3<f64>) {
        self.edges
            .entry(child.to_string())
            .or_insert_with(|| (parent.to_string(), pose));
    }

    /// `root_from_frame`, composed along the chain `root → … → frame`.
    pub fn resolve(&self, root: &str, frame: &str) -> Option<Isometry3<f64>> {
        let mut pose = Isometry3::identity();
        let mut at = frame.to_string();
        // A tree has at most as many steps as edges; more is a cycle.
        for _ in 0..=self.edges.len() {
            if at == root {
                return Some(pose);
            }
            let (parent, parent_from_at) = self.edges.get(&at)?;
            pose = parent_from_at * pose;
            at = parent.clone();
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn a_chain_is_composed_parent_first() {
        let mut tf = TfTree::default();
        let board = Isometry3::from_parts(
            Translation3::new(0.2, 0.0, 0.1),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let sensor = Isometry3::translation(0.05, 0.0, 0.0);
        tf.insert("base_link", "board", board);
        tf.insert("board", "mag_a", sensor);
        let p = tf.resolve("base_link", "mag_a").unwrap();
        // 5 cm along the board's x, which is base_link's y.
        assert!((p.translation.vector - Vector3::new(0.2, 0.05, 0.1)).norm() < 1e-12);
        assert!(tf.resolve("base_link", "nowhere").is_none());
        tf.insert("mag_a", "base_link", sensor);
        assert!(tf.resolve("odom", "mag_a").is_none(), "a cycle ends");
    }

    #[test]
    fn profiles_parse_with_defaults_and_refuse_typos() {
        let p = InputProfile::from_text(
            "units = \"uT\"\n[[magnetometer]]\ntopic = \"/a\"\n[ground_truth]\ntf_parent = \"map\"\ntf_child = \"base_link\"\n",
        )
        .unwrap();
        assert_eq!(p.units.to_ut(), 1.0);
        assert_eq!(p.odometry_topic, "/odom");
        assert_eq!(InputProfile::from_text(&p.to_text()).unwrap(), p);
        let e = InputProfile::from_text("unit = \"T\"\n").unwrap_err();
        assert!(e.starts_with(":1:"), "{e}");
        assert!(InputProfile::from_text("units = \"mT\"\n").is_err());
        assert!(InputProfile::from_text("[ground_truth]\ntf_child = \"b\"\n").is_err());
        assert!(InputProfile::default().is_contract());
    }
}
