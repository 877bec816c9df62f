//! What an estimator said of itself against what was true: its per-frame state
//! (`tracking`, `degraded`, `lost`) beside its position error. An estimator that
//! is 1 m off and says `tracking` misleads whatever uses its pose (a planner, a
//! map update), where one that says `degraded` or `lost` can be worked around;
//! ATE alone does not tell the two apart. The figures follow the robustness
//! issue's criterion ([`super::LOST_ERROR_M`]).
//!
//! Durations are summed stamp to stamp: frame k counts for the time to frame
//! k + 1 (the last frame for none), so a 100 Hz run's figures are exact to 10 ms.

use std::collections::BTreeMap;
use std::fmt::Write;

use serde::Serialize;

use crate::localizer::Health;
use crate::roslac::TrackState;

/// The estimator's states against its error, as `magsim score --json` prints
/// them under `integrity`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Integrity {
    /// Time with the position error beyond [`super::LOST_ERROR_M`], s.
    pub over_1m_s: f64,
    /// Of that, the time the estimator said `tracking`, s: confident and wrong.
    pub tracking_over_1m_s: f64,
    /// The longest stretch beyond 1 m while saying `tracking`, s.
    pub longest_tracking_over_1m_s: f64,
    /// Time the estimator said `degraded`, s.
    pub degraded_s: f64,
    /// Time the estimator said `lost`, s.
    pub lost_s: f64,
    /// Time it said `lost` while within 1 m, s (a search while the estimate it
    /// replaced was still right, or the time a search takes to be handed over).
    pub lost_within_1m_s: f64,
    /// From the first frame beyond 1 m to the first frame at or after it that is
    /// not `tracking`, s; `None` if the error never passed 1 m or was never
    /// flagged after it did.
    pub first_flag_after_1m_s: Option<f64>,
}

/// The integrity figures of `errors` (stamp ns, position error m, in time order)
/// against `health` (by stamp); `None` if no scored frame has a state.
pub fn integrity(errors: &[(u64, f64)], health: &BTreeMap<u64, Health>) -> Option<Integrity> {
    let threshold = super::LOST_ERROR_M;
    let mut out = Integrity::default();
    let (mut any, mut run, mut first_over) = (false, 0.0f64, None::<u64>);
    for (k, &(t, e)) in errors.iter().enumerate() {
        let Some(h) = health.get(&t) else {
            run = 0.0;
            continue;
        };
        any = true;
        let dt = errors
            .get(k + 1)
            .map_or(0.0, |&(next, _)| (next - t) as f64 * 1e-9);
        let over = e > threshold;
        if over {
            out.over_1m_s += dt;
            first_over.get_or_insert(t);
        }
        match h.state {
            TrackState::Tracking if over => {
                out.tracking_over_1m_s += dt;
                run += dt;
                out.longest_tracking_over_1m_s = out.longest_tracking_over_1m_s.max(run);
            }
            TrackState::Tracking => run = 0.0,
            TrackState::Degraded => {
                out.degraded_s += dt;
                run = 0.0;
            }
            TrackState::Lost => {
                out.lost_s += dt;
                if !over {
                    out.lost_within_1m_s += dt;
                }
                run = 0.0;
            }
        }
        if let (Some(t0), None, false) = (
            first_over,
            out.first_flag_after_1m_s,
            h.state == TrackState::Tracking,
        ) {
            out.first_flag_after_1m_s = Some((t - t0) as f64 * 1e-9);
        }
    }
    any.then_some(out)
}

/// The header of [`timeline_csv`].
pub const TIMELINE_HEADER: &str = "t_s,true_x_m,true_y_m,true_yaw_rad,x_m,y_m,yaw_rad,\
error_m,yaw_error_rad,state,consistency,sigma_r_ut";

/// One scored frame of a timeline.
pub struct TimelineFrame {
    pub t_ns: u64,
    /// True and estimated (x, y, yaw), m and rad.
    pub truth: [f64; 3],
    pub estimate: [f64; 3],
    pub health: Option<Health>,
}

/// A timeline as CSV ([`TIMELINE_HEADER`]): one row per frame, time from the
/// first frame's stamp, the yaw error wrapped to (−π, π]; the state and its
/// figures empty where the estimate has none (an external estimate).
pub fn timeline_csv(frames: &[TimelineFrame]) -> String {
    let mut text = String::from(TIMELINE_HEADER);
    text.push('\n');
    let t0 = frames.first().map_or(0, |f| f.t_ns);
    for f in frames {
        let [gx, gy, gyaw] = f.truth;
        let [x, y, yaw] = f.estimate;
        let error = (x - gx).hypot(y - gy);
        let yaw_error = crate::localizer::wrap(yaw - gyaw);
        let (state, q, s) = match f.health {
            Some(h) => (h.state.name(), figure(h.consistency), figure(h.sigma_r_ut)),
            None => ("", String::new(), String::new()),
        };
        let t = (f.t_ns - t0) as f64 * 1e-9;
        writeln!(
            text,
            "{t:.3},{gx:.4},{gy:.4},{gyaw:.5},{x:.4},{y:.4},{yaw:.5},\
             {error:.4},{yaw_error:.5},{state},{q},{s}"
        )
        .expect("writing to a String cannot fail");
    }
    text
}

