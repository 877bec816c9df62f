//! URDF: parse (roxmltree, urdf-rs) and validate the robot, then the derived
//! geometry a run uses and the physics URDF.

use sim::robot::Robot;

use super::{kind_of, text, Outcome};

pub const DICTIONARY: &[&str] = &[
    "<robot name=\"r\">",
    "</robot>",
    "<link name=\"base_link\">",
    "<link name=\"mag_0\"/>",
    "<link name=\"mag_1\"/>",
    "</link>",
    "<joint name=\"j\" type=\"fixed\">",
    "<joint name=\"w\" type=\"continuous\">",
    "</joint>",
    "type=\"fixed\"",
    "type=\"continuous\"",
    "type=\"revolute\"",
    "<parent link=\"base_link\"/>",
    "<child link=\"mag_0\"/>",
    "<origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>",
    "<axis xyz=\"0 1 0\"/>",
    "<collision>",
    "</collision>",
    "<geometry>",
    "</geometry>",
    "<cylinder radius=\"0.1\" length=\"0.1\"/>",
    "<box size=\"1 1 1\"/>",
    "<inertial>",
    "</inertial>",
    "<mass value=\"1\"/>",
    "<inertia ixx=\"1\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"/>",
    "<visual>",
    "</visual>",
    "xyz=",
    "rpy=",
    "radius=",
    "length=",
    "value=",
    "name=",
    "link=",
    "mag_",
    "base_link",
    "<!--",
    "-->",
    "<![CDATA[",
    "]]>",
    "&amp;",
    "&#x41;",
    "<?xml version=\"1.0\"?>",
    "\"",
    " ",
    ">",
    "<",
    "/>",
];

pub fn run(data: &[u8]) -> Outcome {
    let Some(text) = text(data) else {
        return "not UTF-8".into();
    };
    let robot = match Robot::from_str(text) {
        Ok(r) => r,
        Err(e) => return kind_of(&e),
    };
    assert!(
        robot.wheel_radius_m.is_finite() && robot.wheel_radius_m > 0.0,
        "wheel radius {}",
        robot.wheel_radius_m
    );
    assert!(
        robot.track_m.is_finite() && robot.track_m > 0.0,
        "track {}",
        robot.track_m
    );
    for s in &robot.sensors {
        let m = s.base_from_sensor.to_homogeneous();
        assert!(m.iter().all(|v| v.is_finite()), "{}: {m}", s.frame_id);
    }
    let _ = robot.physics_urdf();
    "Ok".into()
}
