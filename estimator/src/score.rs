//! Scoring an estimate against the ground truth (paper Eq. 26–27), one path for
//! `magsim score`, compare, the demo and the tests: an [`EstimateTrack`] — from an
//! estimate log or straight from a session's [`Outcome`] — and the log's [`Truth`]
//! give a [`Score`].
//!
//! - ATE: RMSE of the estimated `base_link` positions against the true ones at the
//!   same stamps, in the map frame, both as they are and after the rigid (rotation
//!   plus translation, no scale) alignment that minimises it (Umeyama/Kabsch, as
//!   `evo_ape --align` does).
//! - Calibration error per sensor, paired by frame id: e_θ = ‖θ_e − θ_g‖₂ over the
//!   twelve parameters with b in µT (Eq. 27), and its C part (dimensionless) and b
//!   part (µT); `null` for a method that does not estimate θ.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use magsim_msgs as msgs;
use msgs::Calibration;
use nalgebra::{Isometry3, Matrix3, Vector3};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::log::{ReadReport, Truth};
use crate::session::Outcome;

mod calibration;
pub mod external;
pub mod integrity;
pub mod tum;

pub use integrity::Integrity;

pub use calibration::{aligned_calibration_error, calibration_errors, calibration_field_errors};

/// The score, as `magsim score --json` prints it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Score {
    /// ATE in the map frame, no alignment, m.
    pub ate_m: f64,
    /// ATE after rigid alignment, m.
    pub ate_aligned_m: f64,
    /// Mean of the per-sensor e_θ at the end of the run, µT (`null` if the method
    /// does not estimate calibration).
    pub calib_error_ut: Option<f64>,
    pub calib_error_ut_per_sensor: Option<Vec<f64>>,
    /// The mean e_θ after turning every sensor's estimated θ by the one angle
    /// about base z that fits the truth best (C and b by R_iᵀ R_z(α) R_i), µT:
    /// e_θ up to the heading gauge, the one direction of θ no reading can fix (a
    /// common rotation of the array is a heading error; RoSLAC holds it at the
    /// mounting, and the true mounting errors' mean rotation stays in e_θ), as
    /// `ate_aligned_m` is ATE up to the frame. `null` without e_θ, or without the
    /// log's mountings of every sensor.
    pub calib_error_aligned_ut: Option<f64>,
    /// That angle, degrees.
    pub calib_aligned_rotation_deg: Option<f64>,
    /// Mean over the sensors of what θ's error does to this run's raw readings,
    /// µT: the RMS of ‖θ_e(B_raw) − θ_g(B_raw)‖ over them
    /// ([`calibration_field_errors`]). Unlike e_θ it leaves out the directions of
    /// θ the run's readings never excited (on a level robot, a C column on the
    /// near-constant vertical field traded for a bias), which no estimator can
    /// learn from the run. `null` without e_θ or without the log's raw readings.
    pub calib_field_error_ut: Option<f64>,
    pub calib_field_error_ut_per_sensor: Option<Vec<f64>>,
    /// ‖C_e − C_g‖_F per sensor.
    pub calib_error_c_per_sensor: Option<Vec<f64>>,
    /// ‖b_e − b_g‖ per sensor, µT.
    pub calib_error_b_ut_per_sensor: Option<Vec<f64>>,
    pub frame_ms_mean: f64,
    pub frame_ms_p99: f64,
    /// Frames scored (estimate stamps within the ground truth's time span).
    pub frames: usize,
    /// Estimates stamped before the first or after the last ground-truth pose
    /// (not scored, counted).
    pub outside_truth: u64,
    /// Readings missing or not finite, skipped by the estimator.
    pub skipped: u64,
    /// Resets of the estimate to ground truth, as the estimate declares them (its
    /// `magsim_estimate` metadata `resets`; magsim's estimators never reset).
    pub resets: u64,
    /// Largest position error, m.
    pub max_error_m: f64,
    /// The longest stretch of estimate time with a position error above
    /// [`LOST_ERROR_M`], s (0 if never): how long an estimator stayed lost.
    pub longest_over_1m_s: f64,
    /// The estimate's own states (`tracking`, `degraded`, `lost`) against its
    /// error ([`integrity`]); `null` for an estimate without states (an external
    /// one, PF).
    pub integrity: Option<Integrity>,
}

