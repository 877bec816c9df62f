//! The sequence (paper Eq. 12–14): the frames kept, and the window of samples
//! placed relative to the current frame by odometry.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Vector3};

use super::RoslacConfig;
use crate::localizer::{rot_z, Planar};

/// A past frame kept for the sequence.
#[derive(Clone)]
pub(super) struct Past {
    pub(super) odom: Planar,
    pub(super) readings: Vec<Option<Vector3<f64>>>,
    pub(super) travelled_m: f64,
}

impl Past {
    fn present(&self) -> usize {
        self.readings.iter().flatten().count()
    }
}

/// How many frames make one instant of the whole array: 1 when frames hold
/// every sensor's reading (a dropped one here and there included), `n` when
/// each holds one (`--own-stamps`). The window's length bound counts instants,
/// so reading each sensor at its own stamp does not cut the window to a fifth
/// of its distance.
fn frames_per_instant(sensors: usize, frames: usize, readings: usize) -> usize {
    if readings == 0 {
        return 1;
    }
    ((sensors * frames) as f64 / readings as f64)
        .round()
        .max(1.0) as usize
}

/// One window sample for one sensor: sensor pose in the current base frame and the
/// raw reading.
#[derive(Clone, Copy)]
pub(super) struct Sample {
    /// Rotation of the sensor in the current `base_link` (before the yaw of x).
    pub(super) r_in_base: Matrix3<f64>,
    /// Position of the sensor in the current `base_link`.
    pub(super) p_in_base: Vector3<f64>,
    pub(super) raw_ut: Vector3<f64>,
}

/// The frames kept for the sequence, at most `max_window_frames` instants.
#[derive(Default)]
pub(super) struct History {
    frames: VecDeque<Past>,
    /// Readings held in `frames`.
    readings: usize,
}

impl History {
    /// Keep `past`, dropping the oldest frames beyond `max_instants` instants.
    pub(super) fn push(&mut self, past: Past, max_instants: usize) {
        let sensors = past.readings.len();
        self.readings += past.present();
        self.frames.push_back(past);
        let per_instant = frames_per_instant(sensors, self.frames.len(), self.readings);
        while self.frames.len() > max_instants * per_instant {
            if let Some(old) = self.frames.pop_front() {
                self.readings -= old.present();
            }
        }
    }

    /// The frames of the window at odometry `odom` after `travelled_m` of
    /// travel, newest first: those within `window_m` and `window_rad`, each
    /// with how far odometry has turned since it, rad.
    fn window_frames<'a>(
        &'a self,
        odom: &'a Planar,
        travelled_m: f64,
        config: &'a RoslacConfig,
    ) -> impl Iterator<Item = (&'a Past, f64)> + 'a {
        self.frames
            .iter()
            .rev()
            .map(move |p| (p, crate::localizer::wrap(odom.yaw - p.odom.yaw).abs()))
            .take_while(move |(p, turn)| {
                travelled_m - p.travelled_m <= config.window_m && *turn <= config.window_rad
            })
    }

    /// How far odometry has turned over the window at `odom` after
    /// `travelled_m` (the most its frames' headings differ from now's), rad,
    /// and the frames the window holds.
    pub(super) fn window_turn(
        &self,
        odom: &Planar,
        travelled_m: f64,
        config: &RoslacConfig,
    ) -> (f64, usize) {
        self.window_frames(odom, travelled_m, config)
            .fold((0.0, 0), |(most, n), (_, turn)| (turn.max(most), n + 1))
    }

    /// The window at odometry `odom` after `travelled_m` of travel: the frames
    /// within `window_m` and `window_rad`, evenly subsampled to `window_samples`,
    /// each sensor's samples placed in the current base frame.
    pub(super) fn window(
        &self,
        odom: &Planar,
        travelled_m: f64,
        extrinsics: &[(Matrix3<f64>, Vector3<f64>)],
        config: &RoslacConfig,
    ) -> Vec<Vec<Sample>> {
        let mut per_sensor = vec![Vec::new(); extrinsics.len()];
        let frames: Vec<&Past> = self
            .window_frames(odom, travelled_m, config)
            .map(|(p, _)| p)
            .collect();
        let k = config.window_samples.max(1);
        let step = (frames.len() as f64 / k as f64).max(1.0);
        let mut f = 0.0;
        while (f as usize) < frames.len() {
            let past = frames[f as usize];
            place(
                odom,
                &past.odom,
                &past.readings,
                extrinsics,
                &mut per_sensor,
            );
            f += step;
        }
        per_sensor
    }
}

/// Add a past frame's readings (at odometry `past`) to each sensor's samples,
/// placed in the base frame at odometry `now`.
pub(super) fn place(
    now: &Planar,
    past: &Planar,
    readings: &[Option<Vector3<f64>>],
    extrinsics: &[(Matrix3<f64>, Vector3<f64>)],
    per_sensor: &mut [Vec<Sample>],
) {
    let rel = now.between(past); // the past frame in the current base frame
    let (r_rel, t_rel) = (rot_z(rel.yaw), Vector3::new(rel.x, rel.y, 0.0));
    for ((samples, (r_m, p_m)), raw) in per_sensor.iter_mut().zip(extrinsics).zip(readings) {
        if let Some(raw_ut) = *raw {
            samples.push(Sample {
                r_in_base: r_rel * r_m,
                p_in_base: t_rel + r_rel * p_m,
                raw_ut,
            });
        }
    }
}
