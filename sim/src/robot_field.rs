//! The robot's own field (`magsim generate --robot-field FILE`): each hub motor is a
//! point dipole at its wheel's centre with a static moment (its permanent magnets)
//! plus a moment proportional to its current (its windings), the current computed
//! from the physics as torque / torque constant — ArduPilot's `compassmot` model of
//! motor interference (a field vector scaled by current), per motor.
//!
//! The side file, TOML; moments in `base_link` (the stator turns with the robot,
//! not with the wheel):
//!
//! ```toml
//! [[motor]]
//! joint = "front_left_wheel_joint"     # a wheel joint of the URDF
//! static_moment_am2 = [0.0, 0.05, 0.0] # A·m²
//! moment_per_amp_am2 = [0.0, 0.0, 0.002]   # A·m² per A
//! torque_constant_nm_per_a = 0.6       # N·m per A
//! ```
//!
//! On a dipole's axis `B = 2 · 10⁻⁷ m / r³` T: 0.05 A·m² at 0.3 m is 0.37 µT. The
//! field is written alone to `/truth/robot_field/<i>` (in `mag_<i>`) and added to
//! the environment field the sensor reads; `/truth/mag/<i>` stays the building's.

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

use crate::error::{Error, Result};
use crate::field::{dipole_field, Dipole};
use crate::robot::Robot;

mod urdf;

/// `/truth/robot_field/<i>`: the robot's own field at sensor i, in `mag_<i>`.
pub fn truth_topic(index: usize) -> String {
    format!("/truth/robot_field/{index}")
}

/// One hub motor as a magnetic source.
#[derive(Clone, Debug, PartialEq)]
pub struct MotorSource {
    /// Index of its wheel in the robot's wheel order (the order of motor torques).
    pub wheel: usize,
    /// Its wheel's centre in `base_link`, m.
    pub position_in_base_m: Vector3<f64>,
    pub static_moment_am2: Vector3<f64>,
    pub moment_per_amp_am2: Vector3<f64>,
    pub torque_constant_nm_per_a: f64,
}

impl MotorSource {
    /// The motor's moment at a torque, A·m²: `m₀ + (τ / k_t) · m_I`.
    pub fn moment_am2(&self, torque_nm: f64) -> Vector3<f64> {
        self.static_moment_am2
            + self.moment_per_amp_am2 * (torque_nm / self.torque_constant_nm_per_a)
    }
}

/// The robot's magnetic sources.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotField {
    pub motors: Vec<MotorSource>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileField {
    motor: Vec<FileMotor>,
}

/// One motor as the side file (or a URDF `<magsim>` element) declares it.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileMotor {
    joint: String,
    #[serde(default)]
    static_moment_am2: [f64; 3],
    #[serde(default)]
    moment_per_amp_am2: [f64; 3],
    torque_constant_nm_per_a: f64,
}

