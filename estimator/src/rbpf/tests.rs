use super::*;
use crate::test_floor::Kidnap;

#[test]
fn the_outlier_mixture_is_gaussian_near_the_prediction_and_bounded_beyond() {
    use crate::particles::{outlier_mixture as robust_log_likelihood, OUTLIER_CHI2};
    let g2 = OUTLIER_CHI2;
    // Well inside: −d²/2, above it by at most e^(−(g² − d²)/2).
    for d2 in [0.0, 1.0, 3.0] {
        let excess = robust_log_likelihood(d2, g2) + 0.5 * d2;
        assert!(
            excess > 0.0 && excess <= (-0.5 * (g2 - d2)).exp(),
            "{d2}: {excess}"
        );
    }
    // At the crossing ln 2 above either density; beyond, flat at −g²/2.
    assert!((robust_log_likelihood(g2, g2) - (-0.5 * g2 + 2f64.ln())).abs() < 1e-12);
    for d2 in [100.0, 1e4, 1e12] {
        let l = robust_log_likelihood(d2, g2);
        assert!((l + 0.5 * g2).abs() < 1e-9, "{d2}: {l}");
    }
    // Monotone: a worse fit is never more likely.
    let ls: Vec<f64> = (0..200)
        .map(|k| robust_log_likelihood(k as f64 * 0.5, g2))
        .collect();
    assert!(ls.windows(2).all(|w| w[1] <= w[0]));
}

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
#[test]
fn rbpf_declares_a_kidnap_lost_and_with_the_redraw_recovers() {
    let kidnap = Kidnap::new();
    let mut config = RbpfConfig::default();
    config.health.relocalize = true;
    let mut filter = rbpf(&kidnap, config, kidnap.true_start());
    let log = kidnap.run(|odom, readings| filter.step(odom, readings));
    kidnap.assert_kidnap_detected_and_recovered(&log);
}
