//! The estimate log (docs/log-contract.md): `/estimate/pose` and
//! `/estimate/diagnostics` every frame, `/estimate/calibration` once a second and at
//! the end (only for methods that estimate θ), and a `magsim_estimate` metadata
//! record saying what produced it.

use std::collections::BTreeMap;
use std::path::Path;

use magsim_msgs as msgs;

use crate::error::Result;
use crate::session::Outcome;

/// Calibration messages every this many frames (1 s at 100 Hz), and at the end.
const CALIBRATION_EVERY_FRAMES: usize = 100;

/// The files an estimate came from, for its metadata (the seed and start noise come
/// from the session's outcome).
pub struct Provenance<'a> {
    pub log: &'a Path,
    pub map: &'a Path,
    pub precalibration: Option<&'a Path>,
}

/// Frame `k`'s `magsim_msgs/msg/EstimatorDiagnostics` (NaN and false where the
/// method reports no conditioning).
pub fn diagnostics(
    header: msgs::Header,
    outcome: &Outcome,
    k: usize,
) -> msgs::EstimatorDiagnostics {
    let e = &outcome.run.estimates[k];
    let d = e.degeneracy;
    msgs::EstimatorDiagnostics {
        header,
        method: outcome.method.name().to_string(),
        frame_ms: outcome.run.frame_ms[k],
        residual_ut: e.residual_ut,
        skipped_readings: outcome.input.frames[k].skipped,
        gradient_ut_per_m: msgs::FixedF64(
            d.map_or([f64::NAN; 2], |d| d.conditioning.gradients_ut_per_m),
        ),
        weakest_direction: msgs::FixedF64(d.map_or([f64::NAN; 2], |d| {
            let u = d.conditioning.directions.column(0);
            [u[0], u[1]]
        })),
        information_per_m2: msgs::FixedF64(d.map_or([f64::NAN; 2], |d| d.information_per_m2)),
        yaw_gradient_ut_per_rad: d.map_or(f64::NAN, |d| d.conditioning.yaw_gradient_ut_per_rad),
        suppressed_directions: d.map_or(0, |d| d.suppressed),
        degenerate: d.is_some_and(|d| d.degenerate()),
        state: e
            .health
            .map_or(String::new(), |h| h.state.name().to_string()),
        consistency: e.health.map_or(f64::NAN, |h| h.consistency),
        residual_sigma_ut: e.health.map_or(f64::NAN, |h| h.sigma_r_ut),
        off_map_sensors: outcome.run.off_map_sensors[k],
    }
}

/// A header in `map` at `t_ns`.
pub fn map_header(t_ns: u64) -> msgs::Header {
    msgs::Header {
        stamp: msgs::Time::from_nanos(t_ns),
        frame_id: "map".into(),
    }
}

/// Write the estimate log of `outcome` to `out`.
pub fn write_estimate_log(out: &Path, outcome: &Outcome, from: &Provenance) -> Result<()> {
    let Outcome {
        run,
        start,
        z0,
        method,
        ..
    } = outcome;
    let mut log = msgs::LogWriter::create(out)?;
    let path = |p: &Path| p.display().to_string();
    let mut meta = BTreeMap::from([
        ("method".to_string(), method.name().to_string()),
        ("log".into(), path(from.log)),
        ("map".into(), path(from.map)),
        (
            "precalibration".into(),
            from.precalibration
                .map(path)
                .unwrap_or_else(|| "none".into()),
        ),
        (
            "start_pose".into(),
            format!("{} {} {}", start.x, start.y, start.yaw),
        ),
        (
            "start_pose_noise".into(),
            format!(
                "sigma_xy_m={} sigma_yaw_rad={} seed={}",
                outcome.start_noise.sigma_m, outcome.start_noise.sigma_rad, outcome.seed
            ),
        ),
        ("resets".into(), run.resets.to_string()),
        ("version".into(), env!("CARGO_PKG_VERSION").into()),
    ]);
    let offset = outcome.start_noise.offset;
    if offset != crate::localizer::Planar::default() {
        meta.insert(
            "start_pose_offset".into(),
            format!("x_m={} y_m={} yaw_rad={}", offset.x, offset.y, offset.yaw),
        );
    }
    log.metadata("magsim_estimate", meta)?;
    let frames = outcome.input.frame_ids();
    let last = run.estimates.len().saturating_sub(1);
    for (k, (t_ns, e)) in run.t_ns.iter().zip(&run.estimates).enumerate() {
        let pose = msgs::PoseStamped {
            header: map_header(*t_ns),
            pose: msgs::Pose::from_isometry(&e.pose.at_height(*z0)),
        };
        log.write(msgs::topics::ESTIMATE_POSE, *t_ns, &pose)?;
        let diag = diagnostics(map_header(*t_ns), outcome, k);
        log.write(msgs::topics::ESTIMATE_DIAGNOSTICS, *t_ns, &diag)?;
        if method.estimates_calibration() && (k % CALIBRATION_EVERY_FRAMES == 0 || k == last) {
            for (frame, c) in frames.iter().zip(&e.calibration) {
                log.write(msgs::topics::ESTIMATE_CALIBRATION, *t_ns, &c.to_msg(frame))?;
            }
        }
    }
    log.finish()?;
    Ok(())
}
