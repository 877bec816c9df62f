//! `magsim score`: an estimate — magsim's, or an external estimator's MCAP or TUM
//! file (`estimator::score::external`) — against the ground truth of its log
//! (`estimator::score`). JSON keys (`--json`): `estimator::score::Score`'s.
//! `--max-ate-m` / `--max-calib-ut` gates exit with [`GATE_FAILED_EXIT_CODE`]
//! after the score is printed, so CI can tell a worse estimator (3) from bad
//! input (1).

use anyhow::Result;
use estimator::score::{score, timeline, write_tum};

use crate::args::ScoreArgs;

/// Exit code of a failed gate (input errors exit with 1, usage errors with 2).
pub const GATE_FAILED_EXIT_CODE: u8 = 3;

/// A `--max-*` gate the score did not pass.
#[derive(Debug)]
pub struct GateFailed(String);

impl std::fmt::Display for GateFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "gate failed: {}", self.0)
    }
}

impl std::error::Error for GateFailed {}

pub fn run(args: ScoreArgs) -> Result<()> {
    for (flag, v) in [
        ("--max-ate-m", args.max_ate_m),
        ("--max-calib-ut", args.max_calib_ut),
    ] {
        if v.is_some_and(|v| !(v.is_finite() && v >= 0.0)) {
            anyhow::bail!("{flag} {} is not a finite value ≥ 0", v.unwrap_or_default());
        }
    }
    if let Some(path) = &args.timeline {
        magsim_msgs::atomic::check_writable(path)?;
    }
    let profile = args
        .profile
        .as_deref()
        .map(estimator::log::InputProfile::from_file)
        .transpose()?;
    let truth = estimator::log::read_truth_with(&args.log, profile.as_ref())?;
    let (track, report) =
        estimator::score::external::read_estimate(&args.estimate, args.estimate_topic.as_deref())?;
    if let Some(damage) = &report.damage {
        eprintln!(
            "magsim: warning: {}: {damage}; scoring what came before it",
            args.estimate.display()
        );
    }
    for w in &track.warnings {
        eprintln!("magsim: warning: {}: {w}", args.estimate.display());
    }
    if track.external.is_some() {
        if let Some(anomalies) = report.anomalies() {
            eprintln!("magsim: warning: {}: {anomalies}", args.estimate.display());
        }
    }
    let score = score(&truth, &track).map_err(|e| {
        anyhow::anyhow!(
            "{} and {}: {e}",
            args.estimate.display(),
            args.log.display()
        )
    })?;
    if args.max_calib_ut.is_some() && score.calib_error_ut.is_none() {
        anyhow::bail!(
            "--max-calib-ut: {} has no calibration score: {}",
            args.estimate.display(),
            no_calibration_reason(&track, &truth)
        );
    }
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
    if let Some(path) = &args.timeline {
        let csv = estimator::score::integrity::timeline_csv(&timeline(&truth, &track));
        magsim_msgs::atomic::write_atomic(path, csv.as_bytes())?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&score)?);
    } else {
        print_table(&track, &truth, &score);
    }
    gates(&args, &score)
}

/// Why an estimate has no e_θ: it carries no θ, or the log has no true θ.
fn no_calibration_reason(
    track: &estimator::score::EstimateTrack,
    truth: &estimator::log::Truth,
) -> &'static str {
    match (&track.external, &track.calibration) {
        (Some(_), _) => "an external estimate carries no calibration",
        (None, None) => "the method does not estimate calibration",
        _ if truth.calibration_history.is_empty() => "the log has no true calibration",
        _ => "no calibration",
    }
}

/// The `--max-*` gates, after the score is printed.
fn gates(args: &ScoreArgs, score: &estimator::score::Score) -> Result<()> {
    let mut failed = Vec::new();
    if let Some(max) = args.max_ate_m {
        if score.ate_m > max {
            failed.push(format!("ATE {:.4} m > --max-ate-m {max}", score.ate_m));
        }
    }
    if let (Some(max), Some(e)) = (args.max_calib_ut, score.calib_error_ut) {
        if e > max {
            failed.push(format!("e_θ {e:.3} µT > --max-calib-ut {max}"));
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(GateFailed(failed.join("; ")).into())
    }
}

fn print_table(
    track: &estimator::score::EstimateTrack,
    truth: &estimator::log::Truth,
    score: &estimator::score::Score,
) {
    match &track.external {
        Some(source) => outln!("external estimate ({source}): {} frames", score.frames),
        None => outln!("method {}: {} frames", track.method, score.frames),
    }
    if score.outside_truth > 0 {
        outln!(
            "  {} estimates outside the ground truth's time span (not scored)",
            score.outside_truth
        );
    }
    outln!(
        "  ATE {:.4} m (aligned {:.4} m, max {:.3} m; longest stretch beyond 1 m {:.1} s)",
        score.ate_m,
        score.ate_aligned_m,
        score.max_error_m,
        score.longest_over_1m_s
    );
    if let Some(i) = &score.integrity {
        print_integrity(i);
    }
    if let Some(e) = &score.calib_error_ut_per_sensor {
        let per_sensor: Vec<String> = e.iter().map(|v| format!("{v:.3}")).collect();
        outln!(
            "  calibration error e_θ {:.3} µT mean; per sensor {}",
            score.calib_error_ut.unwrap_or(f64::NAN),
            per_sensor.join(" ")
        );
        if let (Some(a), Some(deg)) = (
            score.calib_error_aligned_ut,
            score.calib_aligned_rotation_deg,
        ) {
            outln!("  up to a common heading rotation ({deg:+.2}°): e_θ {a:.3} µT mean");
        }
        if let Some(f) = score.calib_field_error_ut {
            outln!(
                "  on this run's readings: calibrated-field error {f:.3} µT RMS, mean over sensors"
            );
        }
    } else {
        outln!(
            "  calibration: not scored ({})",
            no_calibration_reason(track, truth)
        );
    }
    if track.external.is_none() {
        outln!(
            "  {:.3} ms per frame (p99 {:.3}), {} skipped readings, {} resets",
            score.frame_ms_mean,
            score.frame_ms_p99,
            score.skipped,
            score.resets
        );
    }
}

/// What the estimator said of itself against its error (`Score::integrity`).
fn print_integrity(i: &estimator::score::Integrity) {
    let flagged = match i.first_flag_after_1m_s {
        Some(d) => format!(", first flagged {d:.1} s after passing 1 m"),
        None if i.over_1m_s > 0.0 => ", never flagged".into(),
        None => String::new(),
    };
    outln!(
        "  states: tracking while beyond 1 m {:.1} s of {:.1} s beyond (longest {:.1} s){flagged}; \
degraded {:.1} s, lost {:.1} s ({:.1} s of it within 1 m)",
        i.tracking_over_1m_s,
        i.over_1m_s,
        i.longest_tracking_over_1m_s,
        i.degraded_s,
        i.lost_s,
        i.lost_within_1m_s
    );
}
