//! `magsim score`: an estimate against the ground truth of its log
//! (`estimator::score`). JSON keys (`--json`): `estimator::score::Score`'s.

use anyhow::Result;
use estimator::score::{score, write_tum, EstimateTrack};

use crate::args::ScoreArgs;

pub fn run(args: ScoreArgs) -> Result<()> {
    let truth = estimator::log::read_truth(&args.log)?;
    let (track, report) = EstimateTrack::read(&args.estimate)?;
    if let Some(damage) = &report.damage {
        eprintln!(
            "magsim: warning: {}: {damage}; scoring what came before it",
            args.estimate.display()
        );
    }
    let score = score(&truth, &track).map_err(|e| {
        anyhow::anyhow!(
            "{} and {}: {e}",
            args.estimate.display(),
            args.log.display()
        )
    })?;
    if let Some(dir) = &args.tum_dir {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
        // Truth at the estimate's stamps, as it was scored.
        let at_estimates: Vec<_> = track
            .poses
            .keys()
            .filter_map(|&t| Some((t, truth.pose_at(t)?)))
            .collect();
        write_tum(
            &dir.join("groundtruth.tum"),
            at_estimates.iter().map(|(t, p)| (*t, p)),
        )?;
        write_tum(
            &dir.join("estimate.tum"),
            track.poses.iter().map(|(t, p)| (*t, p)),
        )?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&score)?);
        return Ok(());
    }
    println!("method {}: {} frames", track.method, score.frames);
    if score.outside_truth > 0 {
        println!(
            "  {} estimates outside the ground truth's time span (not scored)",
            score.outside_truth
        );
    }
    println!(
        "  ATE {:.4} m (aligned {:.4} m, max {:.3} m)",
        score.ate_m, score.ate_aligned_m, score.max_error_m
    );
    if let Some(e) = &score.calib_error_ut_per_sensor {
        let per_sensor: Vec<String> = e.iter().map(|v| format!("{v:.3}")).collect();
        println!(
            "  calibration error e_θ {:.3} µT mean; per sensor {}",
            score.calib_error_ut.unwrap_or(f64::NAN),
            per_sensor.join(" ")
        );
    }
    println!(
        "  {:.3} ms per frame (p99 {:.3}), {} skipped readings, {} resets",
        score.frame_ms_mean, score.frame_ms_p99, score.skipped, score.resets
    );
    Ok(())
}
