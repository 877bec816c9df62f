//! magsim's estimator: everything that reads a log, as it would on a real robot.
//!
//! ```text
//! survey.mcap ──> log::read_messages ──> gp (GP over sliding windows) ──> map ─┐
//! run.mcap ─────> log::read_robot_input (raw readings, odometry, tf) ─────────┤
//!                                    session::estimate: start pose, p-cal, ───┴─> localizer::drive
//!                                    one of roslac / pf / rbpf                 (sensor_model)
//!                                                     └─> output::write_estimate_log
//! run.mcap + map ─> calib (offline p-cal by batch least squares on known poses)
//! run.mcap ─────> log::read_truth ──> score::score(truth, EstimateTrack) ─> Score
//! ```
//!
//! The estimator never depends on the simulator: it sees what a robot has — raw
//! magnetometer readings, wheel odometry, the extrinsics, a map and a start pose.
//! [`sensor_model`] is the one model of a reading (and its pose Jacobian) that
//! RoSLAC, PF, RBPF, the p-cal and [`observability`] share; θ and its regressor are
//! [`magsim_msgs::calibration`]'s.

pub mod calib;
pub mod error;
pub mod gp;
pub mod localizer;
pub mod log;
pub mod map;
mod mcap_check;
mod mcap_chunk;
pub mod observability;
pub mod output;
pub mod particles;
pub mod pf;
pub mod rbpf;
pub mod reading_noise;
pub mod reading_on_map;
pub mod roslac;
pub mod score;
pub mod sensor_model;
pub mod session;
pub mod settings;
#[cfg(test)]
mod test_floor;

pub use error::{Error, Result};