/// A position error above this is "lost" for [`Score::longest_over_1m_s`], m (the
/// robustness issue's criterion: no run more than 5 s beyond 1 m).
pub const LOST_ERROR_M: f64 = 1.0;

/// The longest stretch of time (s) over which `errors` (stamp ns, error m, in
/// time order) stay above `threshold_m`, from the first such stamp to the last.
pub fn longest_above(errors: &[(u64, f64)], threshold_m: f64) -> f64 {
    let (mut longest, mut since) = (0.0f64, None);
    for &(t, e) in errors {
        match (e > threshold_m, since) {
            (true, None) => since = Some(t),
            (true, Some(t0)) => longest = longest.max((t - t0) as f64 * 1e-9),
            (false, _) => since = None,
        }
    }
    longest
}

/// What scoring needs of an estimate.
#[derive(Clone, Debug, Default)]
pub struct EstimateTrack {
    pub method: String,
    /// Estimated `base_link` pose in `map`, by the stamp of the readings it
    /// estimates (ns).
    pub poses: BTreeMap<u64, Isometry3<f64>>,
    /// The final θ per sensor, in the estimate's sensor order (`None`: the method
    /// does not estimate calibration).
    pub calibration: Option<Vec<(String, Calibration)>>,
    /// The stamp the final θ is the estimate at, ns: scored against the true θ of
    /// that instant when θ drifts. `None`: against the log's last true θ.
    pub calibration_t_ns: Option<u64>,
    pub frame_ms: Vec<f64>,
    /// The state each frame reported, by stamp (empty for a method that reports
    /// none, and for external estimates).
    pub health: BTreeMap<u64, crate::localizer::Health>,
    pub skipped: u64,
    pub resets: u64,
    /// Where an external estimate came from (a TUM file, a topic of an MCAP), for
    /// the output; `None` for magsim's own estimates. External estimates have no
    /// calibration, per-frame timing or skipped-reading counts.
    pub external: Option<String>,
    /// What a reader should know about an external estimate: its poses are in
    /// frames other than `map → base_link` (scored as if they were).
    pub warnings: Vec<String>,
}

impl EstimateTrack {
    /// From a session's outcome, without a round trip through a file.
    pub fn from_outcome(outcome: &Outcome) -> Self {
        let run = &outcome.run;
        Self {
            method: outcome.method.name().into(),
            poses: run
                .t_ns
                .iter()
                .zip(&run.estimates)
                .map(|(t, e)| (*t, e.pose.at_height(outcome.z0)))
                .collect(),
            calibration: outcome.final_calibration(),
            calibration_t_ns: run.t_ns.last().copied(),
            frame_ms: run.frame_ms.clone(),
            health: run
                .t_ns
                .iter()
                .zip(&run.estimates)
                .filter_map(|(t, e)| Some((*t, e.health?)))
                .collect(),
            skipped: run.skipped_readings,
            resets: run.resets,
            external: None,
            warnings: Vec::new(),
        }
    }

    /// From an estimate log (`magsim estimate`'s output), with what the walk found.
    pub fn read(path: &Path) -> Result<(Self, ReadReport)> {
        let mut track = EstimateTrack::default();
        let mut calibration: Vec<(String, Calibration)> = Vec::new();
        let report = crate::log::read_messages(path, |topic, t, data| {
            if topic == msgs::topics::ESTIMATE_POSE {
                if let Ok(p) = msgs::decode::<msgs::PoseStamped>(data) {
                    let stamp = crate::log::stamps::stamp_or_log_time(p.header.stamp, t);
                    track.poses.insert(stamp, p.pose.to_isometry());
                }
            } else if topic == msgs::topics::ESTIMATE_CALIBRATION {
                if let Ok(c) = msgs::decode::<msgs::MagnetometerCalibration>(data) {
                    let theta = Calibration::from_msg(&c);
                    track.calibration_t_ns = Some(t);
                    match calibration.iter_mut().find(|(f, _)| *f == c.frame_id) {
                        Some(entry) => entry.1 = theta,
                        None => calibration.push((c.frame_id, theta)),
                    }
                }
            } else if topic == msgs::topics::ESTIMATE_DIAGNOSTICS {
                if let Ok(d) = msgs::decode::<msgs::EstimatorDiagnostics>(data) {
                    let stamp = crate::log::stamps::stamp_or_log_time(d.header.stamp, t);
                    if let Some(state) = crate::roslac::TrackState::from_name(&d.state) {
                        let health = crate::localizer::Health {
                            state,
                            consistency: d.consistency,
                            sigma_r_ut: d.residual_sigma_ut,
                        };
                        track.health.insert(stamp, health);
                    }
                    track.frame_ms.push(d.frame_ms);
                    track.skipped += u64::from(d.skipped_readings);
                    track.method = d.method;
                }
            }
        })?;
        if track.poses.is_empty() {
            return Err(Error::Missing {
                path: path.into(),
                what: "no /estimate/pose messages".into(),
            });
        }
        track.calibration = (!calibration.is_empty()).then_some(calibration);
        let meta = report.metadata.get("magsim_estimate");
        if let Some(resets) = meta.and_then(|m| m.get("resets")) {
            track.resets = resets.parse().map_err(|_| Error::Missing {
                path: path.into(),
                what: format!("magsim_estimate metadata: resets '{resets}' is not a count"),
            })?;
        }
        Ok((track, report))
    }
}

