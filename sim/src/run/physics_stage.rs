//! The physics stage of a run: the robot follows its route in rapier, and each
//! step's true state goes to the sensor stage as a [`Frame`].

use std::sync::mpsc::SyncSender;

use nalgebra::Isometry3;

use super::sensor_stage::{Encoders, Frame};
use super::{RunSummary, Schedule};
use crate::drive::{wheel_speeds, Follower};
use crate::physics::Physics;
use crate::robot::Robot;
use crate::world::ROUTE_MAX_SPEED_MPS;

/// The physics side of a run: the robot follows the route, one [`Frame`] per step
/// to the sensor stage, until the route or the duration ends.
pub(super) struct PhysicsStage<'a> {
    pub(super) physics: Physics,
    pub(super) follower: Follower,
    pub(super) robot: &'a Robot,
    pub(super) effective_track_m: f64,
    pub(super) schedule: Schedule,
    /// The motors' torques are read only for a robot field ([`crate::robot_field`]).
    pub(super) needs_motor_torques: bool,
    /// The world's changes ([`crate::changes`]): their boxes leave and enter the
    /// physics at their step.
    pub(super) changes: &'a [crate::changes::Effect],
}

impl PhysicsStage<'_> {
    /// Run to the end, recording the travel in `summary`; dropping `tx` at the end
    /// tells the sensor stage that no more frames come.
    pub(super) fn run(
        mut self,
        tx: SyncSender<Frame>,
        summary: &mut RunSummary,
        progress: &mut dyn FnMut(f64, f64),
    ) {
        let schedule = self.schedule;
        // Progress once per simulated second.
        let progress_every = schedule.steps_per_s().max(1);
        let start_z = self.physics.map_from_base().translation.z;
        let mut last_xy = None::<[f64; 2]>;
        let mut step: u64 = 0;
        let mut pending: Vec<&crate::changes::Effect> = self.changes.iter().collect();
        loop {
            let t_s = schedule.time_s(step);
            pending.retain(|change| {
                let now = change.happened(t_s);
                if now {
                    self.physics
                        .change_obstacles(&change.removed, &change.added);
                }
                !now
            });
            let map_from_base = self.physics.map_from_base();
            if tx.send(self.frame(step, map_from_base)).is_err() {
                break; // the sensor stage failed; its error is reported by generate
            }
            let p = map_from_base.translation.vector;
            if let Some([x, y]) = last_xy {
                summary.distance_m += ((p.x - x).powi(2) + (p.y - y).powi(2)).sqrt();
            }
            last_xy = Some([p.x, p.y]);
            summary.max_height_error_m = summary.max_height_error_m.max((p.z - start_z).abs());
            summary.frames += 1;
            if step % progress_every == 0 {
                progress(t_s, schedule.total_s);
            }
            let finished = self.follower.finished() || schedule.duration_reached(t_s);
            if finished || t_s > schedule.limit_s {
                summary.route_finished = finished;
                summary.duration_s = t_s;
                break;
            }
            // The movers' bodies go where they are at the end of this step.
            self.physics.move_movers(schedule.time_s(step + 1));
            self.drive(map_from_base);
            if self.physics.touching_obstacle() {
                summary.contact_steps += 1;
            }
            if self.physics.touching_mover() {
                summary.mover_contact_steps += 1;
            }
            step += 1;
        }
    }

    /// The true state now, with the encoders on odometry steps.
    fn frame(&self, step: u64, map_from_base: Isometry3<f64>) -> Frame {
        let wheels = self.schedule.odometry_step(step).then(|| Encoders {
            side_angles_rad: side_angles(&self.physics),
            angles_rad: self.physics.wheel_angles().map(|(_, a)| a).collect(),
            rates_radps: self.physics.wheel_rates(),
        });
        Frame {
            step,
            map_from_base,
            wheels,
            motor_torques_nm: if self.needs_motor_torques {
                self.physics.wheel_torques_nm()
            } else {
                Vec::new()
            },
        }
    }

    /// Command the wheels from the follower and advance physics one step.
    fn drive(&mut self, map_from_base: Isometry3<f64>) {
        let p = map_from_base.translation.vector;
        let (_, _, yaw) = map_from_base.rotation.euler_angles();
        let cmd = self.follower.command(p.x, p.y, yaw, self.schedule.dt_s);
        let radius_m = self.robot.wheel_radius_m;
        let max_wheel_rate = ROUTE_MAX_SPEED_MPS / radius_m;
        let (left, right) = wheel_speeds(cmd, radius_m, self.effective_track_m, max_wheel_rate);
        self.physics.set_wheel_speeds(left, right);
        self.physics.step();
    }
}

/// Mean encoder angle of each side.
fn side_angles(physics: &Physics) -> (f64, f64) {
    let (mut l, mut nl, mut r, mut nr) = (0.0, 0, 0.0, 0);
    for (left, angle) in physics.wheel_angles() {
        if left {
            l += angle;
            nl += 1;
        } else {
            r += angle;
            nr += 1;
        }
    }
    (l / nl.max(1) as f64, r / nr.max(1) as f64)
}
