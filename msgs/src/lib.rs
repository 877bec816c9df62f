//! The magsim log contract, defined once for the writers (`sim`, the estimator's
//! output, `lab`) and the readers (`estimator`, scoring, tests): topic names, the
//! ROS 2 message types and their schemas, CDR coding; the one calibration type θ and
//! its file ([`calibration`]); the MCAP writer ([`writer`]) and the
//! temporary-file-then-rename every file goes through ([`atomic`]). See
//! docs/log-contract.md.
//!
//! A magsim log is an MCAP file in ROS 2 encoding: every channel has a `ros2msg`
//! schema (the ROS `.msg` text with its dependencies, as `ros2 bag` writes it) and
//! every message is CDR, little endian, with the 4-byte encapsulation header. The
//! structs here mirror the ROS definitions field for field, so serde + the `cdr`
//! crate produce exactly the bytes a ROS 2 node would.
//!
//! Units are SI, as ROS has them: tesla, metres, radians, seconds.

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::ser::{SerializeTuple, Serializer};
use serde::{Deserialize, Serialize};

pub mod atomic;
pub mod calibration;
mod cdr_read;
pub mod error;
mod schemas;
pub mod writer;

pub use calibration::Calibration;
pub use error::{Error, Result};
pub use schemas::Schema;
pub use writer::LogWriter;

/// Topic names of the log contract (docs/log-contract.md).
pub mod topics {
    /// Raw (distorted, noisy) reading of sensor `i`: [`mag`](super::mag_topic).
    pub const MAG_PREFIX: &str = "/mag/";
    /// Undistorted, noiseless field in the sensor frame: [`truth_mag`](super::truth_mag_topic).
    pub const TRUTH_MAG_PREFIX: &str = "/truth/mag/";
    pub const ODOM: &str = "/odom";
    pub const JOINT_STATES: &str = "/joint_states";
    pub const TF_STATIC: &str = "/tf_static";
    pub const GROUND_TRUTH_POSE: &str = "/ground_truth/pose";
    pub const TRUTH_CALIBRATION: &str = "/truth/calibration";
    pub const ESTIMATE_POSE: &str = "/estimate/pose";
    pub const ESTIMATE_CALIBRATION: &str = "/estimate/calibration";
    pub const ESTIMATE_DIAGNOSTICS: &str = "/estimate/diagnostics";
    /// Name of the metadata record holding the run's settings.
    pub const METADATA_NAME: &str = "magsim";
}

/// The message type the log contract puts on `topic` (`None` for a topic the
/// contract does not name), so a reader can tell a message of the wrong type on an
/// expected topic from one that merely fails to decode.
pub fn contract_schema(topic: &str) -> Option<&'static str> {
    use topics::*;
    if topic.starts_with(MAG_PREFIX) || topic.starts_with(TRUTH_MAG_PREFIX) {
        return Some(MagneticField::SCHEMA.name);
    }
    Some(match topic {
        ODOM => Odometry::SCHEMA.name,
        JOINT_STATES => JointState::SCHEMA.name,
        TF_STATIC => TfMessage::SCHEMA.name,
        GROUND_TRUTH_POSE | ESTIMATE_POSE => PoseStamped::SCHEMA.name,
        TRUTH_CALIBRATION | ESTIMATE_CALIBRATION => MagnetometerCalibration::SCHEMA.name,
        ESTIMATE_DIAGNOSTICS => EstimatorDiagnostics::SCHEMA.name,
        _ => return None,
    })
}

/// `/mag/<i>`.
pub fn mag_topic(i: usize) -> String {
    format!("{}{i}", topics::MAG_PREFIX)
}

/// `/truth/mag/<i>`.
pub fn truth_mag_topic(i: usize) -> String {
    format!("{}{i}", topics::TRUTH_MAG_PREFIX)
}

/// Frame of sensor `i`: `mag_<i>`.
pub fn mag_frame(i: usize) -> String {
    format!("mag_{i}")
}

