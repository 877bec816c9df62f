use super::*;
use magsim_msgs::calibration::regressor;

mod recovery;

/// A frame's odometry increment of one centimetre straight ahead: the travel the
/// prior's configured σ is per ([`PRIOR_TRAVEL_M`]).
const CENTIMETRE: Planar = Planar {
    x: PRIOR_TRAVEL_M,
    y: 0.0,
    yaw: 0.0,
};

/// A square map `side_m` across, nodes every 0.5 m, of one field everywhere (µT):
/// both floor directions degenerate.
fn uniform_map(field_ut: [f64; 3], side_m: f64) -> GridMap {
    let nodes = (side_m / 0.5).round() as usize;
    GridMap::sample(
        [0.0, 0.0],
        0.5,
        nodes,
        nodes,
        vec![0.1, 0.2, 0.3],
        "uniform",
        |_| field_ut,
    )
}

/// A window of twelve copies of each sensor's reading at `truth` on RoSLAC's map,
/// plus `bias_ut` (µT, in the sensor frame).
fn window_at(
    roslac: &Roslac,
    extrinsics: &[(Matrix3<f64>, Vector3<f64>)],
    truth: &Planar,
    bias_ut: Vector3<f64>,
) -> Vec<Vec<Sample>> {
    extrinsics
        .iter()
        .map(|(r, p)| {
            let mut s = Sample {
                r_in_base: *r,
                p_in_base: *p,
                raw_ut: Vector3::zeros(),
            };
            s.raw_ut = roslac.predict(truth, &s).field_ut + bias_ut;
            vec![s; 12]
        })
        .collect()
}

