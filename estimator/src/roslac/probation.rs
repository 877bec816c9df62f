//! A hand-over on probation. A search chose its pose on the frames beside the
//! cause of the loss, where a wrong place that fits a wrong map can beat dead
//! reckoning; the frames after are evidence it never weighed. So for
//! `[recovery] confirm_m` of travel the dead-reckoned pose the hand-over replaced
//! is kept as a second hypothesis: moved by odometry and refined each frame by a
//! Gauss–Newton on the frame's window with the long-run θ (the found pose's own
//! step also descends a window θ first), and both are scored on each frame's
//! readings with the long-run θ, the reading scale of the hand-over and Huber's
//! loss ([`super::recovery`]'s hand-over test, frame by frame).
//!
//! - Undone as soon as the replaced pose leads by the hand-over's margin (ln N for
//!   N particles) after one window of travel: RoSLAC's own unit of evidence on a
//!   pose. Confirmed only after `confirm_m`: straight after a hand-over the robot
//!   is still where the search chose the found pose for fitting, so its lead there
//!   says little.
//! - Meanwhile neither the calibration (RLS) nor the reading scale learns: the
//!   found pose may be the wrong one. The last tracking pose a new search starts
//!   from follows the found pose; a loss during probation searches from the
//!   replaced pose instead if that leads.
//! - A slide ([`super::slide`]) is put on probation the same way: the pose
//!   before it, carried by odometry, is the replaced hypothesis, with a margin of
//!   ln 1000 (the slide gate's odds) in place of the search's ln N.
//! - On the warehouse with changes since its survey every search (seeds 1–10)
//!   hands over beside a rebar pallet the map lacks to a place 1.6 m off that fits
//!   the pallet's readings; the undo, with the bounded reading scale of
//!   [`super::health`], takes those runs from 0.13–4.46 m (seeds 1–6, 4 of 6 lost
//!   for good) to 0.10–0.13 m. A right hand-over (the kidnapping test) is
//!   confirmed: the pose it replaced is metres off.

use magsim_msgs::Calibration;
use nalgebra::Vector3;

use super::recovery::{robust_fit, TrajectoryFit};
use super::window::Sample;
use super::Roslac;
use crate::localizer::Planar;
use crate::pf::Placement;

/// The replaced hypothesis and both trajectories' fits since the hand-over.
#[derive(Clone, Debug)]
pub struct Probation {
    /// The replaced hypothesis, now.
    pub replaced: Planar,
    found_fit: TrajectoryFit,
    replaced_fit: TrajectoryFit,
    travelled_m: f64,
    /// The reading scale at the hand-over: the two fits are compared at one
    /// scale, which the frames at a wrong found pose must not raise.
    sigma_r_ut: f64,
    /// The margin the hand-over needed, which undoing it needs too.
    margin: f64,
}

/// What a probation concluded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    OnProbation,
    /// The replaced pose never led by the margin.
    Confirmed,
    /// The replaced pose leads by the margin.
    Undone,
}

impl Probation {
    pub fn new(replaced: Planar, sigma_r_ut: f64, margin: f64) -> Self {
        Self {
            replaced,
            found_fit: TrajectoryFit::default(),
            replaced_fit: TrajectoryFit::default(),
            travelled_m: 0.0,
            sigma_r_ut,
            margin,
        }
    }

    /// Score one frame's readings at both hypotheses (`found` is RoSLAC's pose,
    /// `self.replaced` already moved and refined).
    pub fn add(
        &mut self,
        found: &Planar,
        at: &Placement,
        calibration: &[Calibration],
        readings: &[Option<Vector3<f64>>],
        moved_m: f64,
    ) {
        self.travelled_m += moved_m;
        let sigma = self.sigma_r_ut;
        self.found_fit
            .add(&robust_fit(found, at, calibration, readings, sigma));
        self.replaced_fit.add(&robust_fit(
            &self.replaced,
            at,
            calibration,
            readings,
            sigma,
        ));
    }

    /// Whether the replaced pose explains the readings since better, by any amount.
    pub fn replaced_leads(&self) -> bool {
        self.replaced_fit.log_l > self.found_fit.log_l
    }

    /// Undone once the replaced pose leads by the margin after `window_m` of
    /// travel, confirmed after `confirm_m` (module docs).
    pub fn verdict(&self, window_m: f64, confirm_m: f64) -> Verdict {
        let undone = self.replaced_fit.log_l > self.found_fit.log_l + self.margin;
        if undone && self.travelled_m >= window_m.min(confirm_m) {
            Verdict::Undone
        } else if self.travelled_m >= confirm_m {
            Verdict::Confirmed
        } else {
            Verdict::OnProbation
        }
    }
}

impl Roslac {
    /// A frame of a hand-over's probation, after RoSLAC's own step moved the found
    /// pose: move the replaced pose by odometry and refine it on this frame's
    /// window, score both, and at the verdict keep the found pose or go back to the
    /// replaced one (either becomes the last tracking pose at `odom`). Returns the
    /// probation if it goes on.
    pub(super) fn try_handover(
        &mut self,
        mut probation: Probation,
        increment: &Planar,
        window: &[Vec<Sample>],
        readings_ut: &[Option<Vector3<f64>>],
        odom: Planar,
        moved_m: f64,
    ) -> Option<Probation> {
        let prediction = probation.replaced.compose(increment);
        probation.replaced = self
            .gauss_newton(prediction, &prediction, increment, window, &self.rls)
            .0;
        let at = Placement {
            map: &self.map,
            extrinsics: &self.extrinsics,
            z0: self.z0,
        };
        probation.add(&self.pose, &at, &self.rls, readings_ut, moved_m);
        match probation.verdict(self.config.window_m, self.config.recovery.confirm_m) {
            Verdict::OnProbation => return Some(probation),
            Verdict::Confirmed => self.slide.reset(),
            Verdict::Undone => {
                // The misfit the loss detector counted was the found pose's.
                self.pose = probation.replaced;
                self.undone_handovers += 1;
                self.health.reset();
                self.slide.reset();
            }
        }
        self.good = Some((self.pose, odom));
        None
    }
}
