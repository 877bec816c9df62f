use super::*;

/// Turning in place: without a lever the set updates every 0.03 rad; with the
/// farthest sensor 0.33 m out, once that sensor may have moved 5 cm (0.152 rad),
/// and never more than `update_rad` apart for sensors near the axis.
#[test]
fn a_turn_counts_as_the_sensors_travel() {
    let turns_until_update = |set: &mut ParticleSet| {
        let mut yaw = 0.0;
        set.advance(Planar::new(0.0, 0.0, 0.0));
        loop {
            yaw += 0.001;
            if set.advance(Planar::new(0.0, 0.0, yaw)).is_some() {
                return yaw;
            }
        }
    };
    let config = |update_rad| ParticleConfig {
        particles: 10,
        update_rad,
        ..Default::default()
    };
    let start = Planar::default();
    let plain = turns_until_update(&mut ParticleSet::new(config(None), start));
    assert!((plain - UPDATE_RAD).abs() < 1.5e-3, "{plain}");
    let mut levered = ParticleSet::new(config(Some(0.3)), start).with_sensor_lever(0.33);
    let at = turns_until_update(&mut levered);
    assert!((at - 0.05 / 0.33).abs() < 1.5e-3, "{at}");
    let mut near_axis = ParticleSet::new(config(Some(0.3)), start).with_sensor_lever(0.01);
    let at = turns_until_update(&mut near_axis);
    assert!((at - 0.3).abs() < 1.5e-3, "{at}");
}

/// A settings file sets what it names and leaves the rest at their defaults;
/// RBPF's takes the particle set's in its `[particles]` table; impossible
/// values are refused by name.
#[test]
fn settings_files_set_what_they_name_and_refuse_impossible_values() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pf.toml");
    std::fs::write(&path, "reading_sigma_ut = 2.5\nparticles = 500\n").unwrap();
    let c = ParticleConfig::from_file(&path).unwrap();
    let d = ParticleConfig::default();
    assert_eq!((c.reading_sigma_ut, c.particles), (2.5, 500));
    assert_eq!(
        (c.update_m, c.update_rad, c.motion_xy),
        (d.update_m, d.update_rad, d.motion_xy)
    );

    let path = dir.path().join("rbpf.toml");
    std::fs::write(&path, "prior_b_ut = 50.0\n[particles]\nupdate_rad = 0.2\n").unwrap();
    let c = crate::rbpf::RbpfConfig::from_file(&path).unwrap();
    assert_eq!((c.prior_b_ut, c.particles.update_rad), (50.0, Some(0.2)));
    assert_eq!(c.prior_c, crate::rbpf::RbpfConfig::default().prior_c);

    for (bad, field) in [
        (
            ParticleConfig {
                particles: 0,
                ..d.clone()
            },
            "particles",
        ),
        (
            ParticleConfig {
                motion_xy: -0.1,
                ..d.clone()
            },
            "motion_xy",
        ),
        (
            ParticleConfig {
                init_yaw: f64::NAN,
                ..d.clone()
            },
            "init_yaw",
        ),
        (
            ParticleConfig {
                reading_sigma_ut: 0.0,
                ..d.clone()
            },
            "reading_sigma_ut",
        ),
        (
            ParticleConfig {
                update_m: f64::INFINITY,
                ..d.clone()
            },
            "update_m",
        ),
        (
            ParticleConfig {
                update_rad: Some(0.0),
                ..d.clone()
            },
            "update_rad",
        ),
    ] {
        let e = bad.check().unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
    let rbpf = crate::rbpf::RbpfConfig::default;
    let health = crate::rbpf::RbpfHealthConfig::default;
    for (bad, field) in [
        (
            crate::rbpf::RbpfConfig {
                prior_c: -1.0,
                ..rbpf()
            },
            "prior_c",
        ),
        (
            crate::rbpf::RbpfConfig {
                outlier_chi2: Some(0.0),
                ..rbpf()
            },
            "outlier_chi2",
        ),
        (
            crate::rbpf::RbpfConfig {
                health: crate::rbpf::RbpfHealthConfig {
                    window_m: 0.0,
                    ..health()
                },
                ..rbpf()
            },
            "health.window_m",
        ),
        (
            crate::rbpf::RbpfConfig {
                health: crate::rbpf::RbpfHealthConfig {
                    lost_q: 2.0,
                    ..health()
                },
                ..rbpf()
            },
            "health.lost_q",
        ),
    ] {
        let e = bad.check().unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
    d.check().unwrap();
    crate::rbpf::RbpfConfig::default().check().unwrap();
}

#[test]
fn the_outlier_mixture_is_gaussian_near_the_prediction_and_bounded_beyond() {
    let g2 = OUTLIER_CHI2;
    // Well inside: −d²/2, above it by at most e^(−(g² − d²)/2).
    for d2 in [0.0, 1.0, 3.0] {
        let excess = outlier_mixture(d2, g2) + 0.5 * d2;
        assert!(
            excess > 0.0 && excess <= (-0.5 * (g2 - d2)).exp(),
            "{d2}: {excess}"
        );
    }
    // At the crossing ln 2 above either density; beyond, flat at −g²/2.
    assert!((outlier_mixture(g2, g2) - (-0.5 * g2 + 2f64.ln())).abs() < 1e-12);
    for d2 in [100.0, 1e4, 1e12] {
        let l = outlier_mixture(d2, g2);
        assert!((l + 0.5 * g2).abs() < 1e-9, "{d2}: {l}");
    }
    // Monotone: a worse fit is never more likely.
    let ls: Vec<f64> = (0..200)
        .map(|k| outlier_mixture(k as f64 * 0.5, g2))
        .collect();
    assert!(ls.windows(2).all(|w| w[1] <= w[0]));
}

/// A likelihood of NaN everywhere once made the weighted mean, and so the pose,
/// NaN.
#[test]
fn a_collapsed_set_keeps_its_pose_and_is_counted() {
    let start = Planar::new(3.0, 4.0, 0.5);
    let mut set = ParticleSet::new(
        ParticleConfig {
            particles: 200,
            ..Default::default()
        },
        start,
    );
    set.predict(&Planar::new(0.1, 0.0, 0.0));
    assert!(set.reweight(&vec![f64::NAN; 200]).is_none());
    set.finish_update(&Planar::new(0.1, 0.0, 0.0));
    assert_eq!(set.collapses, 1);
    assert!(set.estimate.x.is_finite() && set.estimate.y.is_finite());
    let odometry = start.compose(&Planar::new(0.1, 0.0, 0.0));
    assert!(
        (set.estimate.x - odometry.x).abs() < 1e-12 && (set.estimate.y - odometry.y).abs() < 1e-12,
        "follows odometry: {:?}",
        set.estimate
    );
    assert_eq!(set.warnings().len(), 1);
    // A partial NaN only removes those particles.
    let mut l = vec![0.0; 200];
    l[..100].iter_mut().for_each(|v| *v = f64::NAN);
    set.reweight(&l);
    set.finish_update(&Planar::default());
    assert_eq!(set.collapses, 1);
    assert!(set.estimate.x.is_finite());
}
