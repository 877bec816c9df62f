//! Log MCAP as the estimator reads it: the robot's input (readings, odometry,
//! extrinsics) and the truth, from the same bytes.

use estimator::log::{read_robot_input_bytes, read_truth_bytes};

use super::{kind_of, Outcome};

pub const DICTIONARY: &[&str] = &[
    "/mag/0",
    "/mag/7",
    "/odom",
    "/tf_static",
    "/ground_truth/pose",
    "/truth/calibration",
    "/joint_states",
    "base_link",
    "mag_0",
    "odom",
    "map",
    "cdr",
    "ros2msg",
    "sensor_msgs/msg/MagneticField",
    "nav_msgs/msg/Odometry",
    "tf2_msgs/msg/TFMessage",
    "geometry_msgs/msg/PoseStamped",
    "magsim",
    "\u{0}\u{0}\u{0}\u{0}",
    "\u{ff}\u{ff}\u{ff}\u{ff}",
    "\u{0}\u{1}\u{0}\u{0}",
    "\u{1}\u{0}\u{0}\u{0}",
];

pub fn run(data: &[u8]) -> Outcome {
    let input = match read_robot_input_bytes(data) {
        Ok(input) => {
            let n = input.sensors.len();
            for f in &input.frames {
                assert_eq!(f.readings_ut.len(), n);
                assert!(f
                    .readings_ut
                    .iter()
                    .flatten()
                    .all(|b| b.iter().all(|v| v.is_finite())));
            }
            assert!(input.odometry.windows(2).all(|w| w[0].t_ns <= w[1].t_ns));
            for s in &input.sensors {
                let m = s.base_from_sensor.to_homogeneous();
                assert!(m.iter().all(|v| v.is_finite()), "{}: {m}", s.frame_id);
            }
            "input Ok".to_string()
        }
        Err(e) => kind_of(&e),
    };
    let truth = match read_truth_bytes(data) {
        Ok(truth) => {
            for (t, p) in &truth.poses {
                let m = p.to_homogeneous();
                assert!(m.iter().all(|v| v.is_finite()), "pose at {t}: {m}");
            }
            "truth Ok".to_string()
        }
        Err(e) => kind_of(&e),
    };
    format!("{input} / {truth}")
}
