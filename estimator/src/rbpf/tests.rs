use super::*;
use crate::test_floor::Kidnap;

fn rbpf(
    kidnap: &Kidnap<impl Fn([f64; 3]) -> Vector3<f64>>,
    config: RbpfConfig,
    start: Planar,
) -> Rbpf {
    let config = RbpfConfig {
        particles: ParticleConfig {
            seed: 1,
            ..config.particles
        },
        ..config
    };
    Rbpf::new(
        config,
        kidnap.map.clone(),
        kidnap.extrinsics.clone(),
        start,
        kidnap.z0,
    )
}

/// RBPF reports its state, and with `relocalize` it recovers from a kidnap: on the
/// kidnapping run, started where the robot is, no loss is declared before the
/// teleport, the teleport is declared `lost` within 5 s, and tracking (under
/// 0.2 m) is regained within 30 s (measured: 4 s and 7 s). Without `relocalize`
/// the loss is reported and never recovered (2–4 m to the end).
///
/// The flat-floor rule is off here: with it, the redrawn set settled on wrong
/// places where this floor is flat and stopped weighing itself there (regained
/// after 39 s, or not at all). README, "RBPF: outliers and knowing when it is
/// lost", says so: the redraw is for logs where a kidnap is expected, and it is
/// used without the rule.
#[test]
fn rbpf_declares_a_kidnap_lost_and_with_the_redraw_recovers() {
    let kidnap = Kidnap::new();
    let mut config = RbpfConfig {
        degenerate_gradient_ut_per_m: 0.0,
        ..Default::default()
    };
    config.health.relocalize = true;
    let mut filter = rbpf(&kidnap, config, kidnap.true_start());
    let log = kidnap.run(|odom, readings| filter.step(odom, readings));
    kidnap.assert_kidnap_detected_and_recovered(&log);
}

/// Where the map's strongest floor gradient is under 1 µT/m the readings do not
/// weigh the particles (the set follows odometry, as RoSLAC leaves a flat
/// direction to it); on a floor of a few µT/m they do.
#[test]
fn a_flat_floor_leaves_the_particles_unweighed() {
    use std::f64::consts::TAU;
    let floor = |slope_ut_per_m: f64| {
        // A ripple of gradient amplitude `slope_ut_per_m` along x over Earth's field.
        let a = slope_ut_per_m / (TAU / 2.0);
        move |p: [f64; 3]| [20.0 + a * (TAU * p[0] / 2.0).sin(), 3.0, -42.0]
    };
    let extrinsics = crate::sensor_model::ring_of_four();
    let start = Planar::new(5.0, 5.0, 0.0);
    let weighed = |slope: f64| {
        let f = floor(slope);
        let map = GridMap::sample([0.0, 0.0], 0.05, 400, 200, vec![0.0, 0.1], "ripple", f);
        let mut filter = rbpf_on(map, &extrinsics, start);
        // 1 m straight at 1 m/s, 100 Hz; the readings of the map at the truth,
        // with a 0.5 µT offset on every sensor so that the poses' fits differ.
        let mut spread = 0.0f64;
        for k in 0..100 {
            let pose = Planar::new(5.0 + 0.01 * k as f64, 5.0, 0.0);
            let readings: Vec<_> = extrinsics
                .iter()
                .map(|m| Some(field_only(&filter.map, &pose, 0.0, m).0 + Vector3::repeat(0.5)))
                .collect();
            filter.step(pose, &readings);
            let w = &filter.set.log_weights;
            let (lo, hi) = w
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                    (l.min(x), h.max(x))
                });
            spread = spread.max(hi - lo);
        }
        spread
    };
    assert_eq!(weighed(0.4), 0.0, "a 0.4 µT/m floor weighed the particles");
    assert!(weighed(5.0) > 0.0, "a 5 µT/m floor did not weigh them");
}

fn rbpf_on(map: GridMap, extrinsics: &[crate::sensor_model::Mounting], start: Planar) -> Rbpf {
    let config = RbpfConfig {
        particles: ParticleConfig {
            seed: 1,
            particles: 500,
            ..Default::default()
        },
        ..Default::default()
    };
    Rbpf::new(config, map, extrinsics.to_vec(), start, 0.0)
}

/// RBPF reports θ with the readings' noise taken out of its Kalman filters'
/// least squares ([`Rbpf::mean_calibration`]), in closed loop on the floor of
/// RoSLAC's test of the same: the particles' own Kalman means shrink C_zz by
/// about a quarter (b_z taking the rest of the vertical field), the θ reported
/// keeps both near the truth (θ = I, 0).
#[test]
fn the_reported_calibration_has_the_readings_noise_taken_out() {
    let map = crate::test_floor::weak_vertical_floor();
    let extrinsics = crate::sensor_model::ring_of_four();
    let start = crate::test_floor::lissajous(0.0);
    let mut filter = rbpf_on(map.clone(), &extrinsics, start);
    let last = crate::test_floor::drive_weak_vertical(&map, &extrinsics, 0.0, 120.0, |odom, r| {
        filter.step(odom, r)
    });
    crate::test_floor::assert_weak_vertical_reported(&last, &filter.kalman);
}
