//! RoSLAC's frames while lost ([`super::recovery`]): the search started
//! around the odometry-propagated pose, a pose search or, while the long-run θ
//! does not yet tell the readings, a joint one; the hand-over test; what the
//! RLS learns from a joint search's frames; and the start check, a joint
//! search beside the tracking while the start's θ is its prior.

use magsim_msgs::Calibration;
use nalgebra::Vector3;

use super::probation::Probation;
use super::recovery::{Relocalizer, Search};
use super::snapshot::{RlsPart, RlsState};
use super::window::Sample;
use crate::localizer::Planar;
use crate::pf::Placement;
use crate::rbpf::RbpfConfig;

impl super::Roslac {
    /// The map, the sensors' mountings and the base's height, as the particle
    /// sets read them.
    fn placement(&self) -> Placement<'_> {
        Placement {
            map: &self.map,
            extrinsics: &self.extrinsics,
            z0: self.z0,
        }
    }

    /// The window's reach, half its length and half its turning bound (m,
    /// rad): a search narrowed within it hands over to the window's fits.
    fn reach(&self) -> (f64, f64) {
        (self.config.window_m / 2.0, self.config.window_rad / 2.0)
    }

    /// The pose a search starts from: the last tracking pose moved by odometry since.
    pub(super) fn propagated(&self, odom: &Planar) -> Planar {
        match self.good {
            Some((pose, at)) => pose.compose(&at.between(odom)),
            None => self.pose,
        }
    }

    /// Begin a search around the odometry-propagated pose, wider if the last
    /// hand-over was recent; where the frozen θ does not tell this frame's
    /// `readings` within the reading scale, a joint search (module docs).
    pub(super) fn start_search(
        &mut self,
        odom: Planar,
        attempt: u32,
        readings: &[Option<Vector3<f64>>],
    ) {
        let around = self.propagated(&odom);
        let mut search = match self.theta_tells(readings) {
            true => Relocalizer::start(&self.config.recovery, around, attempt, self.seed),
            false => self.joint_search(around, attempt, None),
        };
        search.follow(odom);
        self.search = Some(search);
        self.slide.reset();
    }

    /// A joint search around `around` at doubling `attempt`, of `particles`
    /// (`None`: the search's own number).
    fn joint_search(&self, around: Planar, attempt: u32, particles: Option<usize>) -> Relocalizer {
        let rbpf = RbpfConfig {
            prior_c: self.config.prior_c,
            prior_b_ut: self.config.prior_b_ut,
            heading_gauge_bound_rad: self
                .config
                .hold_heading_gauge
                .then_some(self.config.heading_gauge_bound_rad),
            ..Default::default()
        };
        let at = self.placement();
        let recovery = &self.config.recovery;
        let rls = (self.rls_a.clone(), self.rls_c.clone());
        Relocalizer::start_joint(
            recovery, around, attempt, self.seed, rbpf, &at, particles, rls,
        )
    }

    /// The first frame: where its readings are not told by θ (the prior), a
    /// joint search around the start begins beside the tracking (the start
    /// check, [`Roslac::check_start`]).
    pub(super) fn begin_start_check(&mut self, odom: Planar, readings: &[Option<Vector3<f64>>]) {
        if self.theta_tells(readings) {
            return;
        }
        // RBPF's own particle count (the paper's n): the check runs at every
        // start from the prior, beside the tracking, where a search's 50 000
        // cost 2 s a run (warehouse, 90 s: 0.15 → 0.38 ms per frame; with
        // 3000, 0.14 ms), and RBPF's per-particle θ and resampling narrow
        // the set without a search's fine spacing (the warehouse's wrong
        // starts below are found to within 9 cm either way).
        let particles = RbpfConfig::default().particles.particles;
        let mut check = self.joint_search(self.pose, 0, Some(particles));
        check.follow(odom);
        self.start_check = Some(check);
    }

    /// A frame of the start check. While θ is its prior the consistency test
    /// expects the hard iron's tens of µT, so a wrong start is not inconsistent
    /// and the θ learnt there fits it (README, "Knowing when it is lost"): the
    /// start check is a joint search from the start pose, beside the tracking,
    /// until it has narrowed or given up. Its pose, refined, replaces RoSLAC's
    /// only if its trajectory explains the check's frames better, each with the
    /// θ learnt along it, by the search's margin (the hand-over test, against
    /// RoSLAC's own pose in place of dead reckoning); the RLS then starts again
    /// from the prior with the check's frames along the found trajectory, and
    /// the hand-over is on probation as a search's is.
    pub(super) fn check_start(&mut self, odom: Planar, readings: &[Option<Vector3<f64>>]) {
        let Some(mut check) = self.start_check.take() else {
            return;
        };
        let at = self.placement();
        let sigma_r = self.health.sigma_r_ut();
        let converge = self.reach();
        let recovery = &self.config.recovery;
        let found = match check.step(recovery, odom, readings, &at, &self.rls, sigma_r, converge) {
            Search::Searching => {
                self.start_check = Some(check);
                return;
            }
            Search::GaveUp => return,
            Search::Found(pose) => pose,
        };
        // Both refined on the check's frames: the tracked pose is a window's
        // fit, not one on these frames, and left as it is would lose to any
        // refined pose near it by what the refinement gains.
        let (found, found_theta) = self.refined(&check, found, odom);
        let (tracked, tracked_theta) = self.refined(&check, self.pose, odom);
        // Within the window's reach (the bound the check converged within) the
        // windows' own fits correct the start; the check is for a start beyond
        // it. (Handing over within it, to the check's pose and a calibration
        // started again from its frames, moved the suite's cells both ways:
        // the parking deck 0.022 → 0.020 m, the hall on map draw 2 0.13 →
        // 0.18–0.25 m, whose check headings, barely told on a straight drive
        // with the hard iron unknown, were 2–3° off.)
        let moved = tracked.between(&found);
        if moved.x.hypot(moved.y) < converge.0 && moved.yaw.abs() < converge.1 {
            return;
        }
        let degraded_q = self.health.config.degraded_q;
        let calibrations = (found_theta.as_slice(), tracked_theta.as_slice());
        if !check.hands_over(found, tracked, odom, &at, calibrations, sigma_r, degraded_q) {
            return;
        }
        let prior = RlsState::prior(&self.rls_prior, self.extrinsics.len());
        self.restore(prior.clone());
        (self.confirmed, self.pending) = (prior.clone(), prior);
        (self.snapshots, self.tracked_since_snapshot_m) = (0, 0.0);
        let (_, parts) = self.fitted_along(&check, found, odom);
        self.learn(&parts);
        self.pose = found;
        self.relocalizations += 1;
        self.replaced_by_check = true;
        self.since_handover = Some((0.0, 0));
        self.probation = Some(Probation::new(tracked, sigma_r, check.chance()));
        self.good = Some((found, odom));
        self.health.reset();
        self.slide.reset();
    }

    /// A frame while lost: the pose follows odometry, θ stays frozen, the search
    /// runs; on success RoSLAC takes over from the found pose.
    pub(super) fn search_step(
        &mut self,
        odom: Planar,
        prediction: Planar,
        readings: &[Option<Vector3<f64>>],
    ) {
        self.pose = prediction;
        let converge = self.reach();
        let Some(mut search) = self.search.take() else {
            return;
        };
        let at = self.placement();
        let sigma_r = self.health.sigma_r_ut();
        match search.step(
            &self.config.recovery,
            odom,
            readings,
            &at,
            &self.rls,
            sigma_r,
            converge,
        ) {
            Search::Searching => self.search = Some(search),
            Search::Found(pose) => {
                // The found pose replaces dead reckoning only if it explains the
                // search's readings as the model predicts and better than dead
                // reckoning (recovery's module docs): a loss declared from a
                // map's error or a field the map lacks leaves no pose consistent,
                // and a particle search on that map then finds a wrong place as
                // readily as the right one. A joint search's trajectories are
                // each read with the θ the RLS would learn along it.
                let (pose, found_theta, dead_theta) = match search.joint() {
                    true => {
                        let (pose, theta) = self.refined(&search, pose, odom);
                        (pose, theta, self.fitted_along(&search, prediction, odom).0)
                    }
                    false => (pose, self.rls.clone(), self.rls.clone()),
                };
                let degraded_q = self.health.config.degraded_q;
                let hand_over = search.hands_over(
                    pose,
                    prediction,
                    odom,
                    &at,
                    (&found_theta, &dead_theta),
                    sigma_r,
                    degraded_q,
                );
                let chance = search.chance();
                self.since_handover = Some((0.0, search.attempt));
                if hand_over {
                    if search.joint() {
                        // The RLS learns the search's frames at the found
                        // trajectory, as it would have learnt them tracking.
                        let (_, parts) = self.fitted_along(&search, pose, odom);
                        self.learn(&parts);
                    }
                    self.pose = pose;
                    self.relocalizations += 1;
                    self.probation = Some(Probation::new(prediction, sigma_r, chance));
                } else if !search.joint() {
                    // No pose explains the readings better: the residuals are the
                    // floor's, not a wrong pose's, so the reading scale takes them,
                    // at most doubling per search (a disturbance above `lost_q`
                    // times the scale never teaches it, and would keep RoSLAC
                    // lost for good). Not after a joint search: there the
                    // residuals are the prior θ's too.
                    let window = self.window(&odom);
                    let fit = self.window_fit(&prediction, &window);
                    self.health.accept_scale(&fit);
                }
                self.good = Some((self.pose, odom));
                self.health.reset();
                self.slide.reset();
            }
            Search::GaveUp => {
                let attempt = search.attempt + 1;
                self.start_search(odom, attempt, readings);
            }
        }
    }

    /// Whether the RLS's θ knows `readings` within the reading scale: what it
    /// does not know of them (as the consistency test counts it, mean over
    /// the sensors) is at most σ_r². A pose search weighs every particle with
    /// that θ; where its error on a reading exceeds the reading's σ, the
    /// particles' likelihoods rank θ's error, not their poses.
    fn theta_tells(&self, readings: &[Option<Vector3<f64>>]) -> bool {
        let s2 = self.health.sigma_r_ut().powi(2);
        let (mut sum, mut n) = (0.0, 0);
        for (reading, a) in readings.iter().zip(&self.rls_a) {
            let (Some(raw), Some(cov)) = (reading, a.cholesky().map(|c| c.inverse())) else {
                continue;
            };
            sum += super::health::theta_variance_ut2(&cov, raw, s2);
            n += 1;
        }
        n == 0 || sum / n as f64 <= s2
    }

    /// A joint search's pose `found` refined on the search's frames: θ fitted
    /// along its trajectory ([`Roslac::fitted_along`]) and the end pose by
    /// Gauss–Newton in turn, the pose's prior the window's reach (the bound the
    /// search converged within); with that pose's θ. The set's mean pose is a
    /// mean over particles whose θ each absorbed part of their pose error.
    fn refined(
        &self,
        search: &Relocalizer,
        found: Planar,
        odom: Planar,
    ) -> (Planar, Vec<Calibration>) {
        let window = search.samples(odom, &self.extrinsics);
        let prior = self.reach();
        let mut pose = found;
        for _ in 0..self.config.alternations {
            let (theta, _) = self.fitted_along(search, pose, odom);
            pose = self
                .gauss_newton_with(pose, &found, &window, &theta, prior)
                .0;
        }
        (pose, self.fitted_along(search, pose, odom).0)
    }

    /// θ as the RLS would have it with the search's frames learnt along the
    /// trajectory that ends at `end` at odometry `odom`, held to the heading
    /// gauge, and those frames' sums per sensor.
    fn fitted_along(
        &self,
        search: &Relocalizer,
        end: Planar,
        odom: Planar,
    ) -> (Vec<Calibration>, Vec<RlsPart>) {
        let mut parts = vec![RlsPart::default(); self.extrinsics.len()];
        for (pose, readings) in search.trajectory(end, odom) {
            for (i, (reading, &(r_in_base, p_in_base))) in
                readings.iter().zip(&self.extrinsics).enumerate()
            {
                let Some(raw_ut) = *reading else { continue };
                let s = Sample {
                    r_in_base,
                    p_in_base,
                    raw_ut,
                };
                parts[i].add(&self.rls_part(&s, &pose));
            }
        }
        let mut theta: Vec<Calibration> = parts
            .iter()
            .enumerate()
            .map(|(i, part)| {
                let (a, c) = match search.rls_at_start() {
                    Some((a, c)) => (a[i], c[i]),
                    None => (self.rls_a[i], self.rls_c[i]),
                };
                (a + part.a).cholesky().map_or(self.rls[i], |f| {
                    Calibration::from_vector(&f.solve(&(c + part.c)))
                })
            })
            .collect();
        if self.config.hold_heading_gauge {
            self.gauge
                .hold(&mut theta, self.config.heading_gauge_bound_rad);
        }
        (theta, parts)
    }
}
