//! The robot from its URDF: wheels, magnetometer extrinsics, drive geometry.
//!
//! urdf-rs keeps links, joints and materials, so sensors are links found by name
//! (`mag_0` … `mag_<n-1>`, fixed to `base_link` through fixed joints). Wheels are the
//! continuous joints whose child links carry a cylinder collision shape.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};

mod validate;

/// A magnetometer: its frame and extrinsic.
#[derive(Clone, Debug)]
pub struct Magnetometer {
    /// Frame name, `mag_<index>`.
    pub frame_id: String,
    pub index: usize,
    /// Pose of the sensor frame in `base_link`.
    pub base_from_sensor: Isometry3<f64>,
}

/// One driven wheel.
#[derive(Clone, Debug)]
pub struct Wheel {
    pub joint: String,
    pub link: String,
    /// Wheel centre in `base_link`, m.
    pub position_in_base: Vector3<f64>,
    pub radius_m: f64,
    /// True for the left side (y > 0).
    pub left: bool,
}

/// What the simulator needs of the robot, plus the parsed URDF for physics.
#[derive(Clone, Debug)]
pub struct Robot {
    pub name: String,
    pub sensors: Vec<Magnetometer>,
    pub wheels: Vec<Wheel>,
    /// Mean wheel radius, m.
    pub wheel_radius_m: f64,
    /// Lateral distance between left and right wheel centres, m.
    pub track_m: f64,
    /// The parsed URDF.
    pub urdf: urdf_rs::Robot,
    /// The URDF text, for the log's attachment.
    pub urdf_text: String,
    /// The robot's own field as its URDF's `<magsim>` elements declare it
    /// ([`crate::robot_field`]); `None` without them.
    pub magnetic_sources: Option<crate::robot_field::RobotField>,
}

/// The Scout Mini description shipped with magsim.
pub const SCOUT_MINI_URDF: &str = include_str!("../../robots/scout_mini.urdf");

impl Robot {
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        Self::from_str(&text).map_err(|e| e.in_file(path))
    }

    #[allow(clippy::should_implement_trait)]
    pub fn from_str(text: &str) -> Result<Self> {
        // urdf-rs reports XML errors without a position; a well-formedness pass first
        // gives the line.
        if let Err(e) = roxmltree::Document::parse(text) {
            return Err(Error::Parse {
                path: None,
                line: Some(e.pos().row as usize),
                message: format!("not well-formed XML: {e}"),
            });
        }
        let urdf = urdf_rs::read_from_string(text).map_err(|e| Error::Parse {
            path: None,
            line: None,
            message: format!("not a valid URDF: {e}"),
        })?;
        Self::from_parsed(urdf, text.to_string())
    }

    /// The embedded Scout Mini.
    pub fn scout_mini() -> Self {
        Self::from_str(SCOUT_MINI_URDF).expect("the embedded Scout Mini URDF is valid")
    }

    pub fn from_parsed(urdf: urdf_rs::Robot, urdf_text: String) -> Result<Self> {
        validate::check(&urdf, &urdf_text)?;
        let invalid = |what: String| Error::Invalid { what };
        if !urdf.links.iter().any(|l| l.name == "base_link") {
            return Err(invalid("the URDF has no link 'base_link'".into()));
        }
        let mut sensors = Vec::new();
        for link in &urdf.links {
            let Some(index) = link
                .name
                .strip_prefix("mag_")
                .and_then(|s| s.parse::<usize>().ok())
            else {
                continue;
            };
            let base_from_sensor = base_from_link(&urdf, &link.name)?;
            sensors.push(Magnetometer {
                frame_id: link.name.clone(),
                index,
                base_from_sensor,
            });
        }
        sensors.sort_by_key(|s| s.index);
        if sensors.is_empty() {
            return Err(invalid(
                "the URDF has no magnetometer links (mag_0, mag_1, …)".into(),
            ));
        }
        if sensors.iter().enumerate().any(|(i, s)| s.index != i) {
            return Err(invalid(
                "magnetometer links must be numbered mag_0 … mag_<n-1> without gaps".into(),
            ));
        }
        let mut wheels = Vec::new();
        for joint in urdf
            .joints
            .iter()
            .filter(|j| j.joint_type == urdf_rs::JointType::Continuous)
        {
            let link = urdf
                .links
                .iter()
                .find(|l| l.name == joint.child.link)
                .ok_or_else(|| {
                    invalid(format!(
                        "joint '{}' names a child link '{}' that does not exist",
                        joint.name, joint.child.link
                    ))
                })?;
            let radius = link.collision.iter().find_map(|c| match c.geometry {
                urdf_rs::Geometry::Cylinder { radius, .. } => Some(radius),
                _ => None,
            });
            let Some(radius_m) = radius else { continue };
            if joint.parent.link != "base_link" {
                return Err(invalid(format!(
                    "wheel joint '{}' must hang from base_link",
                    joint.name
                )));
            }
            let axis = Vector3::from(joint.axis.xyz.0);
            if (axis.normalize() - Vector3::y()).norm() > 1e-6
                || radius_m.is_nan()
                || radius_m <= 0.0
            {
                return Err(invalid(format!(
                    "wheel joint '{}' must turn about +y with a positive radius",
                    joint.name
                )));
            }
            let position_in_base = Vector3::from(joint.origin.xyz.0);
            wheels.push(Wheel {
                joint: joint.name.clone(),
                link: link.name.clone(),
                position_in_base,
                radius_m,
                left: position_in_base.y > 0.0,
            });
        }
        let (left, right) = (
            wheels.iter().filter(|w| w.left).count(),
            wheels.iter().filter(|w| !w.left).count(),
        );
        if left == 0 || right == 0 {
            return Err(invalid("the URDF needs wheels (continuous joints about y with cylinder links) on both sides".into()));
        }
        let wheel_radius_m = wheels.iter().map(|w| w.radius_m).sum::<f64>() / wheels.len() as f64;
        let mean_y = |left: bool| {
            let ws: Vec<_> = wheels.iter().filter(|w| w.left == left).collect();
            ws.iter().map(|w| w.position_in_base.y).sum::<f64>() / ws.len() as f64
        };
        let track_m = mean_y(true) - mean_y(false);
        let mut robot = Self {
            name: urdf.name.clone(),
            sensors,
            wheels,
            wheel_radius_m,
            track_m,
            urdf,
            urdf_text,
            magnetic_sources: None,
        };
        robot.magnetic_sources =
            crate::robot_field::RobotField::from_urdf(&robot.urdf_text, &robot)?;
        Ok(robot)
    }

    /// The URDF without the magnetometer links, for physics: they are massless and
    /// fixed, so they would only add bodies.
    pub fn physics_urdf(&self) -> urdf_rs::Robot {
        let mut urdf = self.urdf.clone();
        let is_sensor = |name: &str| name.starts_with("mag_");
        urdf.links.retain(|l| !is_sensor(&l.name));
        urdf.joints.retain(|j| !is_sensor(&j.child.link));
        urdf
    }
}

