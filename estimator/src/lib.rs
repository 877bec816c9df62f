//! magsim's estimator: everything that reads a log, as it would on a real robot.
//!
//! ```text
//! survey.mcap ──> log::read_messages ──> map (GP over sliding windows) ─┐
//! run.mcap ─────> log::read_robot_input (raw readings, odometry, tf) ───┴─> localizer::drive
//!                                                                   (RoSLAC, PF, RBPF)
//! run.mcap + map ─> calib (offline p-cal by batch least squares on known poses)
//! run.mcap ─────> log::read_truth (scoring only) ──────────────────────────> score
//! ```
//!
//! The estimator never depends on the simulator: it sees what a robot has — raw
//! magnetometer readings, wheel odometry, the extrinsics, a map and a start pose.

pub mod calib;
pub mod error;
pub mod gp;
pub mod localizer;
pub mod log;
pub mod map;
pub mod observability;
pub mod pf;
pub mod roslac;
pub mod score;

pub use error::{Error, Result};
