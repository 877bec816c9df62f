//! The one sensor model every estimator, the p-cal and the observability analysis
//! use: the map's field as a magnetometer on the robot would read it once
//! calibrated, g(x) = R_sᵀ M(p_s(x)) (paper Eq. 18), with its Jacobian with respect
//! to the planar pose x = (x, y, ψ) (Eq. 20) and the map's σ at the sensor.
//!
//! The robot drives on a flat floor: the base sits at height `z0` with zero roll
//! and pitch, and only (x, y, ψ) change. [`field_at`] takes a full 3-D sensor pose
//! instead, for poses that come from elsewhere (a LiDAR-localised calibration drive).

use nalgebra::{Isometry3, Matrix3, Vector3};

use crate::localizer::{rot_z, Planar};
use crate::map::GridMap;

/// A sensor's mounting: rotation and position in `base_link` (the form of
/// `base_from_sensor` the model takes; see [`mounting_of`]).
pub type Mounting = (Matrix3<f64>, Vector3<f64>);

/// A mounting `base_from_sensor` in the form the model takes.
pub fn mounting_of(base_from_sensor: &Isometry3<f64>) -> Mounting {
    (
        base_from_sensor.rotation.to_rotation_matrix().into_inner(),
        base_from_sensor.translation.vector,
    )
}

/// A sensor's predicted reading from the map at a pose, and its Jacobian.
#[derive(Clone, Copy, Debug)]
pub struct SensorPrediction {
    /// Field in the sensor frame, µT.
    pub field_ut: Vector3<f64>,
    /// ∂field/∂(x, y, ψ): µT/m, µT/m, µT/rad.
    pub jacobian: Matrix3<f64>,
    /// The map's σ at the sensor, µT.
    pub map_sigma_ut: f64,
}

/// Where a sensor mounted at `(r_in_base, p_in_base)` is when the base is at the
/// planar pose `x` and height `z0`, and what the map says there.
struct Placed {
    r_yaw: Matrix3<f64>,
    /// The lever arm `R_z p_in_base`, m.
    p_rot: Vector3<f64>,
    /// `R_map_from_sensor`.
    r_sensor: Matrix3<f64>,
    sample: crate::map::MapSample,
}

fn place(map: &GridMap, x: &Planar, z0: f64, (r_in_base, p_in_base): &Mounting) -> Placed {
    let r_yaw = rot_z(x.yaw);
    let p_rot = r_yaw * p_in_base;
    let p = Vector3::new(x.x, x.y, z0) + p_rot;
    Placed {
        r_yaw,
        p_rot,
        r_sensor: r_yaw * r_in_base,
        sample: map.sample_at([p.x, p.y, p.z]),
    }
}

/// The map's field in a sensor with `mounting` on a base at planar pose `x` and
/// height `z0`, with its pose Jacobian (Eq. 20).
pub fn predict(map: &GridMap, x: &Planar, z0: f64, mounting: &Mounting) -> SensorPrediction {
    let Placed {
        r_yaw,
        p_rot,
        r_sensor,
        sample: m,
    } = place(map, x, z0, mounting);
    let field_ut = r_sensor.transpose() * m.b_ut;
    let rt_grad = r_sensor.transpose() * m.grad;
    // ∂p/∂ψ = e_z × R_z p, and ∂/∂ψ R_z(ψ)ᵀ v = −[e_z]× R_z(ψ)ᵀ v.
    let dpsi_p = Vector3::new(-p_rot.y, p_rot.x, 0.0);
    let rt_b = r_yaw.transpose() * m.b_ut;
    let d_rt = Vector3::new(rt_b.y, -rt_b.x, 0.0);
    let dg_dpsi = rt_grad * dpsi_p + mounting.0.transpose() * d_rt;
    SensorPrediction {
        field_ut,
        jacobian: Matrix3::from_columns(&[
            rt_grad.column(0).into(),
            rt_grad.column(1).into(),
            dg_dpsi,
        ]),
        map_sigma_ut: m.sigma_ut,
    }
}