/// Score `estimate` against `truth`. Fails when they share no stamp (not the
/// estimate of this log) or the log has true θ but not for a sensor of the estimate.
pub fn score(truth: &Truth, estimate: &EstimateTrack) -> Result<Score> {
    // Truth is interpolated to each estimate's stamp (a recorder's truth and
    // estimate stamps need not coincide); estimates outside its span are counted.
    let mut outside_truth = 0;
    let mut errors = Vec::new();
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = estimate
        .poses
        .iter()
        .filter_map(|(t, e)| {
            let g = truth.pose_at(*t);
            outside_truth += u64::from(g.is_none());
            let (e, g) = (e.translation.vector, g?.translation.vector);
            errors.push((*t, (e - g).norm()));
            Some((e, g))
        })
        .collect();
    if pairs.is_empty() {
        return Err(Error::Invalid {
            what: format!(
                "none of the estimate's {} stamps lies within the log's ground truth: is the estimate of this log?",
                estimate.poses.len()
            ),
        });
    }
    let (ate_m, ate_aligned_m, max_error_m) = ate(&pairs);
    // e_θ needs both sides: a method that estimates θ, and a log that knows the
    // true θ (a real robot's log with mocap poses has none: its e_θ is null).
    let longest_over_1m_s = longest_above(&errors, LOST_ERROR_M);
    let integrity = integrity::integrity(&errors, &estimate.health);
    let calibration = match &estimate.calibration {
        Some(c) if !truth.calibration_history.is_empty() => {
            // A drifting θ (more than one true θ of a sensor over the log) is scored
            // against its truth at the estimate's instant; a single θ per sensor is
            // the same at every instant.
            let truth_then = match estimate.calibration_t_ns {
                Some(t) => truth.calibration_at(t),
                None => truth.calibration(),
            };
            let errors = calibration_errors(c, &truth_then)?;
            Some((
                errors,
                aligned_calibration_error(c, &truth_then, &truth.mountings),
                calibration_field_errors(c, &truth_then, &truth.reading_moments),
            ))
        }
        _ => None,
    };
    let (errors, aligned, field) = match calibration {
        Some((errors, aligned, field)) => (Some(errors), aligned, field),
        None => (None, None, None),
    };
    let (frame_ms_mean, frame_ms_p99) = mean_p99(&estimate.frame_ms);
    let column = |f: fn(&msgs::calibration::ThetaError) -> f64| {
        errors
            .as_ref()
            .map(|e| e.iter().map(f).collect::<Vec<f64>>())
    };
    let total = column(|e| e.total_ut);
    Ok(Score {
        ate_m,
        ate_aligned_m,
        calib_error_ut: total
            .as_ref()
            .map(|t| t.iter().sum::<f64>() / t.len().max(1) as f64),
        calib_error_ut_per_sensor: total,
        calib_error_aligned_ut: aligned.map(|(e, _)| e),
        calib_aligned_rotation_deg: aligned.map(|(_, a)| a.to_degrees()),
        calib_field_error_ut: field
            .as_ref()
            .map(|f| f.iter().sum::<f64>() / f.len().max(1) as f64),
        calib_field_error_ut_per_sensor: field,
        calib_error_c_per_sensor: column(|e| e.c),
        calib_error_b_ut_per_sensor: column(|e| e.b_ut),
        frame_ms_mean,
        frame_ms_p99,
        frames: pairs.len(),
        outside_truth,
        skipped: estimate.skipped,
        resets: estimate.resets,
        max_error_m,
        longest_over_1m_s,
        integrity,
    })
}

