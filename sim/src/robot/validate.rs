//! Every number of a URDF checked for being finite and in range before the robot
//! is built from it: poses, axes, masses, inertias, shapes, joint limits. urdf-rs
//! reads `nan` and `inf` as numbers, and a NaN joint origin once gave NaN sensor
//! extrinsics (found by the fuzz `urdf` harness). Errors name the link or joint and
//! the line where its element starts.

use urdf_rs::{Geometry, Pose};

use crate::error::{Error, Result};

/// Largest coordinate or size in a robot description, m.
pub const MAX_ROBOT_EXTENT_M: f64 = 100.0;
/// Largest angle in an `rpy`, rad (angles wrap; larger ones are a slip).
pub const MAX_ANGLE_RAD: f64 = 1e3;
/// Largest link mass, kg, and inertia component, kg·m².
pub const MAX_MASS_KG: f64 = 1e6;
pub const MAX_INERTIA: f64 = 1e6;
/// Largest joint limit value (position, effort, velocity, damping, friction).
pub const MAX_JOINT_VALUE: f64 = 1e9;

/// Check every number of `urdf`; `text` is the file, to give lines.
pub(super) fn check(urdf: &urdf_rs::Robot, text: &str) -> Result<()> {
    for link in &urdf.links {
        let at = |what: String| located(text, "link", &link.name, what);
        let i = &link.inertial;
        pose(&i.origin).map_err(|w| at(format!("inertial origin {w}")))?;
        in_range("mass", i.mass.value, 0.0, MAX_MASS_KG).map_err(at)?;
        let inertia = [
            i.inertia.ixx,
            i.inertia.ixy,
            i.inertia.ixz,
            i.inertia.iyy,
            i.inertia.iyz,
            i.inertia.izz,
        ];
        for v in inertia {
            in_range("inertia", v, -MAX_INERTIA, MAX_INERTIA).map_err(at)?;
        }
        for (origin, geometry) in link
            .collision
            .iter()
            .map(|c| (&c.origin, &c.geometry))
            .chain(link.visual.iter().map(|v| (&v.origin, &v.geometry)))
        {
            pose(origin).map_err(|w| at(format!("shape origin {w}")))?;
            shape(geometry).map_err(at)?;
        }
    }
    for joint in &urdf.joints {
        let at = |what: String| located(text, "joint", &joint.name, what);
        pose(&joint.origin).map_err(|w| at(format!("origin {w}")))?;
        for v in joint.axis.xyz.0 {
            in_range("axis", v, -MAX_ROBOT_EXTENT_M, MAX_ROBOT_EXTENT_M).map_err(at)?;
        }
        let l = &joint.limit;
        for (k, v) in [
            ("limit lower", l.lower),
            ("limit upper", l.upper),
            ("limit effort", l.effort),
            ("limit velocity", l.velocity),
        ] {
            in_range(k, v, -MAX_JOINT_VALUE, MAX_JOINT_VALUE).map_err(at)?;
        }
        if let Some(d) = &joint.dynamics {
            in_range("damping", d.damping, -MAX_JOINT_VALUE, MAX_JOINT_VALUE).map_err(at)?;
            in_range("friction", d.friction, -MAX_JOINT_VALUE, MAX_JOINT_VALUE).map_err(at)?;
        }
    }
    Ok(())
}

fn in_range(name: &str, v: f64, min: f64, max: f64) -> std::result::Result<(), String> {
    if (min..=max).contains(&v) {
        Ok(())
    } else {
        Err(format!("{name} must be in [{min}, {max}], got {v}"))
    }
}

fn pose(p: &Pose) -> std::result::Result<(), String> {
    for v in p.xyz.0 {
        in_range("xyz", v, -MAX_ROBOT_EXTENT_M, MAX_ROBOT_EXTENT_M)?;
    }
    for v in p.rpy.0 {
        in_range("rpy", v, -MAX_ANGLE_RAD, MAX_ANGLE_RAD)?;
    }
    Ok(())
}

fn shape(g: &Geometry) -> std::result::Result<(), String> {
    let size = |k: &str, v: f64| in_range(k, v, 0.0, MAX_ROBOT_EXTENT_M);
    match g {
        Geometry::Box { size: s } => s.0.iter().try_for_each(|&v| size("box size", v)),
        Geometry::Cylinder { radius, length } | Geometry::Capsule { radius, length } => {
            size("radius", *radius)?;
            size("length", *length)
        }
        Geometry::Sphere { radius } => size("radius", *radius),
        Geometry::Mesh { scale, .. } => scale
            .iter()
            .flat_map(|s| s.0)
            .try_for_each(|v| in_range("mesh scale", v, -MAX_ROBOT_EXTENT_M, MAX_ROBOT_EXTENT_M)),
    }
}

/// An error naming the element and, where the text shows it, its line.
fn located(text: &str, element: &str, name: &str, what: String) -> Error {
    let line = [format!("name=\"{name}\""), format!("name='{name}'")]
        .iter()
        .filter_map(|pattern| {
            text.match_indices(pattern.as_str())
                .map(|(i, _)| i)
                .find(|&i| {
                    text[..i]
                        .rfind('<')
                        .is_some_and(|t| text[t + 1..].starts_with(element))
                })
        })
        .min()
        .map(|i| magsim_msgs::error::line_of(text, i));
    Error::Invalid {
        what: match line {
            Some(l) => format!("line {l}: {element} '{name}': {what}"),
            None => format!("{element} '{name}': {what}"),
        },
    }
}

#[cfg(test)]
mod tests {
    use crate::robot::{Robot, SCOUT_MINI_URDF};

    /// A `nan` in a sensor joint's origin was accepted and made the extrinsic NaN
    /// (fuzz `urdf` harness); it is now refused with the joint and its line.
    #[test]
    fn a_nan_or_infinite_number_in_a_urdf_is_refused_with_its_line() {
        let first = SCOUT_MINI_URDF
            .find("<origin xyz=\"")
            .expect("the Scout Mini has origins");
        let start = first + "<origin xyz=\"".len();
        let end = start + SCOUT_MINI_URDF[start..].find(' ').unwrap();
        let text = format!(
            "{}nan{}",
            &SCOUT_MINI_URDF[..start],
            &SCOUT_MINI_URDF[end..]
        );
        let e = Robot::from_str(&text).unwrap_err().to_string();
        assert!(e.contains("xyz must be in") && e.contains("got NaN"), "{e}");
        assert!(e.starts_with("line "), "{e}");
        let text = SCOUT_MINI_URDF.replacen("radius=\"0.12\"", "radius=\"1e400\"", 1);
        let e = Robot::from_str(&text).unwrap_err().to_string();
        assert!(e.contains("radius") && e.contains("inf"), "{e}");
    }
}