/// A URDF pose as an isometry (rpy = fixed-axis roll, pitch, yaw: R = Rz·Ry·Rx).
pub fn isometry_of(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [r, p, yaw] = pose.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

/// Chain fixed joints from `base_link` to `link`.
fn base_from_link(urdf: &urdf_rs::Robot, link: &str) -> Result<Isometry3<f64>> {
    let mut pose = Isometry3::identity();
    let mut current = link.to_string();
    for _ in 0..urdf.joints.len() + 1 {
        if current == "base_link" {
            return Ok(pose);
        }
        let joint = urdf
            .joints
            .iter()
            .find(|j| j.child.link == current)
            .ok_or_else(|| Error::Invalid {
                what: format!("link '{link}' is not connected to base_link"),
            })?;
        if joint.joint_type != urdf_rs::JointType::Fixed {
            return Err(Error::Invalid {
                what: format!(
                    "sensor link '{link}' must be fixed to base_link (joint '{}' is not fixed)",
                    joint.name
                ),
            });
        }
        pose = isometry_of(&joint.origin) * pose;
        current = joint.parent.link.clone();
    }
    Err(Error::Invalid {
        what: format!("the joints above link '{link}' form a cycle"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scout_mini_has_eight_sensors_and_its_public_geometry() {
        let robot = Robot::scout_mini();
        assert_eq!(robot.sensors.len(), 8);
        assert_eq!(robot.wheels.len(), 4);
        assert!((robot.track_m - 0.417).abs() < 1e-9);
        assert!((robot.wheel_radius_m - 0.12).abs() < 1e-9);
        let front = robot
            .sensors
            .iter()
            .filter(|s| s.base_from_sensor.translation.x > 0.0)
            .count();
        assert_eq!(front, 4);
        // mag_2 is mounted upside down: its z axis points down in base_link.
        let z = robot.sensors[2].base_from_sensor.rotation * Vector3::z();
        assert!((z + Vector3::z()).norm() < 1e-6);
        let mass: f64 = robot.urdf.links.iter().map(|l| l.inertial.mass.value).sum();
        assert!((mass - 23.0).abs() < 1e-9);
    }

    #[test]
    fn malformed_urdf_is_an_error() {
        assert!(Robot::from_str("<robot name='x'><link name='base_link'>").is_err());
        let no_sensors = "<robot name='x'><link name='base_link'/></robot>";
        assert!(Robot::from_str(no_sensors)
            .unwrap_err()
            .to_string()
            .contains("magnetometer"));
    }
}
