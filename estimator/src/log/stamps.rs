//! Time in a log: header stamps (when a sensor sampled), not MCAP log time (when a
//! recorder received the message), and readings grouped into frames by stamp.
//!
//! A real recorder's log time is the stamp plus a delivery latency of a few
//! milliseconds that differs message by message, and sensors read on one bus are
//! sampled in sequence, a fraction of the period apart. So a frame is the set of
//! readings whose stamps lie within a tolerance of the frame's first reading — by
//! default half the reading period, estimated from the stamps themselves (any
//! spread below half a period cannot be confused with the next sample) — and is
//! stamped with the mean of its readings' stamps. Or, with
//! [`ReadOptions::own_stamps`], each reading is used at its own stamp: a frame is
//! the readings of one instant, and drops are found from gaps in each sensor's
//! stamps.

use std::collections::BTreeMap;

use magsim_msgs as msgs;
use nalgebra::{Isometry3, Vector3};

use super::{Frame, ReadReport, Truth};

/// How readings are grouped into frames.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReadOptions {
    /// Readings within this of a frame's first reading belong to it, ns. `None`:
    /// half the reading period estimated from the stamps.
    pub frame_tolerance_ns: Option<u64>,
    /// Each reading at its own stamp: a frame holds only the readings of one
    /// instant (equal stamps), so sensors sampled in sequence each get the pose of
    /// their own instant (odometry interpolated to it) instead of the frame's mean
    /// stamp. Slots a frame leaves empty are then not missing readings; drops are
    /// found from gaps in each sensor's own stamps. Overrides the tolerance.
    pub own_stamps: bool,
    /// Topics, frames and units of a log that is not in magsim's contract
    /// ([`super::profile`]); `None`: the contract.
    pub profile: Option<std::sync::Arc<super::profile::InputProfile>>,
}

/// A frame tolerance given in ms, as ns: finite and ≥ 0.
pub fn tolerance_ns_of_ms(ms: f64) -> crate::error::Result<u64> {
    if ms.is_finite() && ms >= 0.0 {
        Ok((ms * 1e6).round() as u64)
    } else {
        Err(crate::error::Error::Invalid {
            what: format!("--frame-tolerance-ms must be finite and ≥ 0, got {ms}"),
        })
    }
}

/// A message's time: its header stamp, or its log time when the stamp is unset
/// (zero) or negative — logs whose writer left stamps empty keep working, and
/// magsim's own logs have stamp = log time.
pub fn stamp_or_log_time(stamp: msgs::Time, log_time_ns: u64) -> u64 {
    if stamp.sec < 0 || stamp == msgs::Time::default() {
        log_time_ns
    } else {
        stamp.to_nanos()
    }
}

/// One reading as read: its stamp, its sensor, its value (`None`: not finite).
#[derive(Clone, Copy, Debug)]
pub(super) struct Reading {
    pub(super) t_ns: u64,
    pub(super) sensor: usize,
    pub(super) value_ut: Option<Vector3<f64>>,
}

/// Counts stamps that go back in time on each topic (a key per topic).
#[derive(Default)]
pub(super) struct StampOrder {
    last: BTreeMap<usize, u64>,
    pub(super) out_of_order: u64,
}

impl StampOrder {
    pub(super) fn see(&mut self, key: usize, t_ns: u64) {
        if let Some(last) = self.last.insert(key, t_ns) {
            if t_ns < last {
                self.out_of_order += 1;
            }
        }
    }
}

/// The reading period, ns: the median over sensors of each sensor's median step
/// between distinct stamps (`None` with fewer than two stamps on every sensor).
pub fn reading_period_ns(readings: &[(u64, usize)]) -> Option<u64> {
    let mut by_sensor: BTreeMap<usize, Vec<u64>> = BTreeMap::new();
    for &(t, s) in readings {
        by_sensor.entry(s).or_default().push(t);
    }
    let mut medians: Vec<u64> = by_sensor
        .into_values()
        .filter_map(|mut t| {
            t.sort_unstable();
            t.dedup();
            let mut steps: Vec<u64> = t.windows(2).map(|w| w[1] - w[0]).collect();
            median(&mut steps)
        })
        .collect();
    median(&mut medians)
}

pub(crate) fn median(v: &mut [u64]) -> Option<u64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable(mid).1)
}