/// Sensor index of a frame or topic suffix `mag_<i>` / `<i>`.
pub fn parse_mag_index(s: &str) -> Option<usize> {
    s.strip_prefix("mag_").unwrap_or(s).parse().ok()
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the run's epoch (magsim stamps start at zero).
    pub fn from_nanos(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
    pub fn to_nanos(self) -> u64 {
        self.sec.max(0) as u64 * 1_000_000_000 + u64::from(self.nanosec)
    }
    pub fn to_secs(self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3` (also used for `Point`, same layout).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Self { x, y, z }
    }
}

impl From<Vector3> for [f64; 3] {
    fn from(v: Vector3) -> Self {
        [v.x, v.y, v.z]
    }
}

/// `geometry_msgs/msg/Point`.
pub type Point = Vector3;

/// `geometry_msgs/msg/Quaternion`, Hamilton, (x, y, z, w).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

impl Pose {
    /// From a rigid transform (e.g. `map_from_base`).
    pub fn from_isometry(iso: &nalgebra::Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.into_inner().coords;
        Pose {
            position: Vector3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: Quaternion {
                x: q[0],
                y: q[1],
                z: q[2],
                w: q[3],
            },
        }
    }

    /// As a rigid transform (the quaternion normalised).
    pub fn to_isometry(&self) -> nalgebra::Isometry3<f64> {
        let (p, q) = (self.position, self.orientation);
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(p.x, p.y, p.z),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q.w, q.x, q.y, q.z,
            )),
        )
    }
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// A fixed-size `float64[N]`: CDR writes no length for fixed arrays, which serde's
/// tuple form gives; serde itself stops at 32 elements, hence this wrapper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedF64<const N: usize>(pub [f64; N]);

impl<const N: usize> Default for FixedF64<N> {
    fn default() -> Self {
        Self([0.0; N])
    }
}

impl<const N: usize> Serialize for FixedF64<N> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut tuple = serializer.serialize_tuple(N)?;
        for v in &self.0 {
            tuple.serialize_element(v)?;
        }
        tuple.end()
    }
}

impl<'de, const N: usize> Deserialize<'de> for FixedF64<N> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct FixedVisitor<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for FixedVisitor<N> {
            type Value = FixedF64<N>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "float64[{N}]")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = [0.0; N];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                Ok(FixedF64(out))
            }
        }
        deserializer.deserialize_tuple(N, FixedVisitor::<N>)
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: FixedF64<36>,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: FixedF64<36>,
}

/// `nav_msgs/msg/Odometry`: pose in `header.frame_id` (`odom`) of `child_frame_id`
/// (`base_link`), twist in `child_frame_id`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// `sensor_msgs/msg/MagneticField`, field in tesla in `header.frame_id`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MagneticField {
    pub header: Header,
    pub magnetic_field: Vector3,
    /// Row-major 3×3, T²; all zeros means "unknown" in ROS.
    pub magnetic_field_covariance: FixedF64<9>,
}

impl MagneticField {
    /// The field in µT (the estimator's unit), not checked for finiteness.
    pub fn field_ut(&self) -> nalgebra::Vector3<f64> {
        let b = &self.magnetic_field;
        nalgebra::Vector3::new(b.x, b.y, b.z) * 1e6
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    pub label: String,
    pub size: u32,
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    pub dim: Vec<MultiArrayDimension>,
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray` (no header: stamped by log time; some
/// magnetometer arrays publish all their sensors in one such message).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    pub layout: MultiArrayLayout,
    pub data: Vec<f64>,
}

/// `std_msgs/msg/Float32MultiArray`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float32MultiArray {
    pub layout: MultiArrayLayout,
    pub data: Vec<f32>,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: `child_frame_id` expressed in `header.frame_id`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `magsim_msgs/msg/MagnetometerCalibration`: θ of one sensor in the convention
/// `B_env_in_sensor = C · B_raw + b` (paper Eq. 5).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MagnetometerCalibration {
    pub frame_id: String,
    /// C, row-major, dimensionless.
    pub c: FixedF64<9>,
    /// b, tesla.
    pub b: FixedF64<3>,
}

/// `magsim_msgs/msg/EstimatorDiagnostics`: one estimator frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EstimatorDiagnostics {
    pub header: Header,
    pub method: String,
    /// Wall time of the frame's step, ms.
    pub frame_ms: f64,
    /// Mean calibrated residual against the map, µT.
    pub residual_ut: f64,
    /// Readings missing or not finite in this frame.
    pub skipped_readings: u32,
    /// RMS field gradient over the estimator's window along the weakest and the
    /// strongest floor direction, µT/m (NaN if the method does not report it).
    pub gradient_ut_per_m: FixedF64<2>,
    /// The weakest floor direction, a unit vector in `map`.
    pub weakest_direction: FixedF64<2>,
    /// Fisher information of the window's readings along those two directions,
    /// 1/m² (the xy eigenvalues of Σ JᵀJ / σ², ascending).
    pub information_per_m2: FixedF64<2>,
    /// RMS change of the readings per radian of heading, µT/rad.
    pub yaw_gradient_ut_per_rad: f64,
    /// Floor directions whose readings were left out (odometry carried them).
    pub suppressed_directions: u8,
    /// Some floor direction is degenerate (gradient below the method's threshold).
    pub degenerate: bool,
    /// `tracking`, `degraded` or `lost` (empty if the method does not report it).
    pub state: String,
    /// The window's mean normalised squared residual against the map (1 when the
    /// readings are as consistent as the method's σ says; NaN if not reported).
    pub consistency: f64,
    /// The reading scale the method weighs residuals with, µT (NaN if not reported).
    pub residual_sigma_ut: f64,
    /// Sensors off the map's extent at the estimated pose: their readings carried
    /// no information in this frame (the estimate followed odometry for them).
    pub off_map_sensors: u8,
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    pub map_load_time: Time,
    pub resolution: f32,
    pub width: u32,
    pub height: u32,
    pub origin: Pose,
}

/// `nav_msgs/msg/OccupancyGrid` (the demo's picture of a map, 0–100).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    pub header: Header,
    pub info: MapMetaData,
    pub data: Vec<i8>,
}

