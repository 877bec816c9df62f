//! The readings' rate: a recorder or a magnetometer that publishes at 20 Hz instead
//! of every 100 Hz physics step.

use super::*;

/// The same 60 s of the aisles (seed 24, default distortions) read by an
/// MMC5983MA at every physics step (100 Hz) and at a 20 Hz output rate, RoSLAC
/// from identity on each. RoSLAC's window, its slide test and its odometry prior
/// are in metres and radians of travel (the prior's variance grows with a
/// frame's travel, so at 20 Hz each frame may move the pose further, and the
/// readings pull it as far per metre). A fifth of the frames must not cost
/// accuracy beyond the seed-to-seed spread.
///
/// Thresholds: each ATE within 1.5× its measurement (this file's convention, the
/// warehouse's seed-to-seed spread being about ±15 %), and the 20 Hz ATE within
/// 1.5× the 100 Hz one's. Measured: 100 Hz 0.0334 m / 0.65 µT, 20 Hz 0.0294 m /
/// 0.75 µT (with the per-frame prior before: 0.0342 / 0.64 and 0.0312 / 0.69),
/// on this file's survey map (the demo's; RBPF on the same logs 0.024 / 0.028 m).
#[test]
fn roslac_holds_at_a_fifth_of_the_reading_rate() {
    let run = |rate_hz: Option<f64>| {
        let mut model = sim::sensor_model::SensorModel::resolve("mmc5983ma")
            .unwrap()
            .unwrap();
        model.rate_hz = rate_hz;
        let config = RunConfig {
            seed: 24,
            duration_s: Some(60.0),
            sensor_model: Some(model),
            ..Default::default()
        };
        let name = format!("rate-{}", rate_hz.unwrap_or(100.0));
        closed_loop(&name, config)
    };
    let (full, fifth) = (run(None), run(Some(20.0)));
    assert!(
        (5900..=6100).contains(&full.frames) && (1150..=1250).contains(&fifth.frames),
        "frames {} and {}",
        full.frames,
        fifth.frames
    );
    assert!(
        full.ate_m <= 1.5 * RATE_FULL_ATE_M,
        "100 Hz ATE {}",
        full.ate_m
    );
    assert!(
        fifth.ate_m <= 1.5 * RATE_FIFTH_ATE_M,
        "20 Hz ATE {}",
        fifth.ate_m
    );
    assert!(
        fifth.ate_m <= 1.5 * full.ate_m,
        "20 Hz ATE {} against 100 Hz {}",
        fifth.ate_m,
        full.ate_m
    );
}

const RATE_FULL_ATE_M: f64 = 0.033;
const RATE_FIFTH_ATE_M: f64 = 0.029;
