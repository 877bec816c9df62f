//! RoSLAC's frames while lost ([`super::recovery`]): the search started
//! around the odometry-propagated pose, a pose search or, while the long-run θ
//! does not yet tell the readings, a joint one; the hand-over test; and what
//! the RLS learns from a joint search's frames.

use magsim_msgs::Calibration;
use nalgebra::Vector3;

use super::probation::Probation;
use super::recovery::{Relocalizer, Search};
use super::snapshot::RlsPart;
use super::window::Sample;
use crate::localizer::Planar;
use crate::pf::Placement;
use crate::rbpf::RbpfConfig;

impl super::Roslac {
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
        let (recovery, seed) = (&self.config.recovery, self.seed);
        let mut search = if !self.theta_tells(readings) {
            let rbpf = RbpfConfig {
                prior_c: self.config.prior_c,
                prior_b_ut: self.config.prior_b_ut,
                heading_gauge_bound_rad: self
                    .config
                    .hold_heading_gauge
                    .then_some(self.config.heading_gauge_bound_rad),
                ..Default::default()
            };
            let at = Placement {
                map: &self.map,
                extrinsics: &self.extrinsics,
                z0: self.z0,
            };
            Relocalizer::start_joint(recovery, around, attempt, seed, rbpf, &at)
        } else {
            Relocalizer::start(recovery, around, attempt, seed)
        };
        search.follow(odom);
        self.search = Some(search);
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
        let converge = (self.config.window_m / 2.0, self.config.window_rad / 2.0);
        let Some(mut search) = self.search.take() else {
            return;
        };
        let at = Placement {
            map: &self.map,
            extrinsics: &self.extrinsics,
            z0: self.z0,
        };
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
                self.since_handover = Some((0.0, search.attempt));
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
            sum += super::theta_variance_ut2(&cov, raw, s2);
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
        let prior = (self.config.window_m / 2.0, self.config.window_rad / 2.0);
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
                (self.rls_a[i] + part.a)
                    .cholesky()
                    .map_or(self.rls[i], |c| {
                        Calibration::from_vector(&c.solve(&(self.rls_c[i] + part.c)))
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
