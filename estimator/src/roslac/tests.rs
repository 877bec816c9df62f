use super::*;
use crate::localizer::{rot_z, wrap};

#[test]
fn calibration_gradient_matches_finite_differences() {
    let raw = [
        Vector3::new(20.0, -3.0, -40.0),
        Vector3::new(15.0, 6.0, -46.0),
        Vector3::new(25.0, 1.0, -38.0),
    ];
    let targets = [
        Vector3::new(22.0, -1.0, -41.0),
        Vector3::new(16.0, 8.0, -47.0),
        Vector3::new(27.0, 2.0, -40.0),
    ];
    let theta = Calibration {
        c: Matrix3::new(1.05, 0.02, 0.0, -0.01, 0.97, 0.03, 0.0, 0.01, 1.02),
        b_ut: Vector3::new(1.0, -2.0, 0.5),
    };
    let cost = |t: &Calibration| {
        raw.iter()
            .zip(&targets)
            .map(|(b, g)| (t.apply(b) - g).norm_squared())
            .sum::<f64>()
            / 2.0
            / 3.0
    };
    let (gc, gb) = calibration_gradient(&theta, &raw, &targets);
    let grad: Vec<f64> = (0..9)
        .map(|k| gc[(k / 3, k % 3)])
        .chain(gb.iter().copied())
        .collect();
    for k in 0..12 {
        let mut tp = theta.theta();
        let mut tm = theta.theta();
        tp[k] += 1e-6;
        tm[k] -= 1e-6;
        let fd = (cost(&Calibration::from_theta(&tp)) - cost(&Calibration::from_theta(&tm))) / 2e-6;
        assert!(
            (grad[k] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
            "θ{k}: {} vs {fd}",
            grad[k]
        );
    }
}

#[test]
fn degenerate_directions_are_left_to_odometry() {
    // B varies fast along x (5 µT/m) and slowly along y (0.3 µT/m); the
    // readings carry a 0.5 µT bias in y that no pose explains.
    let map = GridMap::sample([0.0, 0.0], 0.1, 80, 80, vec![0.1, 0.2, 0.3], "ramp", |p| {
        [5.0 * p[0], 0.3 * p[1], -44.0]
    });
    let extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)> = (0..4)
        .map(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_2;
            (
                Matrix3::identity(),
                Vector3::new(0.2 * a.cos(), 0.2 * a.sin(), 0.08),
            )
        })
        .collect();
    let truth = Planar::new(4.0, 4.0, 0.0);
    let prediction = Planar::new(4.03, 4.03, 0.0);
    let solve = |threshold: f64| {
        let config = RoslacConfig {
            degenerate_gradient_ut_per_m: threshold,
            ..Default::default()
        };
        let roslac = Roslac::new(config, map.clone(), extrinsics.clone(), prediction, 0.12);
        let window: Vec<Vec<Sample>> = extrinsics
            .iter()
            .map(|(r, p)| {
                let mut s = Sample {
                    r_in_base: *r,
                    p_in_base: *p,
                    raw_ut: Vector3::zeros(),
                };
                s.raw_ut = roslac.predict(&truth, &s).field_ut + Vector3::new(0.0, 0.5, 0.0);
                vec![s; 12]
            })
            .collect();
        let calib = vec![Calibration::identity(); extrinsics.len()];
        roslac.gauss_newton(prediction, &prediction, &window, &calib)
    };
    let (with, _, d) = solve(1.0);
    assert!(d.degenerate() && d.suppressed == 1, "{d:?}");
    // y is exactly odometry's; x is pulled from the prediction towards the
    // truth (against the odometry prior).
    assert!((with.y - prediction.y).abs() < 1e-12, "y {}", with.y);
    assert!(
        (with.x - truth.x).abs() < (prediction.x - truth.x).abs() - 0.005,
        "x {}",
        with.x
    );
    let (without, _, d) = solve(0.0);
    assert!(!d.degenerate());
    // Without the handling the bias drags y along the weak gradient: by over a
    // millimetre in one frame against the 1 cm odometry prior, i.e. a drift of
    // more than 0.1 m/s at 100 Hz, since each frame's prior is the last
    // estimate moved by odometry.
    assert!((without.y - prediction.y).abs() > 0.001, "y {}", without.y);
}

