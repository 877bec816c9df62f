//! magsim's generator: a warehouse world, a Scout Mini from its URDF, rapier
//! physics, magnetometers with known distortion, and an MCAP log of it all.
//!
//! Data flow of one run ([`run::generate`]):
//!
//! ```text
//! world.toml ──> World ──> steel::world_dipoles ──> field::FieldModel ─┐
//!           └──> World::obstacles ──┐                                  │
//! robot.urdf ──> Robot ─────────────┴─> physics::Physics ──> poses ────┤
//!                                        (skid steer, route follower)   │
//!        sensors: B_raw = C⁻¹ (Rᵀ M(p) − b) + n, wheel odometry <──────┘
//!                                   └──> magsim_msgs::LogWriter (MCAP, ROS 2)
//! ```
//!
//! Pure math (field, steel, sensors, follower) has no I/O; loading and writing sit
//! at the edges (`from_file`, [`run`] through `magsim_msgs::LogWriter`).

pub mod changes;
pub mod disturbance;
pub mod drive;
pub mod error;
pub mod field;
pub mod field_stats;
pub mod physics;
pub mod profile;
pub mod robot;
pub mod robot_field;
pub mod run;
pub mod sensor_model;
pub mod sensors;
pub mod steel;
pub mod timing;
pub mod world;
pub mod worldgen;

pub use error::{Error, Result};