/// The scored frames of `estimate` (those within the truth's span) with the
/// truth at their stamps, for [`integrity::timeline_csv`].
pub fn timeline(truth: &Truth, estimate: &EstimateTrack) -> Vec<integrity::TimelineFrame> {
    let planar = |p: &Isometry3<f64>| {
        let v = p.translation.vector;
        [v.x, v.y, p.rotation.euler_angles().2]
    };
    estimate
        .poses
        .iter()
        .filter_map(|(&t, e)| {
            Some(integrity::TimelineFrame {
                t_ns: t,
                truth: planar(&truth.pose_at(t)?),
                estimate: planar(e),
                health: estimate.health.get(&t).copied(),
            })
        })
        .collect()
}

/// ATE (raw, aligned, max) of matched position pairs (estimate, truth).
pub fn ate(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> (f64, f64, f64) {
    if pairs.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let n = pairs.len() as f64;
    let rmse = |f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>| {
        (pairs
            .iter()
            .map(|(e, g)| (f(e) - g).norm_squared())
            .sum::<f64>()
            / n)
            .sqrt()
    };
    let raw = rmse(&|e| *e);
    let max = pairs
        .iter()
        .map(|(e, g)| (e - g).norm())
        .fold(0.0, f64::max);
    let (r, t) = rigid_alignment(pairs);
    let aligned = rmse(&|e| r * e + t);
    (raw, aligned, max)
}

/// The rotation and translation minimising Σ ‖R e + t − g‖² (Kabsch).
pub fn rigid_alignment(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> (Matrix3<f64>, Vector3<f64>) {
    let n = pairs.len() as f64;
    let me = pairs.iter().map(|(e, _)| e).sum::<Vector3<f64>>() / n;
    let mg = pairs.iter().map(|(_, g)| g).sum::<Vector3<f64>>() / n;
    let cov = pairs
        .iter()
        .map(|(e, g)| (g - mg) * (e - me).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return (Matrix3::identity(), mg - me);
    };
    let mut s = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    (r, mg - r * me)
}

/// Mean and 99th percentile.
pub fn mean_p99(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let idx = ((s.len() as f64 * 0.99).ceil() as usize).clamp(1, s.len()) - 1;
    (mean, s[idx])
}

/// Write poses as a TUM trajectory (`timestamp x y z qx qy qz qw`, seconds), for evo.
pub fn write_tum<'a>(
    path: &Path,
    poses: impl Iterator<Item = (u64, &'a Isometry3<f64>)>,
) -> Result<()> {
    let mut text = Vec::new();
    for (t, p) in poses {
        let q = p.rotation.into_inner().coords;
        let v = p.translation.vector;
        writeln!(
            text,
            "{:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
            t as f64 * 1e-9,
            v.x,
            v.y,
            v.z,
            q[0],
            q[1],
            q[2],
            q[3]
        )
        .expect("writing to memory cannot fail");
    }
    Ok(magsim_msgs::atomic::write_atomic(path, &text)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_longest_stretch_beyond_a_threshold_is_timed_from_stamp_to_stamp() {
        let s = 1_000_000_000u64;
        let errors = [
            (0, 0.1),
            (s, 1.5),
            (2 * s, 2.0),
            (3 * s, 0.5), // back: the first stretch lasted 1 s
            (4 * s, 1.1),
            (7 * s, 1.2),
            (9 * s, 3.0), // 5 s, to the end
        ];
        assert_eq!(longest_above(&errors, 1.0), 5.0);
        assert_eq!(longest_above(&errors, 5.0), 0.0);
        assert_eq!(longest_above(&[], 1.0), 0.0);
    }

    #[test]
    fn alignment_recovers_a_rigid_motion() {
        let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.0, 0.3).into_inner();
        let t = Vector3::new(1.0, -2.0, 0.0);
        let pairs: Vec<_> = (0..50)
            .map(|k| {
                let g = Vector3::new(k as f64 * 0.3, (k as f64 * 0.2).sin() * 4.0, 0.1);
                (r.transpose() * (g - t), g)
            })
            .collect();
        let (raw, aligned, _) = ate(&pairs);
        assert!(raw > 0.5 && aligned < 1e-9, "{raw} {aligned}");
    }

    #[test]
    fn sensors_pair_by_frame_id_not_by_position() {
        let truth: BTreeMap<String, Calibration> = [
            ("mag_0".to_string(), Calibration::identity()),
            (
                "mag_1".to_string(),
                Calibration {
                    c: Matrix3::identity() * 1.1,
                    b_ut: Vector3::new(3.0, 0.0, 4.0),
                },
            ),
        ]
        .into();
        // The estimate lists mag_1 only: its error must be against mag_1's truth.
        let estimated = vec![("mag_1".to_string(), Calibration::identity())];
        let e = calibration_errors(&estimated, &truth).unwrap();
        let expected = (3.0f64 * 0.01 + 25.0).sqrt();
        assert!((e[0].total_ut - expected).abs() < 1e-12, "{:?}", e[0]);
        assert!(calibration_errors(&[("mag_7".into(), Calibration::identity())], &truth).is_err());
    }

    #[test]
    fn a_drifting_theta_is_scored_against_its_truth_at_the_estimate_instant() {
        let mut truth = Truth::default();
        truth.poses.insert(5, Isometry3::identity());
        let at = |b: f64| Calibration {
            c: Matrix3::identity(),
            b_ut: Vector3::new(b, 0.0, 0.0),
        };
        // θ's b moves 1 µT a second; the estimate is of t = 1.5 s.
        let history: BTreeMap<u64, Calibration> =
            (0..4).map(|s| (s * 1_000_000_000, at(s as f64))).collect();
        truth.calibration_history.insert("mag_0".into(), history);
        assert_eq!(truth.calibration()["mag_0"], at(3.0));
        let mut track = EstimateTrack {
            poses: [(5, Isometry3::identity())].into(),
            calibration: Some(vec![("mag_0".into(), at(1.0))]),
            calibration_t_ns: Some(1_500_000_000),
            ..Default::default()
        };
        let s = score(&truth, &track).unwrap();
        assert!(s.calib_error_ut.unwrap().abs() < 1e-12, "truth of t = 1 s");
        // Without an instant (a single-θ log's case): the last truth.
        track.calibration_t_ns = None;
        let s = score(&truth, &track).unwrap();
        assert!((s.calib_error_ut.unwrap() - 2.0).abs() < 1e-12);
        // Before the first truth: the first.
        assert_eq!(truth.calibration_at(0)["mag_0"], at(0.0));
    }

    #[test]
    fn a_method_without_calibration_scores_null() {
        let mut truth = Truth::default();
        truth.poses.insert(5, Isometry3::identity());
        let track = EstimateTrack {
            poses: [(5, Isometry3::translation(0.3, 0.4, 0.0))].into(),
            ..Default::default()
        };
        let s = score(&truth, &track).unwrap();
        assert!((s.ate_m - 0.5).abs() < 1e-12);
        assert!(s.calib_error_ut.is_none() && s.calib_error_ut_per_sensor.is_none());
        let json = serde_json::to_value(&s).unwrap();
        assert!(json["calib_error_ut"].is_null());
        let elsewhere = EstimateTrack {
            poses: [(6, Isometry3::identity())].into(),
            ..Default::default()
        };
        assert!(score(&truth, &elsewhere).is_err());
    }

    #[test]
    fn resets_are_read_from_the_estimate_and_a_bad_count_is_refused() {
        let dir = std::env::temp_dir().join(format!("magsim-score-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, resets: &str| {
            let path = dir.join(name);
            let mut log = msgs::LogWriter::create(&path).unwrap();
            log.metadata(
                "magsim_estimate",
                [("resets".to_string(), resets.to_string())].into(),
            )
            .unwrap();
            let pose = msgs::PoseStamped {
                header: crate::output::map_header(7),
                pose: msgs::Pose::default(),
            };
            log.write(msgs::topics::ESTIMATE_POSE, 7, &pose).unwrap();
            log.finish().unwrap();
            path
        };
        let (track, _) = EstimateTrack::read(&write("three.mcap", "3")).unwrap();
        assert_eq!(track.resets, 3);
        assert!(
            track.calibration.is_none(),
            "no /estimate/calibration: null"
        );
        let e = EstimateTrack::read(&write("bad.mcap", "many"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.mcap") && e.contains("resets"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