/// Group readings into frames of `n` sensors (see the module doc). Readings of a
/// sensor at a stamp it already has are duplicates (the first kept, counted in
/// `report.duplicated`); sensor slots a frame lacks (at own stamps: readings lost
/// in gaps of a sensor's stamps) are counted in `report.missing_readings`.
pub(super) fn group(
    mut readings: Vec<Reading>,
    n: usize,
    options: &ReadOptions,
    report: &mut ReadReport,
) -> Vec<Frame> {
    // A stable sort keeps the first of equal (stamp, sensor) first.
    readings.sort_by_key(|r| (r.t_ns, r.sensor));
    let before = readings.len();
    readings.dedup_by_key(|r| (r.t_ns, r.sensor));
    let placed = readings.len() as u64;
    report.duplicated += before as u64 - placed;
    let period = reading_period_ns(
        &readings
            .iter()
            .map(|r| (r.t_ns, r.sensor))
            .collect::<Vec<_>>(),
    );
    // One reading alone has no period: every stamp is then its own frame.
    let tolerance = if options.own_stamps {
        0
    } else {
        options
            .frame_tolerance_ns
            .or(period.map(|p| p / 2))
            .unwrap_or(0)
    };
    let mut gaps = if options.own_stamps {
        drops_by_gaps(&readings)
    } else {
        BTreeMap::new()
    };
    let dropped: u64 = gaps.values().sum();
    report.frame_tolerance_ns = tolerance;
    let mut frames = Vec::new();
    let mut open: Option<(u64, Vec<Option<Reading>>)> = None;
    let own = options.own_stamps;
    let mut close = |(_, slots): (u64, Vec<Option<Reading>>), frames: &mut Vec<Frame>| {
        let stamps: Vec<u64> = slots.iter().flatten().map(|r| r.t_ns).collect();
        let sum: u128 = stamps.iter().map(|&t| u128::from(t)).sum();
        let t_ns = (sum / stamps.len() as u128) as u64;
        let readings_ut: Vec<Option<Vector3<f64>>> =
            slots.iter().map(|r| r.and_then(|r| r.value_ut)).collect();
        // A frame's skipped readings: its empty and unusable slots; at own stamps,
        // its unusable readings and the drops found just before it.
        let skipped = if own {
            let unusable = slots
                .iter()
                .flatten()
                .filter(|r| r.value_ut.is_none())
                .count();
            unusable as u64 + gaps.remove(&t_ns).unwrap_or(0)
        } else {
            readings_ut.iter().filter(|r| r.is_none()).count() as u64
        };
        frames.push(Frame {
            t_ns,
            readings_ut,
            skipped: skipped as u32,
        });
    };
    for r in readings {
        let fits = open
            .as_ref()
            .is_some_and(|(first, slots)| r.t_ns - first <= tolerance && slots[r.sensor].is_none());
        if !fits {
            if let Some(frame) = open.take() {
                close(frame, &mut frames);
            }
            open = Some((r.t_ns, vec![None; n]));
        }
        if let Some((_, slots)) = open.as_mut() {
            slots[r.sensor] = Some(r);
        }
    }
    if let Some(frame) = open.take() {
        close(frame, &mut frames);
    }
    report.missing_readings = if own {
        dropped
    } else {
        frames
            .iter()
            .map(|f| f.readings_ut.len() as u64)
            .sum::<u64>()
            .saturating_sub(placed)
    };
    frames
}

/// Readings missing from each sensor's own sequence of stamps: a step of k
/// periods (k ≥ 2, rounded; the period is the sensor's median step) lost k − 1.
/// Keyed by the stamp of the reading after the gap, where the loss is reported.
fn drops_by_gaps(readings: &[Reading]) -> BTreeMap<u64, u64> {
    let mut by_sensor: BTreeMap<usize, Vec<u64>> = BTreeMap::new();
    for r in readings {
        by_sensor.entry(r.sensor).or_default().push(r.t_ns);
    }
    let mut gaps = BTreeMap::new();
    for stamps in by_sensor.values() {
        let mut steps: Vec<u64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
        let Some(period) = median(&mut steps).filter(|&p| p > 0) else {
            continue;
        };
        for w in stamps.windows(2) {
            let k = ((w[1] - w[0]) as f64 / period as f64).round() as u64;
            if k >= 2 {
                *gaps.entry(w[1]).or_insert(0) += k - 1;
            }
        }
    }
    gaps
}

/// The pose between `a` at `ta` and `b` at `tb` at `t` (linear in position,
/// slerp in rotation).
pub fn interpolate(
    a: &Isometry3<f64>,
    ta: u64,
    b: &Isometry3<f64>,
    tb: u64,
    t: u64,
) -> Isometry3<f64> {
    if tb <= ta {
        return *a;
    }
    let w = (t.saturating_sub(ta)) as f64 / (tb - ta) as f64;
    let translation = a.translation.vector.lerp(&b.translation.vector, w);
    // Rotations half a turn apart have no one path between them: the nearer one.
    let rotation = a
        .rotation
        .try_slerp(&b.rotation, w, 1e-12)
        .unwrap_or(if w < 0.5 { a.rotation } else { b.rotation });
    Isometry3::from_parts(translation.into(), rotation)
}

impl Truth {
    /// The true pose at `t_ns`, interpolated between the stamps either side;
    /// `None` outside the truth's time span.
    pub fn pose_at(&self, t_ns: u64) -> Option<Isometry3<f64>> {
        let (&ta, a) = self.poses.range(..=t_ns).next_back()?;
        if ta == t_ns {
            return Some(*a);
        }
        let (&tb, b) = self.poses.range(t_ns..).next()?;
        Some(interpolate(a, ta, b, tb, t_ns))
    }
}
