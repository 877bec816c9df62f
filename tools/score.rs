//! `magsim score`: an estimate against the ground truth of its log.
//!
//! JSON keys (`--json`): `ate_m` (ATE in the map frame, m), `ate_aligned_m` (after
//! rigid alignment), `calib_error_ut` (mean e_θ over sensors at the end, µT, null for
//! methods that do not calibrate), `calib_error_ut_per_sensor`,
//! `calib_error_c_per_sensor`, `calib_error_b_ut_per_sensor`, `frame_ms_mean`,
//! `frame_ms_p99`, `frames`, `skipped`, `resets`, `max_error_m`.

use std::collections::BTreeMap;
use std::io::Write;

use anyhow::{Context, Result};
use magsim_msgs as msgs;
use nalgebra::Vector3;

use crate::args::ScoreArgs;

pub fn run(args: ScoreArgs) -> Result<()> {
    let truth = estimator::log::read_truth(&args.log)?;
    let mut poses: BTreeMap<u64, nalgebra::Isometry3<f64>> = BTreeMap::new();
    let mut calib: BTreeMap<usize, ([f64; 9], [f64; 3])> = BTreeMap::new();
    let (mut frame_ms, mut skipped) = (Vec::new(), 0u64);
    let mut method = String::new();
    let report = estimator::log::read_messages(&args.estimate, |topic, t, data| {
        if topic == msgs::topics::ESTIMATE_POSE {
            if let Ok(p) = msgs::decode::<msgs::PoseStamped>(data) {
                poses.insert(t, estimator::log::pose_of(&p.pose));
            }
        } else if topic == msgs::topics::ESTIMATE_CALIBRATION {
            if let Ok(c) = msgs::decode::<msgs::MagnetometerCalibration>(data) {
                if let Some(i) = msgs::parse_mag_index(&c.frame_id) {
                    calib.insert(i, (c.c.0, c.b.0.map(|v| v * 1e6)));
                }
            }
        } else if topic == msgs::topics::ESTIMATE_DIAGNOSTICS {
            if let Ok(d) = msgs::decode::<msgs::EstimatorDiagnostics>(data) {
                frame_ms.push(d.frame_ms);
                skipped += u64::from(d.skipped_readings);
                method = d.method;
            }
        }
    })?;
    if let Some(damage) = &report.damage {
        eprintln!(
            "magsim: warning: {}: {damage}; scoring what came before it",
            args.estimate.display()
        );
    }
    anyhow::ensure!(
        !poses.is_empty(),
        "{}: no /estimate/pose messages",
        args.estimate.display()
    );
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = poses
        .iter()
        .filter_map(|(t, e)| {
            truth
                .poses
                .get(t)
                .map(|g| (e.translation.vector, g.translation.vector))
        })
        .collect();
    anyhow::ensure!(
        !pairs.is_empty(),
        "{} and {} share no stamps: is the estimate of this log?",
        args.estimate.display(),
        args.log.display()
    );
    let (ate, aligned, max) = estimator::score::ate(&pairs);
    let estimated: Vec<([f64; 9], [f64; 3])> = calib.values().cloned().collect();
    let errors = if estimated.is_empty() {
        None
    } else {
        estimator::score::calibration_errors(&estimated, &truth.calibration)
    };
    let (mean, p99) = estimator::score::mean_p99(&frame_ms);
    let score = estimator::score::Score {
        ate_m: ate,
        ate_aligned_m: aligned,
        calib_error_ut: errors
            .as_ref()
            .map(|(t, _, _)| t.iter().sum::<f64>() / t.len() as f64),
        calib_error_ut_per_sensor: errors.as_ref().map(|e| e.0.clone()),
        calib_error_c_per_sensor: errors.as_ref().map(|e| e.1.clone()),
        calib_error_b_ut_per_sensor: errors.as_ref().map(|e| e.2.clone()),
        frame_ms_mean: mean,
        frame_ms_p99: p99,
        frames: pairs.len(),
        skipped,
        // magsim's estimators never reset to ground truth.
        resets: 0,
        max_error_m: max,
    };
    if let Some(dir) = &args.tum_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        write_tum(
            &dir.join("groundtruth.tum"),
            truth.poses.iter().filter(|(t, _)| poses.contains_key(t)),
        )?;
        write_tum(&dir.join("estimate.tum"), poses.iter())?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&score)?);
    } else {
        println!("method {method}: {} frames", score.frames);
        println!(
            "  ATE {:.4} m (aligned {:.4} m, max {:.3} m)",
            score.ate_m, score.ate_aligned_m, score.max_error_m
        );
        if let Some(e) = &score.calib_error_ut_per_sensor {
            println!(
                "  calibration error e_θ {:.3} µT mean; per sensor {}",
                score.calib_error_ut.unwrap_or(f64::NAN),
                e.iter()
                    .map(|v| format!("{v:.3}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
        }
        println!(
            "  {:.3} ms per frame (p99 {:.3}), {} skipped readings, {} resets",
            score.frame_ms_mean, score.frame_ms_p99, score.skipped, score.resets
        );
    }
    Ok(())
}

/// TUM trajectory: `timestamp x y z qx qy qz qw`, seconds.
fn write_tum<'a>(
    path: &std::path::Path,
    poses: impl Iterator<Item = (&'a u64, &'a nalgebra::Isometry3<f64>)>,
) -> Result<()> {
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?,
    );
    for (t, p) in poses {
        let q = p.rotation.into_inner().coords;
        let v = p.translation.vector;
        writeln!(
            out,
            "{:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
            *t as f64 * 1e-9,
            v.x,
            v.y,
            v.z,
            q[0],
            q[1],
            q[2],
            q[3]
        )?;
    }
    Ok(())
}