impl RobotField {
    pub fn from_file(path: &Path, robot: &Robot) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        Self::from_str(&text, robot).map_err(|e| e.in_file(path))
    }

    /// Parse the side file against `robot` (its wheel joints place the motors).
    pub fn from_str(text: &str, robot: &Robot) -> Result<Self> {
        let parsed: FileField = toml::from_str(text).map_err(|e| Error::Parse {
            path: None,
            line: e.span().map(|s| magsim_msgs::error::line_of(text, s.start)),
            message: e.message().to_string(),
        })?;
        // The n-th `joint =` line is the n-th motor's (errors name it).
        let joint_lines: Vec<usize> = text
            .lines()
            .enumerate()
            .filter(|(_, l)| {
                l.trim_start()
                    .strip_prefix("joint")
                    .is_some_and(|r| r.trim_start().starts_with('='))
            })
            .map(|(i, _)| i + 1)
            .collect();
        let motors = parsed
            .motor
            .iter()
            .enumerate()
            .map(|(k, m)| {
                motor_source(robot, k, m).map_err(|message| Error::Parse {
                    path: None,
                    line: joint_lines.get(k).copied(),
                    message,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { motors })
    }

    /// The field at `p_in_base_m`, T in `base_link`, with the wheels' motor torques
    /// (N·m, in the robot's wheel order; a missing one counts as 0).
    pub fn field_in_base_t(&self, p_in_base_m: Vector3<f64>, torques_nm: &[f64]) -> Vector3<f64> {
        field_of(&self.dipoles_in_base(torques_nm), p_in_base_m)
    }

    /// The motors as dipoles in `base_link` at these torques (the order of
    /// [`Robot::wheels`]; a missing torque is 0).
    pub fn dipoles_in_base(&self, torques_nm: &[f64]) -> Vec<Dipole> {
        self.motors
            .iter()
            .map(|m| {
                let torque = torques_nm.get(m.wheel).copied().unwrap_or(0.0);
                let moment = m.moment_am2(torque);
                let p = m.position_in_base_m;
                Dipole {
                    position: [p.x, p.y, p.z],
                    moment: [moment.x, moment.y, moment.z],
                }
            })
            .collect()
    }
}

/// Motor `k` placed at its wheel and checked; the error says why, for the
/// caller to place on its line.
fn motor_source(
    robot: &Robot,
    k: usize,
    m: &FileMotor,
) -> std::result::Result<MotorSource, String> {
    let wheel = robot
        .wheels
        .iter()
        .position(|w| w.joint == m.joint)
        .ok_or_else(|| {
            format!(
                "motor {k}: '{}' is not a wheel joint of robot '{}' (it has: {})",
                m.joint,
                robot.name,
                robot
                    .wheels
                    .iter()
                    .map(|w| w.joint.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;
    let finite = m
        .static_moment_am2
        .iter()
        .chain(&m.moment_per_amp_am2)
        .all(|v| v.is_finite());
    if !(finite && m.torque_constant_nm_per_a.is_finite() && m.torque_constant_nm_per_a > 0.0) {
        return Err(format!(
            "motor {k} ({}): moments must be finite and torque_constant_nm_per_a > 0",
            m.joint
        ));
    }
    Ok(MotorSource {
        wheel,
        position_in_base_m: robot.wheels[wheel].position_in_base,
        static_moment_am2: Vector3::from(m.static_moment_am2),
        moment_per_amp_am2: Vector3::from(m.moment_per_amp_am2),
        torque_constant_nm_per_a: m.torque_constant_nm_per_a,
    })
}

/// The field of [`RobotField::dipoles_in_base`] at a point of `base_link`, T.
pub fn field_of(dipoles: &[Dipole], p_in_base_m: Vector3<f64>) -> Vector3<f64> {
    dipoles
        .iter()
        .map(|d| {
            Vector3::from(dipole_field(
                d,
                [p_in_base_m.x, p_in_base_m.y, p_in_base_m.z],
            ))
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scout_field(text: &str) -> Result<RobotField> {
        RobotField::from_str(text, &Robot::scout_mini())
    }

    #[test]
    fn a_motor_is_a_dipole_whose_moment_follows_its_current() {
        let robot = Robot::scout_mini();
        let field = scout_field(
            "[[motor]]\njoint = \"rear_left_wheel_joint\"\nstatic_moment_am2 = [0, 0, 0.05]\nmoment_per_amp_am2 = [0, 0, 0.002]\ntorque_constant_nm_per_a = 0.6\n",
        )
        .unwrap();
        let wheel = robot
            .wheels
            .iter()
            .position(|w| w.joint == "rear_left_wheel_joint")
            .unwrap();
        let centre = robot.wheels[wheel].position_in_base;
        // On the moment's axis, 0.3 m above the wheel centre: B_z = 2·10⁻⁷ m / r³,
        // with m = 0.05 + (3 N·m / 0.6 N·m/A) · 0.002 = 0.06 A·m².
        let mut torques = vec![0.0; robot.wheels.len()];
        torques[wheel] = 3.0;
        let b = field.field_in_base_t(centre + Vector3::new(0.0, 0.0, 0.3), &torques);
        let want = 2e-7 * 0.06 / 0.3f64.powi(3);
        assert!(
            (b.z - want).abs() < 1e-15 && b.xy().norm() < 1e-18,
            "{b} vs {want}"
        );
        // In the equatorial plane, 0.4 m to the side: B = −10⁻⁷ m / r³, at rest.
        let b = field.field_in_base_t(centre + Vector3::new(0.4, 0.0, 0.0), &[]);
        assert!((b.z + 1e-7 * 0.05 / 0.4f64.powi(3)).abs() < 1e-15);
    }

    #[test]
    fn bad_side_files_name_the_line() {
        let e = scout_field("[[motor]]\njoint = \"left_wheel\"\ntorque_constant_nm_per_a = 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains(":2:") && e.contains("not a wheel joint"), "{e}");
        let e = scout_field(
            "[[motor]]\njoint = \"rear_left_wheel_joint\"\ntorque_constant_nm_per_a = 1\n[[motor]]\njoint = \"rear_right_wheel_joint\"\ntorque_constant_nm_per_a = -1\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(":5:") && e.contains("torque_constant"), "{e}");
        let e = scout_field("[[motor]]\njoint = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains(":2:"), "{e}");
    }
}