/// `nav_msgs/msg/Path`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub header: Header,
    pub poses: Vec<PoseStamped>,
}

/// `magsim_msgs/msg/TrajectoryError`: each method's position error against the
/// ground truth at one instant, m (NaN where a method did not run).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryError {
    pub header: Header,
    pub roslac_m: f64,
    pub rbpf_m: f64,
    pub pf_m: f64,
}

/// A ROS 2 message type magsim logs: its full name and schema text.
pub trait RosMessage: Serialize + for<'de> Deserialize<'de> {
    const SCHEMA: Schema;
}

macro_rules! ros_message {
    ($($ty:ty => $schema:ident),* $(,)?) => {
        $(impl RosMessage for $ty { const SCHEMA: Schema = schemas::$schema; })*
    };
}

ros_message! {
    MagneticField => MAGNETIC_FIELD,
    Odometry => ODOMETRY,
    JointState => JOINT_STATE,
    Float64MultiArray => FLOAT64_MULTI_ARRAY,
    Float32MultiArray => FLOAT32_MULTI_ARRAY,
    TfMessage => TF_MESSAGE,
    PoseStamped => POSE_STAMPED,
    MagnetometerCalibration => MAGNETOMETER_CALIBRATION,
    EstimatorDiagnostics => ESTIMATOR_DIAGNOSTICS,
    OccupancyGrid => OCCUPANCY_GRID,
    Path => PATH,
    TrajectoryError => TRAJECTORY_ERROR,
}

/// A message that does not decode as its schema says.
#[derive(Debug, thiserror::Error)]
#[error("cannot decode {type_name} message: {source}")]
pub struct DecodeError {
    pub type_name: &'static str,
    #[source]
    pub source: cdr::Error,
}

/// CDR-encode a message with the little-endian encapsulation header (`00 01 00 00`).
pub fn encode<M: RosMessage>(msg: &M) -> Vec<u8> {
    let mut out = Vec::with_capacity(128);
    encode_into(msg, &mut out);
    out
}