/// Each sensor's reading at `truth` on `map`: the field less `hard_iron`,
/// plus 0.2 µT of noise per axis drawn from `rng`.
fn noisy_readings(
    map: &GridMap,
    extrinsics: &[crate::sensor_model::Mounting],
    truth: &Planar,
    hard_iron: Vector3<f64>,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Vec<Option<Vector3<f64>>> {
    use rand_distr::{Distribution, Normal};
    let noise = Normal::new(0.0, 0.2).expect("σ > 0");
    extrinsics
        .iter()
        .map(|m| {
            let (b, _) = crate::sensor_model::field_only(map, truth, 0.0, m);
            Some(b - hard_iron + Vector3::from_fn(|_, _| noise.sample(rng)))
        })
        .collect()
}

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
        let window = window_at(&roslac, &extrinsics, &truth, Vector3::new(0.0, 0.5, 0.0));
        let calib = vec![Calibration::identity(); extrinsics.len()];
        roslac.gauss_newton(prediction, &prediction, &CENTIMETRE, &window, &calib)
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

#[test]
fn the_odometry_prior_grows_with_travel_not_with_frames() {
    // Strong gradients both ways; the readings of a ring of four sensors (0.2 m
    // radius) are the field at `truth`, the prediction 3 cm off in x and y.
    let map = GridMap::sample([0.0, 0.0], 0.1, 80, 80, vec![0.1, 0.2, 0.3], "ramps", |p| {
        [5.0 * p[0], 5.0 * p[1], -44.0]
    });
    let extrinsics = crate::sensor_model::ring_of_four();
    let truth = Planar::new(4.0, 4.0, 0.0);
    let prediction = Planar::new(4.03, 4.03, 0.0);
    let config = RoslacConfig::default();
    let (xy, yaw) = (config.prior_xy_m, config.prior_yaw_rad);
    let roslac = Roslac::new(config, map, extrinsics.clone(), prediction, 0.12);
    // The configured σ is per centimetre; the variance adds up over frames, so
    // two frames of 5 mm allow what one of 1 cm does. A turn in place counts a
    // radian as a metre for the heading, and as the arc the sensors sweep (the
    // ring's 0.2 m radius) for the position.
    assert_eq!(roslac.frame_prior(&CENTIMETRE), (xy, yaw));
    let (half_xy, half_yaw) = roslac.frame_prior(&Planar::new(0.005, 0.0, 0.0));
    assert!(
        (2.0 * half_xy * half_xy - xy * xy).abs() < 1e-15,
        "{half_xy}"
    );
    assert!(
        (2.0 * half_yaw * half_yaw - yaw * yaw).abs() < 1e-15,
        "{half_yaw}"
    );
    let (turn_xy, turn_yaw) = roslac.frame_prior(&Planar::new(0.0, 0.0, 0.05));
    let turned = |travel_m: f64| (travel_m / PRIOR_TRAVEL_M).sqrt();
    assert!((turn_yaw - yaw * turned(0.05 * TURN_TRAVEL_M_PER_RAD)).abs() < 1e-15);
    assert!(
        (turn_xy - xy * turned(0.05 * 0.2)).abs() < 1e-15,
        "{turn_xy}"
    );
    let window = window_at(&roslac, &extrinsics, &truth, Vector3::zeros());
    let calib = vec![Calibration::identity(); extrinsics.len()];
    let pull = |increment: &Planar| {
        let (x, _, _) = roslac.gauss_newton(prediction, &prediction, increment, &window, &calib);
        (x.x - prediction.x).hypot(x.y - prediction.y)
    };
    // A frame that moved a centimetre is pulled a third of the way to the truth
    // (0.014 m of the 0.042 m); a standing robot's frame, which reads the same
    // field again, stays at odometry's pose (a per-frame prior pulled it as
    // far: the same readings, counted again every frame, moved a standing robot).
    let (moving, standing) = (pull(&CENTIMETRE), pull(&Planar::new(0.0, 0.0, 0.0)));
    assert!(
        moving > 0.01,
        "moving frame pulled {moving} m of the 0.042 m"
    );
    assert!(
        standing < 1e-3 * moving,
        "standing frame pulled {standing} m"
    );
}

#[test]
fn a_uniform_field_steers_the_heading_only_windows_after_the_turn() {
    // A uniform field, so both floor directions are degenerate; the one
    // sensor's readings carry a hard-iron offset of 1 µT across the 10 µT
    // horizontal field, which a heading 0.1 rad off would also explain.
    let map = uniform_map([10.0, 0.0, -50.0], 10.0);
    let extrinsics = vec![(Matrix3::identity(), Vector3::new(0.2, 0.0, 0.08))];
    let prediction = Planar::new(2.0, 2.0, 0.0);
    let heading_after = |after_turn_m: f64| {
        let mut roslac = Roslac::new(
            RoslacConfig::default(),
            map.clone(),
            extrinsics.clone(),
            prediction,
            0.12,
        );
        roslac.turned_rad = std::f64::consts::PI;
        roslac.after_turn_m = after_turn_m;
        roslac.uniform_field = true;
        roslac.turned_in_uniform_rad = std::f64::consts::PI;
        let (r, p) = extrinsics[0];
        let mut s = Sample {
            r_in_base: r,
            p_in_base: p,
            raw_ut: Vector3::zeros(),
        };
        s.raw_ut = roslac.predict(&prediction, &s).field_ut + Vector3::new(0.0, 1.0, 0.0);
        let window = vec![vec![s; 12]];
        let calib = vec![Calibration::identity()];
        let (x, _, d) = roslac.gauss_newton(prediction, &prediction, &CENTIMETRE, &window, &calib);
        assert_eq!(d.suppressed, 2, "{d:?}");
        x.yaw - prediction.yaw
    };
    // Half a window past the turn: odometry's heading, exactly.
    assert_eq!(heading_after(0.25), 0.0);
    // Four windows past it the readings steer the heading: in this one frame
    // against odometry's prior of 0.003 rad a frame, by 0.004 rad towards the
    // 0.1 rad they claim.
    let steered = heading_after(2.5);
    assert!(steered.abs() > 0.002, "{steered}");
}

#[test]
fn the_rls_forgets_only_what_it_learnt_while_calibrating() {
    // A uniform field read by one sensor at rest: every frame excites one
    // direction of θ per axis; the others are the prior's alone.
    let field = [20.0, 3.0, -44.0];
    let map = uniform_map(field, 10.0);
    let extrinsics = vec![(Matrix3::identity(), Vector3::new(0.1, 0.0, 0.08))];
    let start = Planar::new(5.0, 5.0, 0.0);
    let config = RoslacConfig::default();
    let forgetting = config.rls_forgetting;
    let readings = vec![Some(Vector3::from(field) + Vector3::new(4.0, -2.0, 1.0))];
    let (early_frames, later_frames) = (2000, 20000);

    let mut roslac = Roslac::new(config.clone(), map.clone(), extrinsics.clone(), start, 0.12);
    let prior = roslac.rls_a[0];
    assert!(roslac.calibrating());
    for _ in 0..early_frames {
        roslac.post_filter(&readings, false, None);
    }
    let learnt_early = roslac.rls_a[0] - prior;
    roslac.snapshots = 2;
    for _ in 0..later_frames {
        roslac.post_filter(&readings, false, None);
    }
    // The same later frames alone, from the prior.
    let mut fresh = Roslac::new(config, map, extrinsics, start, 0.12);
    fresh.snapshots = 2;
    for _ in 0..later_frames {
        fresh.post_filter(&readings, false, None);
    }

    // What was learnt while calibrating has decayed by λ per later frame ...
    let left = roslac.rls_a[0] - fresh.rls_a[0];
    let decayed = learnt_early * forgetting.powi(later_frames);
    assert!(
        (left - decayed).norm() <= 1e-6 * learnt_early.norm(),
        "left {:.4e}, expected {:.4e}",
        left.norm(),
        decayed.norm()
    );
    assert!(decayed.norm() < 0.05 * learnt_early.norm());
    // ... while the later frames and the prior are all kept: along a direction
    // no reading excites (a change of C's first row orthogonal to the reading),
    // the information is the prior's, not λ^n of it.
    let raw = readings[0].unwrap();
    let mut v = magsim_msgs::calibration::V12::zeros();
    (v[0], v[1]) = (-raw.y, raw.x);
    assert!((regressor(&raw) * v).norm() < 1e-9);
    let info = |a: &M12| (v.transpose() * a * v)[(0, 0)];
    assert!((info(&roslac.rls_a[0]) / info(&prior) - 1.0).abs() < 1e-9);
    assert!((info(&fresh.rls_a[0]) / info(&prior) - 1.0).abs() < 1e-9);
}

/// RoSLAC's reported θ is not shrunk by the readings' noise
/// ([`crate::reading_on_map`]), in closed loop: four sensors driven over a floor
/// whose vertical field varies by 0.5 µT under B_z = −45 µT, read with 0.2 µT of
/// noise. The RLS's own least squares, which the windows start from, shrinks
/// C_zz by about a quarter and puts the rest of the vertical field into b_z;
/// the θ reported keeps both near the truth (θ = I, 0), and the pose is the
/// RLS's either way.
#[test]
fn the_reported_calibration_is_not_shrunk_by_the_readings_noise() {
    let map = crate::test_floor::weak_vertical_floor();
    let extrinsics = crate::sensor_model::ring_of_four();
    let z0 = 0.0;
    let start = crate::test_floor::lissajous(0.0);
    let mut roslac = Roslac::new(
        RoslacConfig::default(),
        map.clone(),
        extrinsics.clone(),
        start,
        z0,
    );
    // Odometry is exact here, so each frame's error is its pose's distance
    // from odometry's.
    let (mut squared_m2, mut frames) = (0.0, 0.0);
    let last = crate::test_floor::drive_weak_vertical(&map, &extrinsics, z0, 120.0, |odom, r| {
        let estimate = roslac.step(odom, r);
        squared_m2 += (estimate.pose.x - odom.x).powi(2) + (estimate.pose.y - odom.y).powi(2);
        frames += 1.0;
        estimate
    });
    crate::test_floor::assert_weak_vertical_reported(&last, &roslac.rls);
    // The end bound is one frame's (0.053 m with the odometry prior per travel,
    // 0.049 m with the per-frame one before it); over the whole drive the error
    // is smaller than the per-frame prior's: RMS 0.0285 m against its 0.0341 m
    // (max 0.074 against 0.081 m).
    let rms_m = (squared_m2 / frames).sqrt();
    assert!(rms_m < 0.034, "RMS error {rms_m:.4} m over the drive");
}

/// A drive on a uniform field with a hard iron: a 2 m circle (odometry exact:
/// the RLS learns θ at every heading), 4 m straight, a 100° left turn on a 1 m
/// arc that odometry misjudges by 4 % (as skid-steer turns slip), 20 m
/// straight. Readings 0.2 µT noise, 100 Hz; RoSLAC (four sensors, `config`,
/// learning θ in the uniform field, here the only field there is) from the
/// true start; the last estimate's heading error (rad) and position error (m).
fn uniform_field_corner(config: RoslacConfig) -> (f64, f64) {
    let config = RoslacConfig {
        learn_in_uniform_field: true,
        ..config
    };
    use rand::SeedableRng;
    let map = uniform_map([20.0, 5.0, -40.0], 40.0);
    let extrinsics = crate::sensor_model::ring_of_four();
    let hard_iron = Vector3::new(3.0, -2.0, 1.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (dt, turn) = (0.01, 100f64.to_radians());
    let circle = 4.0 * std::f64::consts::PI;
    // (distance driven at 1 m/s, turn rate rad/m, odometry's share of the turn)
    let legs = [
        (circle, 0.5, 1.0),
        (4.0, 0.0, 1.0),
        (turn, 1.0, 0.96),
        (20.0, 0.0, 1.0),
    ];
    let start = Planar::new(10.0, 5.0, 0.0);
    let mut roslac = Roslac::new(config, map.clone(), extrinsics.clone(), start, 0.0);
    let (mut truth, mut odom) = (start, start);
    let mut last = None;
    for (length, omega, share) in legs {
        for _ in 0..(length / dt).round() as usize {
            truth = truth.compose(&Planar::new(dt, 0.0, omega * dt));
            odom = odom.compose(&Planar::new(dt, 0.0, share * omega * dt));
            let readings = noisy_readings(&map, &extrinsics, &truth, hard_iron, &mut rng);
            last = Some(roslac.step(odom, &readings));
        }
    }
    let last = last.expect("a drive of many frames");
    (
        crate::localizer::wrap(last.pose.yaw - truth.yaw),
        (last.pose.x - truth.x).hypot(last.pose.y - truth.y),
    )
}

#[test]
fn in_a_uniform_field_the_long_run_calibration_corrects_a_slipped_turn() {
    // Odometry ends the turn 4° off (0.07 rad), i.e. about 1.4 m off after the
    // 20 m straight. The RLS learnt θ on the circle; with its posterior as the
    // window's θ (`uniform_field_posterior`), the field's direction steers the
    // heading back once it may (four windows past the turn): to within a fifth
    // of odometry's error.
    let posterior = RoslacConfig {
        uniform_field_posterior: true,
        ..RoslacConfig::default()
    };
    let (yaw, position) = uniform_field_corner(posterior);
    assert!(yaw.abs() < 0.8f64.to_radians(), "heading {yaw} rad");
    assert!(position < 0.3, "position {position} m");
    // The paper's descent in every window (the default) lets b take part of
    // the offset the heading error makes (here 0.84° left against 0.48°; on
    // unseen plant s304 all of it, README "A uniform field's heading").
    let (descended_yaw, _) = uniform_field_corner(RoslacConfig::default());
    assert!(
        yaw.abs() < descended_yaw.abs(),
        "posterior {yaw} rad, descent {descended_yaw} rad"
    );
}

/// `frames` frames of 1 cm at 100 Hz (1 m/s) on a uniform field from `truth`,
/// turning `omega` rad/m, RoSLAC started 3° off in heading, each sensor with
/// the hard iron `hard_iron` (odometry exact, readings 0.2 µT noise, `seed`
/// the noise's): the RLS's θ at the end.
fn uniform_drive(
    config: RoslacConfig,
    mut truth: Planar,
    omega: f64,
    frames: usize,
    hard_iron: Vector3<f64>,
    seed: u64,
) -> Vec<Calibration> {
    use rand::SeedableRng;
    let map = uniform_map([20.0, 5.0, -40.0], 40.0);
    let extrinsics = crate::sensor_model::ring_of_four();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let start = Planar::new(truth.x, truth.y, truth.yaw + 3f64.to_radians());
    let mut roslac = Roslac::new(config, map.clone(), extrinsics.clone(), start, 0.0);
    let dt = 0.01;
    for _ in 0..frames {
        truth = truth.compose(&Planar::new(dt, 0.0, omega * dt));
        let readings = noisy_readings(&map, &extrinsics, &truth, hard_iron, &mut rng);
        roslac.step(truth, &readings);
    }
    roslac.rls
}

/// A straight 10 m without hard iron ([`uniform_drive`]).
fn uniform_straight(config: RoslacConfig) -> Vec<Calibration> {
    let truth = Planar::new(5.0, 20.0, 0.0);
    uniform_drive(config, truth, 0.0, 1000, Vector3::zeros(), 9)
}

#[test]
fn a_straight_uniform_drive_is_kept_out_of_the_calibration() {
    // By default the uniform windows teach θ nothing: it stays the prior's.
    for theta in uniform_straight(RoslacConfig::default()) {
        assert_eq!(theta.b_ut, Vector3::zeros());
        assert_eq!(theta.c, Matrix3::identity());
    }
    // Learnt from (`learn_in_uniform_field`): a sensor's reading there is one
    // field plus noise, only the noise varies it, and least squares fits C
    // to the noise, which does not follow the target, so C shrinks (errors
    // in variables) and b takes the target, the start's 3° heading error
    // included: the calibrated reading barely follows the field any more.
    let learning = RoslacConfig {
        learn_in_uniform_field: true,
        ..RoslacConfig::default()
    };
    for theta in uniform_straight(learning) {
        let scale = theta.c.diagonal().max();
        assert!(scale < 0.5, "C's diagonal up to {scale}");
    }
}

/// One revolution on a 2 m circle ([`uniform_drive`]).
fn uniform_circle(config: RoslacConfig, hard_iron: Vector3<f64>) -> Vec<Calibration> {
    let (truth, omega) = (Planar::new(20.0, 18.0, 0.0), 0.5);
    let frames = (std::f64::consts::TAU / omega / 0.01).round() as usize;
    uniform_drive(config, truth, omega, frames, hard_iron, 11)
}

#[test]
fn a_turn_on_a_uniform_field_teaches_the_hard_iron_in_the_floor_plane() {
    // Turning, the readings trace the field's horizontal part around b, and
    // the 3° heading error's share of the target turns with the sensor: over
    // a revolution b's horizontal part (3.6 µT) is learnt to within half of
    // what that error is worth (3° of the 20.6 µT horizontal field, 1.1 µT,
    // all of which a straight drive would leave in b). Not to zero (0.43 µT
    // for each sensor here): one revolution does not average the heading
    // error's share out fully, since not every heading is learnt from alike
    // (the first 0.15 rad of turning are not, the window's frames and the
    // reading scale σ_r change the weights). Its vertical part, which planar
    // motion cannot tell from C's, and C are left at the prior's.
    let hard_iron = Vector3::new(3.0, -2.0, 1.0);
    for theta in uniform_circle(RoslacConfig::default(), hard_iron) {
        let error = (theta.b_ut - hard_iron).xy().norm();
        assert!(error < 0.54, "b {:?}: {error} µT off", theta.b_ut);
        assert!(theta.b_ut.z.abs() < 1e-9, "b_z {}", theta.b_ut.z);
        assert!(
            (theta.c - Matrix3::identity()).norm() < 1e-9,
            "C {}",
            theta.c
        );
    }
    // Without it the uniform field teaches nothing: b stays the prior's 0.
    let held = RoslacConfig {
        hard_iron_in_uniform_turns: false,
        ..RoslacConfig::default()
    };
    for theta in uniform_circle(held, hard_iron) {
        assert_eq!(theta.b_ut, Vector3::zeros());
    }
}

/// RoSLAC's reported θ is not shrunk by a map that is the field's conditional
/// mean, in closed loop: the map's vertical field varies by 2 µT (amplitude)
/// under B_z = −45 µT, and the field the sensors read has 1 µT more of another
/// pattern the map does not hold (an error that does not correlate with the
/// map's value, as a GP's posterior's does not). The RLS's own least squares
/// (the map on the reading) has C_zz shrunk by Var f̂ / Var f = 2 / 2.5 and
/// more, since the windows place the pose where the map explains part of the
/// error: measured 0.71–0.74. The θ reported (the reading on the map) keeps
/// C_zz within 0.06 of the truth's 1, four fifths of that shrinkage undone
/// (measured 0.949–0.985 with the odometry prior per travel, 0.951–0.985 with
/// the per-frame one before it; the pose's part is left). The readings miss
/// the map by 0.7 µT RMS along z, so the estimate ends 0.13 m off (0.14 m with
/// the per-frame prior); 0.25 m says it tracked.
#[test]
fn a_map_that_is_the_fields_conditional_mean_does_not_shrink_the_reported_gain() {
    let sample = |error_ut: f64| {
        crate::test_floor::floor_with_vertical("conditional mean", move |p| {
            2.0 * (0.7 * p[0] + 0.5 * p[1]).sin() + error_ut * (1.7 * p[0] - 1.3 * p[1] + 0.5).sin()
        })
    };
    let (map, field) = (sample(0.0), sample(1.0));
    let extrinsics = crate::sensor_model::ring_of_four();
    let start = crate::test_floor::lissajous(0.0);
    let mut roslac = Roslac::new(RoslacConfig::default(), map, extrinsics.clone(), start, 0.0);
    let last =
        crate::test_floor::drive_weak_vertical(&field, &extrinsics, 0.0, 120.0, |odom, r| {
            roslac.step(odom, r)
        });
    let truth = crate::test_floor::lissajous(119.99);
    let error_m = (last.pose.x - truth.x).hypot(last.pose.y - truth.y);
    assert!(error_m < 0.25, "lost: {error_m:.3} m");
    for (own, reported) in roslac.rls.iter().zip(&last.calibration) {
        assert!(own.c[(2, 2)] < 0.8, "its own C_zz {:.3}", own.c[(2, 2)]);
        assert!(
            (reported.c[(2, 2)] - 1.0).abs() < 0.06,
            "reported C_zz {:.3} (its own {:.3})",
            reported.c[(2, 2)],
            own.c[(2, 2)]
        );
    }
}