/// A floor with anomalies of several µT over tens of centimetres: Earth's field
/// plus seeded dipoles half a metre below the floor, sampled on a grid map.
fn informative_floor() -> (GridMap, impl Fn([f64; 3]) -> Vector3<f64>) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let dipoles: Vec<(Vector3<f64>, Vector3<f64>)> = (0..120)
        .map(|_| {
            let p = Vector3::new(
                rng.random_range(0.0..20.0),
                rng.random_range(0.0..20.0),
                -0.3,
            );
            let m = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ) * 20.0;
            (p, m)
        })
        .collect();
    let field = move |p: [f64; 3]| {
        let mut b = Vector3::new(18.0, 4.0, -42.0);
        for (q, m) in &dipoles {
            let r = Vector3::from(p) - q;
            let d = r.norm();
            let u = r / d;
            // µ0/4π = 1e-7 T·m/A; ×1e6 for µT.
            b += (u * (3.0 * m.dot(&u)) - m) * (0.1 / d.powi(3));
        }
        b
    };
    let f = field.clone();
    let map = GridMap::sample(
        [0.0, 0.0],
        0.1,
        201,
        201,
        vec![0.05, 0.15, 0.25],
        "dipoles",
        move |p| f(p).into(),
    );
    (map, field)
}

/// A four-sensor array driving a 5 m circle at 1 m/s, started 2 m and 30° off,
/// then teleported 2 m after a minute without odometry knowing: each time the loss
/// is declared within 5 s and tracking (error under 0.2 m) regained within 30 s,
/// from readings and odometry alone (the kidnapping criterion).
#[test]
fn a_wrong_start_and_a_kidnap_are_detected_and_recovered() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let (map, field) = informative_floor();
    let extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)> =
        [(0.2, 0.15), (0.2, -0.15), (-0.2, 0.15), (-0.2, -0.15)]
            .iter()
            .map(|&(x, y)| (Matrix3::identity(), Vector3::new(x, y, 0.1)))
            .collect();
    let z0 = 0.05;
    let (centre, radius, speed, rate_hz) = ([10.0, 10.0], 5.0, 1.0, 100.0);
    let truth = |t: f64| {
        let a = speed * t / radius;
        Planar::new(
            centre[0] + radius * a.cos(),
            centre[1] + radius * a.sin(),
            wrap(a + std::f64::consts::FRAC_PI_2),
        )
    };
    let kidnap_s = 60.0;
    let jump = Planar::new(1.6, -1.2, 0.0); // 2 m, in map
    let true_pose = |t: f64| {
        let p = truth(t);
        if t >= kidnap_s {
            Planar::new(p.x + jump.x, p.y + jump.y, p.yaw)
        } else {
            p
        }
    };
    let start = truth(0.0).compose(&Planar::new(1.2, 1.6, 30f64.to_radians()));
    let mut roslac =
        Roslac::new(RoslacConfig::default(), map, extrinsics.clone(), start, z0).with_seed(1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let noise = Normal::new(0.0, 0.2).unwrap();
    let mut log = Vec::new();
    for k in 0..(120.0 * rate_hz) as usize {
        let t = k as f64 / rate_hz;
        let x = true_pose(t);
        let readings: Vec<Option<Vector3<f64>>> = extrinsics
            .iter()
            .map(|(r, p)| {
                let at = rot_z(x.yaw) * p + Vector3::new(x.x, x.y, z0);
                let b = field([at.x, at.y, at.z]);
                let b_sensor = (rot_z(x.yaw) * r).transpose() * b;
                Some(b_sensor + Vector3::from_fn(|_, _| noise.sample(&mut rng)))
            })
            .collect();
        // Odometry: the circle without the kidnap (in its own odom frame).
        let e = roslac.step(truth(t), &readings);
        let err = ((e.pose.x - x.x).powi(2) + (e.pose.y - x.y).powi(2)).sqrt();
        log.push((t, err, e.health.map(|h| h.state)));
    }
    for (from, what) in [(0.0, "wrong start"), (kidnap_s, "kidnap")] {
        let lost_at = log
            .iter()
            .find(|(t, _, s)| *t >= from && *s == Some(TrackState::Lost))
            .map(|(t, ..)| t - from);
        assert!(
            lost_at.is_some_and(|t| t <= 5.0),
            "{what}: lost declared after {lost_at:?} s"
        );
        // Regained: from some instant within 30 s on, the error stays under 0.2 m
        // and the state is never `lost` again until the next event (or the end);
        // the state is `tracking` at that instant (a `degraded` frame later, where
        // one window's residuals were large, is not a loss).
        let until = if from == 0.0 { kidnap_s } else { f64::INFINITY };
        let regained = log
            .iter()
            .filter(|(t, ..)| *t >= from && *t < until)
            .rev()
            .take_while(|(_, err, s)| *err < 0.2 && *s != Some(TrackState::Lost))
            .filter(|(.., s)| *s == Some(TrackState::Tracking))
            .last()
            .map(|(t, ..)| t - from);
        assert!(
            regained.is_some_and(|t| t <= 30.0),
            "{what}: tracking regained after {regained:?} s; errors {:?}",
            log.iter()
                .filter(|(t, ..)| *t >= from && *t < until)
                .step_by(200)
                .map(|(t, e, s)| format!("{t:.0}s {e:.2}m {s:?}"))
                .collect::<Vec<_>>()
        );
    }
}