/// The map's field in the sensor frame at a planar base pose, and the map's σ there,
/// without the Jacobian (the particle filters' likelihood needs no derivative).
pub fn field_only(map: &GridMap, x: &Planar, z0: f64, mounting: &Mounting) -> (Vector3<f64>, f64) {
    let placed = place(map, x, z0, mounting);
    (
        placed.r_sensor.transpose() * placed.sample.b_ut,
        placed.sample.sigma_ut,
    )
}

/// The map's field in the frame of a sensor at a full 3-D pose, and the map's σ.
pub fn field_at(map: &GridMap, map_from_sensor: &Isometry3<f64>) -> (Vector3<f64>, f64) {
    let q = map_from_sensor.translation.vector;
    let m = map.sample_at([q.x, q.y, q.z]);
    (map_from_sensor.rotation.inverse() * m.b_ut, m.sigma_ut)
}

/// Tests' array: four sensors on a 0.2 m circle, 0.1 m above the base, aligned
/// with it.
#[cfg(test)]
pub(crate) fn ring_of_four() -> Vec<Mounting> {
    (0..4)
        .map(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_2;
            (
                Matrix3::identity(),
                Vector3::new(0.2 * a.cos(), 0.2 * a.sin(), 0.1),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A map whose field varies in every direction, so every Jacobian entry matters.
    fn ramp_map() -> GridMap {
        GridMap::sample(
            [0.0, 0.0],
            0.05,
            101,
            101,
            vec![0.1, 0.2, 0.3],
            "test",
            |p| {
                [
                    20.0 + 3.0 * p[0] - 2.0 * p[1] * p[1] + 0.5 * p[2],
                    5.0 + (1.3 * p[0]).sin() * 4.0 + p[1],
                    -44.0 + 2.0 * p[0] * p[1],
                ]
            },
        )
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let map = ramp_map();
        let (r, p) = (
            rot_z(0.4) * nalgebra::Rotation3::from_euler_angles(0.2, -0.1, 0.0).into_inner(),
            Vector3::new(0.3, -0.12, 0.2),
        );
        let x = Planar::new(2.1, 2.4, 0.7);
        let j = predict(&map, &x, 0.0, &(r, p)).jacobian;
        let h = 1e-5;
        for k in 0..3 {
            let mut d = [0.0; 3];
            d[k] = h;
            let xp = Planar::new(x.x + d[0], x.y + d[1], x.yaw + d[2]);
            let xm = Planar::new(x.x - d[0], x.y - d[1], x.yaw - d[2]);
            let numeric = (predict(&map, &xp, 0.0, &(r, p)).field_ut
                - predict(&map, &xm, 0.0, &(r, p)).field_ut)
                / (2.0 * h);
            assert!(
                (numeric - j.column(k)).norm() < 1e-3 * (1.0 + numeric.norm()),
                "column {k}: {numeric} vs {}",
                j.column(k)
            );
        }
    }

    #[test]
    fn the_three_entry_points_agree() {
        let map = ramp_map();
        let e: Mounting = (rot_z(-0.3), Vector3::new(0.25, 0.1, 0.2));
        let x = Planar::new(1.7, 3.1, 2.2);
        let full = predict(&map, &x, 0.0, &e);
        let (field, sigma) = field_only(&map, &x, 0.0, &e);
        assert_eq!(field, full.field_ut);
        assert_eq!(sigma, full.map_sigma_ut);
        let base = Isometry3::from_parts(
            nalgebra::Translation3::new(x.x, x.y, 0.0),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, x.yaw),
        );
        let sensor = base
            * Isometry3::from_parts(
                nalgebra::Translation3::from(e.1),
                nalgebra::UnitQuaternion::from_matrix(&e.0),
            );
        let (f3, _) = field_at(&map, &sensor);
        assert!((f3 - field).norm() < 1e-9, "{f3} vs {field}");
    }
}
