//! The robot's own field declared in its URDF: `<magsim>` extension elements under
//! `<robot>`, one `<motor>` per hub motor, with the side file's keys as attributes
//! and the same meaning (vectors as three numbers, like URDF's `xyz`):
//!
//! ```xml
//! <magsim>
//!   <motor joint="front_left_wheel_joint" static_moment_am2="0 0.1 0"
//!          moment_per_amp_am2="0 0 0.004" torque_constant_nm_per_a="0.6"/>
//! </magsim>
//! ```
//!
//! urdf-rs skips elements it does not know, so the URDF stays valid for every
//! other tool. A run takes these sources unless a side file (`--robot-field`) is
//! given, which replaces them.

use super::{motor_source, FileMotor, RobotField};
use crate::error::{Error, Result};
use crate::robot::Robot;

/// The `<motor>` attributes, in the side file's names.
const ATTRIBUTES: [&str; 4] = [
    "joint",
    "static_moment_am2",
    "moment_per_amp_am2",
    "torque_constant_nm_per_a",
];

impl RobotField {
    /// The sources the URDF text of `robot` declares; `None` without `<magsim>`.
    pub fn from_urdf(text: &str, robot: &Robot) -> Result<Option<Self>> {
        let doc = roxmltree::Document::parse(text).map_err(|e| Error::Parse {
            path: None,
            line: Some(e.pos().row as usize),
            message: format!("not well-formed XML: {e}"),
        })?;
        let blocks: Vec<_> = doc
            .root_element()
            .children()
            .filter(|n| n.has_tag_name("magsim"))
            .collect();
        if blocks.is_empty() {
            return Ok(None);
        }
        let line_of = |n: roxmltree::Node| doc.text_pos_at(n.range().start).row as usize;
        let mut motors = Vec::new();
        for node in blocks
            .iter()
            .flat_map(|b| b.children())
            .filter(|n| n.is_element())
        {
            let at = |message: String| Error::Parse {
                path: None,
                line: Some(line_of(node)),
                message,
            };
            let k = motors.len();
            if !node.has_tag_name("motor") {
                return Err(at(format!(
                    "<magsim> holds <motor> elements, not <{}>",
                    node.tag_name().name()
                )));
            }
            if let Some(a) = node.attributes().find(|a| !ATTRIBUTES.contains(&a.name())) {
                return Err(at(format!(
                    "motor {k}: unknown attribute '{}' (known: {})",
                    a.name(),
                    ATTRIBUTES.join(", ")
                )));
            }
            let vector = |name: &str| -> std::result::Result<[f64; 3], String> {
                let Some(text) = node.attribute(name) else {
                    return Ok([0.0; 3]);
                };
                let v: Vec<f64> = text
                    .split_whitespace()
                    .map(str::parse)
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| format!("motor {k}: {name}=\"{text}\" is not three numbers"))?;
                <[f64; 3]>::try_from(v)
                    .map_err(|_| format!("motor {k}: {name}=\"{text}\" is not three numbers"))
            };
            let joint = node
                .attribute("joint")
                .ok_or_else(|| at(format!("motor {k}: needs joint=\"…\"")))?;
            let torque_constant = node
                .attribute("torque_constant_nm_per_a")
                .ok_or_else(|| at(format!("motor {k}: needs torque_constant_nm_per_a")))?;
            let motor = FileMotor {
                joint: joint.to_string(),
                static_moment_am2: vector("static_moment_am2").map_err(&at)?,
                moment_per_amp_am2: vector("moment_per_amp_am2").map_err(&at)?,
                torque_constant_nm_per_a: torque_constant.trim().parse().map_err(|_| {
                    at(format!(
                        "motor {k}: torque_constant_nm_per_a=\"{torque_constant}\" is not a number"
                    ))
                })?,
            };
            motors.push(motor_source(robot, k, &motor).map_err(at)?);
        }
        Ok(Some(Self { motors }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FIXTURE: &str = include_str!("../../../tests/fixtures/scout_mini_magsim.urdf");

    #[test]
    fn urdf_elements_mean_what_the_side_file_means() {
        let robot = Robot::from_str(FIXTURE).unwrap();
        let side = RobotField::from_str(
            include_str!("../../../robots/scout_mini.field.toml"),
            &robot,
        )
        .unwrap();
        assert_eq!(robot.magnetic_sources.as_ref(), Some(&side));
        assert_eq!(RobotField::from_urdf(FIXTURE, &robot).unwrap(), Some(side));
        // The shipped URDF declares none.
        let scout = Robot::scout_mini();
        assert!(scout.magnetic_sources.is_none());
    }

    #[test]
    fn bad_elements_name_their_line() {
        for (from, to, expected) in [
            (
                "torque_constant_nm_per_a=\"0.6\"/>",
                "torque_constant_nm_per_a=\"-1\"/>",
                "torque_constant_nm_per_a > 0",
            ),
            (
                "static_moment_am2=\"0 0.1 0\"",
                "static_moment_am2=\"0 0.1\"",
                "is not three numbers",
            ),
            (
                "joint=\"front_left_wheel_joint\"",
                "joint=\"front_left_wheel\"",
                "is not a wheel joint",
            ),
            (
                "<motor joint=\"front_left",
                "<motor colour=\"red\" joint=\"front_left",
                "unknown attribute 'colour'",
            ),
            (
                "<motor joint=\"front_left",
                "<coil joint=\"front_left",
                "holds <motor> elements, not <coil>",
            ),
        ] {
            let text = FIXTURE.replacen(from, to, 1);
            assert_ne!(text, FIXTURE, "{from}");
            let line = text.lines().position(|l| l.contains(to)).unwrap() + 1;
            let err = Robot::from_str(&text).unwrap_err().to_string();
            assert!(
                err.contains(&format!(":{line}: ")) && err.contains(expected),
                "{to}: {err}"
            );
        }
    }
}
