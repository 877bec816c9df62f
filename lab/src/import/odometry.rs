//! Wheel-like odometry made from a dataset's poses (`--synthetic-odometry
//! SCALE,YAW_RW,SEED`), for public datasets that have none.
//!
//! A differential-drive robot's wheels measure how far it went forward and how far
//! it turned: each step between two poses becomes the forward distance in the
//! robot's frame, scaled by (1 + SCALE) (a wheel radius error), and the change of
//! heading plus a yaw random walk whose variance grows with distance,
//! σ² = YAW_RW² · d for d metres driven (a slipping, uneven track). Sideways motion
//! is not measured, as wheels do not measure it. Odometry starts at the `odom`
//! origin (0, 0, 0) at the first pose's stamp.

use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::error::{Error, Result};

/// The `--synthetic-odometry` parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SyntheticOdometry {
    /// Relative scale error of the distance driven (0.02: 2 % too long), > −1.
    pub scale_error: f64,
    /// Yaw random walk, rad per √m driven, ≥ 0.
    pub yaw_rw_rad_per_sqrt_m: f64,
    /// Seed of the random walk (ChaCha8).
    pub seed: u64,
}

impl std::str::FromStr for SyntheticOdometry {
    type Err = Error;

    /// `SCALE,YAW_RW,SEED`, e.g. `0.01,0.005,7`.
    fn from_str(s: &str) -> Result<Self> {
        let bad = |why: &str| {
            Error::invalid(format!(
                "--synthetic-odometry '{s}': {why} (expected SCALE,YAW_RW,SEED, e.g. 0.01,0.005,7)"
            ))
        };
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let [scale, yaw_rw, seed] = parts[..] else {
            return Err(bad("three values are needed"));
        };
        let scale_error: f64 = scale.parse().map_err(|_| bad("SCALE is not a number"))?;
        let yaw_rw_rad_per_sqrt_m: f64 =
            yaw_rw.parse().map_err(|_| bad("YAW_RW is not a number"))?;
        let seed: u64 = seed
            .parse()
            .map_err(|_| bad("SEED is not an integer ≥ 0"))?;
        if !(scale_error.is_finite() && scale_error > -1.0) {
            return Err(bad("SCALE must be finite and > −1"));
        }
        if !(yaw_rw_rad_per_sqrt_m.is_finite() && yaw_rw_rad_per_sqrt_m >= 0.0) {
            return Err(bad("YAW_RW must be finite and ≥ 0"));
        }
        Ok(Self {
            scale_error,
            yaw_rw_rad_per_sqrt_m,
            seed,
        })
    }
}

impl std::fmt::Display for SyntheticOdometry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "scale_error={} yaw_rw_rad_per_sqrt_m={} seed={}",
            self.scale_error, self.yaw_rw_rad_per_sqrt_m, self.seed
        )
    }
}

/// A planar odometry pose: (t ns, x m, y m, yaw rad) of `base_link` in `odom`.
pub type PlanarPose = (u64, f64, f64, f64);

/// Odometry at each of `poses`' stamps (see the module doc).
pub fn synthesize(poses: &[(u64, Isometry3<f64>)], params: &SyntheticOdometry) -> Vec<PlanarPose> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(params.seed);
    let unit = Normal::new(0.0, 1.0).expect("σ = 1 is valid");
    let planar = |pose: &Isometry3<f64>| {
        let p = pose.translation.vector;
        (Vector3::new(p.x, p.y, 0.0), pose.rotation.euler_angles().2)
    };
    let Some((t0, first)) = poses.first() else {
        return Vec::new();
    };
    let mut out = vec![(*t0, 0.0, 0.0, 0.0)];
    let (mut x, mut y, mut yaw) = (0.0, 0.0, 0.0);
    let mut last = planar(first);
    for (t, pose) in &poses[1..] {
        let now = planar(pose);
        let step = now.0 - last.0;
        let distance_m = step.norm();
        // Forward distance in the robot's frame at the step's mean heading.
        let turn = wrap(now.1 - last.1);
        let heading = last.1 + 0.5 * turn;
        let forward_m = step.x * heading.cos() + step.y * heading.sin();
        let turn_measured =
            turn + params.yaw_rw_rad_per_sqrt_m * distance_m.sqrt() * unit.sample(&mut rng);
        let ds = (1.0 + params.scale_error) * forward_m;
        let mid = yaw + 0.5 * turn_measured;
        x += ds * mid.cos();
        y += ds * mid.sin();
        yaw = wrap(yaw + turn_measured);
        out.push((*t, x, y, yaw));
        last = now;
    }
    out
}

/// An angle in (−π, π].
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn circle(n: usize) -> Vec<(u64, Isometry3<f64>)> {
        // A 2 m radius circle driven forward, 0.01 rad per step.
        (0..n)
            .map(|k| {
                let a = k as f64 * 0.01;
                let pose = Isometry3::from_parts(
                    Translation3::new(2.0 * a.sin(), 2.0 * (1.0 - a.cos()), 0.0),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, a),
                );
                (k as u64 * 20_000_000, pose)
            })
            .collect()
    }

    #[test]
    fn without_errors_it_follows_the_poses() {
        let poses = circle(600);
        let odo = synthesize(&poses, &"0,0,1".parse().unwrap());
        let (_, x, y, yaw) = *odo.last().unwrap();
        let truth = poses.last().unwrap().1;
        let dx = (x - truth.translation.x).hypot(y - truth.translation.y);
        assert!(dx < 1e-4, "{dx} m from the true end");
        assert!((yaw - truth.rotation.euler_angles().2).abs() < 1e-9);
    }

    #[test]
    fn scale_and_random_walk_do_what_they_say() {
        let poses = circle(600);
        let scaled = synthesize(&poses, &"0.1,0,1".parse().unwrap());
        let walked = |seed| synthesize(&poses, &format!("0,0.05,{seed}").parse().unwrap());
        // Path length of the odometry = 1.1 × the circle's arc (12 m).
        let length = |o: &[PlanarPose]| {
            o.windows(2)
                .map(|w| (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2))
                .sum::<f64>()
        };
        let arc = 2.0 * 599.0 * 0.01;
        assert!((length(&scaled) / arc - 1.1).abs() < 1e-3);
        // Final yaw error over 12 m: σ = 0.05 √12 ≈ 0.17 rad; over 400 seeds the
        // spread of the errors is that within 10 % (the sample σ's own spread is
        // 1/√800 ≈ 3.5 %).
        let errors: Vec<f64> = (0..400)
            .map(|s| wrap(walked(s).last().unwrap().3 - 5.99))
            .collect();
        let sd = (errors.iter().map(|e| e * e).sum::<f64>() / 400.0).sqrt();
        let expected = 0.05 * arc.sqrt();
        assert!((sd / expected - 1.0).abs() < 0.10, "σ {sd} vs {expected}");
        assert_eq!(walked(3), walked(3), "same seed, same odometry");
    }

    #[test]
    fn bad_parameters_say_which() {
        for (text, part) in [
            ("0.1,0.2", "three values"),
            ("x,0,1", "SCALE"),
            ("-1,0,1", "SCALE"),
            ("0,-0.1,1", "YAW_RW"),
            ("0,NaN,1", "YAW_RW"),
            ("0,0,-3", "SEED"),
        ] {
            let e = text.parse::<SyntheticOdometry>().unwrap_err().to_string();
            assert!(e.contains(part), "{text}: {e}");
        }
    }
}