/// CDR-encode into a reused buffer (cleared first).
pub fn encode_into<M: RosMessage>(msg: &M, out: &mut Vec<u8>) {
    out.clear();
    // Serializing plain structs into a Vec cannot fail: no size limit, no I/O.
    cdr::serialize_into::<_, _, _, cdr::CdrLe>(&mut *out, msg, cdr::Infinite)
        .expect("CDR serialization into memory is infallible for magsim message types");
}

/// Decode a CDR message (either endianness, as the encapsulation header says).
/// Lengths are checked against the bytes before anything is allocated
/// ([`cdr_read`]).
pub fn decode<M: RosMessage>(bytes: &[u8]) -> Result<M, DecodeError> {
    cdr_read::from_bytes(bytes).map_err(|source| DecodeError {
        type_name: M::SCHEMA.name,
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magnetic_field_has_ros_layout() {
        let msg = MagneticField {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "mag_0".into(),
            },
            magnetic_field: Vector3 {
                x: 1.0,
                y: 2.0,
                z: 3.0,
            },
            magnetic_field_covariance: FixedF64([0.5; 9]),
        };
        let bytes = encode(&msg);
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        // header: 4 + 4 (time) + 4 (len) + 6 ("mag_0\0") = 18 → pad to 24 for f64;
        // then 3 + 9 doubles.
        assert_eq!(bytes.len(), 4 + 24 + 12 * 8);
        assert_eq!(decode::<MagneticField>(&bytes).unwrap(), msg);
    }

    #[test]
    fn odometry_round_trips() {
        let mut msg = Odometry {
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        msg.pose.covariance.0[35] = 0.25;
        msg.twist.twist.angular.z = -0.5;
        assert_eq!(decode::<Odometry>(&encode(&msg)).unwrap(), msg);
    }

    #[test]
    fn truncated_message_is_an_error() {
        let bytes = encode(&PoseStamped::default());
        assert!(decode::<PoseStamped>(&bytes[..bytes.len() - 3]).is_err());
    }

    /// A message declaring a 4 GiB string once made decoding reserve and zero 4 GiB
    /// (the `cdr` crate allocates a length before reading it; found by the fuzz
    /// `log` harness): now it is an error.
    #[test]
    fn a_string_longer_than_its_message_is_an_error_not_an_allocation() {
        let mut bytes = encode(&PoseStamped::default());
        // Encapsulation (4), stamp (8), then frame_id's length.
        bytes[12..16].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
        let e = decode::<PoseStamped>(&bytes).unwrap_err().to_string();
        assert!(e.contains("runs past the message"), "{e}");
        let mut tf = encode(&TfMessage::default());
        tf[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<TfMessage>(&tf).is_err());
    }

    /// The bounded reader decodes what `cdr` encodes, in both byte orders.
    #[test]
    fn decoding_agrees_with_the_cdr_crate() {
        let mut odom = Odometry {
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        odom.header.frame_id = "odom".into();
        odom.pose.covariance.0[7] = 0.5;
        odom.twist.twist.linear.x = 1.25;
        let joints = JointState {
            name: vec!["a".into(), "bb".into()],
            position: vec![1.0, 2.0],
            ..Default::default()
        };
        let le = encode(&odom);
        assert_eq!(decode::<Odometry>(&le).unwrap(), odom);
        assert_eq!(decode::<JointState>(&encode(&joints)).unwrap(), joints);
        let be = cdr::serialize::<_, _, cdr::CdrBe>(&joints, cdr::Infinite).unwrap();
        assert_eq!(decode::<JointState>(&be).unwrap(), joints);
        let be = cdr::serialize::<_, _, cdr::CdrBe>(&odom, cdr::Infinite).unwrap();
        assert_eq!(decode::<Odometry>(&be).unwrap(), odom);
    }

    #[test]
    fn time_round_trips_nanos() {
        let t = Time::from_nanos(12_345_678_901);
        assert_eq!(
            t,
            Time {
                sec: 12,
                nanosec: 345_678_901
            }
        );
        assert_eq!(t.to_nanos(), 12_345_678_901);
    }
}