/// A figure for the CSV: empty if not a number.
fn figure(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        String::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(state: TrackState) -> Health {
        Health {
            state,
            consistency: 1.0,
            sigma_r_ut: 0.5,
        }
    }

    /// 10 Hz frames: 1 s within 1 m, 2 s beyond it saying `tracking`, 1 s beyond
    /// it `degraded`, 1 s `lost` beyond it, 1 s `lost` back within it.
    #[test]
    fn the_time_spent_confident_and_wrong_is_counted_stamp_to_stamp() {
        use TrackState::*;
        let mut errors = Vec::new();
        let mut health = BTreeMap::new();
        let spans = [
            (0.2, Tracking, 10),
            (1.5, Tracking, 20),
            (1.5, Degraded, 10),
            (2.0, Lost, 10),
            (0.3, Lost, 10),
        ];
        let mut k = 0u64;
        for (error, state, frames) in spans {
            for _ in 0..frames {
                let t = k * 100_000_000;
                errors.push((t, error));
                health.insert(t, at(state));
                k += 1;
            }
        }
        let i = integrity(&errors, &health).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(close(i.over_1m_s, 4.0), "{i:?}");
        assert!(close(i.tracking_over_1m_s, 2.0), "{i:?}");
        assert!(close(i.longest_tracking_over_1m_s, 2.0), "{i:?}");
        assert!(close(i.degraded_s, 1.0), "{i:?}");
        // The last frame counts for no time: 2 s of `lost`, less one frame.
        assert!(close(i.lost_s, 1.9), "{i:?}");
        assert!(close(i.lost_within_1m_s, 0.9), "{i:?}");
        assert!(close(i.first_flag_after_1m_s.unwrap(), 2.0), "{i:?}");
    }

    #[test]
    fn an_estimate_without_states_has_no_integrity_and_a_run_never_lost_no_delay() {
        let errors: Vec<(u64, f64)> = (0..5).map(|k| (k * 10_000_000, 0.1)).collect();
        assert_eq!(integrity(&errors, &BTreeMap::new()), None);
        let health = errors
            .iter()
            .map(|&(t, _)| (t, at(TrackState::Degraded)))
            .collect();
        let i = integrity(&errors, &health).unwrap();
        assert_eq!(i.first_flag_after_1m_s, None);
        assert_eq!(i.over_1m_s, 0.0);
        assert!((i.degraded_s - 0.04).abs() < 1e-12);
    }

    #[test]
    fn states_parse_as_the_diagnostics_write_them() {
        for s in [TrackState::Tracking, TrackState::Degraded, TrackState::Lost] {
            assert_eq!(TrackState::from_name(s.name()), Some(s));
        }
        assert_eq!(TrackState::from_name(""), None);
        assert_eq!(TrackState::from_name("Tracking"), None);
    }

    #[test]
    fn a_timeline_row_holds_both_poses_the_error_and_the_state() {
        let frames = [
            TimelineFrame {
                t_ns: 5_000_000_000,
                truth: [1.0, 2.0, 3.1],
                estimate: [1.3, 2.4, -3.1],
                health: Some(at(TrackState::Degraded)),
            },
            TimelineFrame {
                t_ns: 5_010_000_000,
                truth: [1.0, 2.0, 0.0],
                estimate: [1.0, 2.0, 0.0],
                health: None,
            },
        ];
        let text = timeline_csv(&frames);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], TIMELINE_HEADER);
        let row: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(row.len(), TIMELINE_HEADER.split(',').count());
        assert_eq!(row[0], "0.000");
        assert_eq!(row[7], "0.5000");
        // 3.1 to −3.1 is a turn of 2π − 6.2 ≈ 0.083 rad, not −6.2.
        let yaw_error: f64 = row[8].parse().unwrap();
        assert!((yaw_error - (2.0 * std::f64::consts::PI - 6.2)).abs() < 1e-4);
        assert_eq!(&row[9..], ["degraded", "1.000", "0.500"]);
        assert_eq!(
            lines[2],
            "0.010,1.0000,2.0000,0.00000,1.0000,2.0000,0.00000,0.0000,0.00000,,,"
        );
    }
}
