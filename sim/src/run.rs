//! One run: drive a route in physics, sample the sensors, write the log.
//!
//! Per physics step (100 Hz): follower → wheel motors → rapier step → true pose →
//! for each magnetometer `B_raw = C⁻¹ (R_map_from_sensorᵀ · M(p_sensor) − b) + n`
//! → `/mag/<i>`, `/truth/mag/<i>`, `/ground_truth/pose`, all with one stamp.
//! Every `odom_every` steps (50 Hz): encoders → `/joint_states`, wheel odometry →
//! `/odom`. `/tf_static` and `/truth/calibration` open the log; the world file and
//! the URDF travel as attachments, the settings as the `magsim` metadata record.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use magsim_msgs as msgs;
use msgs::topics;

use crate::drive::{wheel_speeds, Follower, FollowerConfig};
use crate::error::{Error, Result};
use crate::field::TiledField;
use crate::log::LogWriter;
use crate::physics::{Physics, PhysicsConfig};
use crate::robot::Robot;
use crate::sensors::{Calibration as Distortion, DistortionSpec, Noise, WheelOdometry};
use crate::world::World;

/// Settings of one run. Defaults: the world's localization route, seed 0, the whole
/// route, the default distortion set, σ = 0.2 µT, magnetometers at 100 Hz,
/// odometry at 50 Hz.
#[derive(Clone, Debug)]
pub struct RunConfig {
    pub route: Option<String>,
    pub seed: u64,
    /// Simulated seconds; `None` drives the route once.
    pub duration_s: Option<f64>,
    pub distortion: DistortionSpec,
    pub noise_ut: f64,
    /// Odometry and joint states are published every this many 100 Hz steps.
    pub odom_every: u32,
    /// Skid-steer effective track as a multiple of the geometric track, for the
    /// drive's mixing and the odometry. Default [`SKID_TRACK_SCALE`].
    pub track_scale: f64,
}

/// A skid steer's effective track over its geometric track, as a user calibrates
/// it: the ratio of the yaw the encoders imply with the geometric track to the true
/// yaw. rapier's contact model gives 2.19 turning in place and 2.22 in moving turns
/// for the Scout Mini at friction 0.8 (DESIGN.md's trial found "about 2"); the
/// `skid_steer_track_scale_is_calibrated` test in `tests/generate.rs` measures it.
pub const SKID_TRACK_SCALE: f64 = 2.22;

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            route: None,
            seed: 0,
            duration_s: None,
            distortion: DistortionSpec::Default,
            noise_ut: 0.2,
            odom_every: 2,
            track_scale: SKID_TRACK_SCALE,
        }
    }
}

/// What a run did, for the program's report and for tests.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub route: String,
    pub duration_s: f64,
    pub distance_m: f64,
    pub frames: u64,
    pub messages: u64,
    pub dipoles: usize,
    /// Steps in which the robot penetrated an obstacle.
    pub contact_steps: u64,
    /// Largest distance of the robot from the floor plane's expected height, m.
    pub max_height_error_m: f64,
    pub route_finished: bool,
    /// Odometry position error at the end, m, and per 100 m driven.
    pub odom_final_error_m: f64,
    pub odom_error_per_100m: f64,
    pub odom_final_yaw_error_rad: f64,
}

/// Magnetometer rate: one reading per physics step.
pub const STEP_S: f64 = 0.01;
const STEP_NS: u64 = 10_000_000;
/// Frames per batch of the sensor stage.
const BATCH: usize = 32;

/// Generate one run into `out`. `progress(simulated_s, total_s)` is called now and
/// then for a progress bar.
pub fn generate(
    world: &World,
    world_text: &str,
    robot: &Robot,
    config: &RunConfig,
    out: &Path,
    progress: &mut dyn FnMut(f64, f64),
) -> Result<RunSummary> {
    if let Some(d) = config.duration_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::Invalid {
                what: format!("duration must be a positive number of seconds, got {d}"),
            });
        }
    }
    if !(config.odom_every >= 1 && config.track_scale > 0.0) {
        return Err(Error::Invalid {
            what: "odometry divider and track scale must be positive".into(),
        });
    }
    let route = match &config.route {
        Some(name) => world.route(name)?,
        None => world.default_route()?,
    };
    let noise = Noise::new(config.noise_ut)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let distortions = config.distortion.resolve(robot.sensors.len(), &mut rng)?;

    let dipoles = crate::steel::world_dipoles(world);
    let field = crate::steel::world_field(world, &dipoles);
    let mut follower = Follower::new(
        route,
        FollowerConfig::default(),
        config.duration_s.is_some(),
    );
    let start = follower.start_pose();
    let mut physics = Physics::new(world, robot, start, PhysicsConfig::default())?;
    let effective_track = robot.track_m * config.track_scale;
    let max_wheel_rate = 3.0 / robot.wheel_radius_m;

    // Let the robot settle onto its wheels before the log starts.
    for _ in 0..50 {
        physics.step();
    }

    let lap_s = follower.lap_length_m() / route.speed_mps;
    let total_s = config.duration_s.unwrap_or(lap_s * 1.3 + 10.0);
    // A route that cannot be finished (robot stuck) must not run forever.
    let limit_s = config.duration_s.unwrap_or(lap_s * 3.0 + 60.0);

    let mut log = LogWriter::create(out)?;
    write_header(
        &mut log,
        world,
        world_text,
        robot,
        config,
        route,
        &distortions,
        dipoles.len(),
    )?;
    let mut summary = RunSummary {
        route: route.name.clone(),
        dipoles: dipoles.len(),
        ..Default::default()
    };

    // Two stages on two threads: physics produces the true state of every step, the
    // sensor stage turns it into readings and log records, in step order.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Frame>(512);
    let sensor_stage = SensorStage {
        robot,
        field: &field,
        distortions: &distortions,
        noise,
        noise_ut: config.noise_ut,
        odom_every: config.odom_every,
        odometry: WheelOdometry::new(robot.wheel_radius_m, effective_track),
        map_from_odom: planar(physics.map_from_base()),
        wheel_joints: robot.wheels.iter().map(|w| w.joint.clone()).collect(),
    };
    // The path the robot will sensor, every 0.5 m with the array's width and some
    // slack either side, so the far-field tiles can be built ahead of it.
    let ahead_m = (total_s.min(limit_s) * route.speed_mps).min(follower.lap_length_m() * 3.0);
    let route_points: Vec<[f64; 3]> = (0..=(ahead_m / 0.5) as usize)
        .flat_map(|k| {
            let s = k as f64 * 0.5;
            let (a, b) = (follower.point_at(s), follower.point_at(s + 0.5));
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = (dx * dx + dy * dy).sqrt().max(1e-9);
            let (nx, ny) = (-dy / len, dx / len);
            [-0.8, 0.0, 0.8].map(|o| {
                [
                    a[0] + o * nx,
                    a[1] + o * ny,
                    robot.sensors[0].base_from_sensor.translation.z + robot.wheel_radius_m,
                ]
            })
        })
        .collect();
    let outcome = std::thread::scope(|scope| {
        let field_ref = &field;
        scope.spawn(move || field_ref.prefetch(&route_points));
        let worker =
            scope.spawn(move || sensor_stage.run(rx, &mut log, &mut rng).map(|o| (o, log)));
        let start_z = physics.map_from_base().translation.z;
        let mut last_xy = None::<[f64; 2]>;
        let mut step: u64 = 0;
        loop {
            let t_s = step as f64 * STEP_S;
            let map_from_base = physics.map_from_base();
            let odometry_step = step % u64::from(config.odom_every) == 0;
            let frame = Frame {
                step,
                map_from_base,
                wheels: if odometry_step {
                    Some((
                        side_angles(&physics),
                        physics.wheel_angles().map(|(_, a)| a).collect(),
                        physics.wheel_rates(),
                    ))
                } else {
                    None
                },
            };
            if tx.send(frame).is_err() {
                break; // the sensor stage failed; its error is reported below
            }
            let p = map_from_base.translation.vector;
            if let Some([x, y]) = last_xy {
                summary.distance_m += ((p.x - x).powi(2) + (p.y - y).powi(2)).sqrt();
            }
            last_xy = Some([p.x, p.y]);
            summary.max_height_error_m = summary.max_height_error_m.max((p.z - start_z).abs());
            summary.frames += 1;
            if step % 100 == 0 {
                progress(t_s, total_s);
            }
            let done = match config.duration_s {
                Some(d) => t_s + STEP_S > d + 1e-9 || follower.finished(),
                None => follower.finished(),
            };
            if done || t_s > limit_s {
                summary.route_finished = follower.finished()
                    || config.duration_s.is_some_and(|d| t_s + STEP_S > d + 1e-9);
                summary.duration_s = t_s;
                break;
            }
            // Drive to the next instant.
            let (_, _, yaw) = map_from_base.rotation.euler_angles();
            let cmd = follower.command(p.x, p.y, yaw, STEP_S);
            let (left, right) =
                wheel_speeds(cmd, robot.wheel_radius_m, effective_track, max_wheel_rate);
            physics.set_wheel_speeds(left, right);
            physics.step();
            if physics.touching_obstacle() {
                summary.contact_steps += 1;
            }
            step += 1;
        }
        drop(tx);
        worker
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    });
    let (outcome, log) = outcome?;
    summary.messages = outcome.messages;
    let e = outcome.odom_in_map.translation.vector - outcome.last_map_from_base.translation.vector;
    summary.odom_final_error_m = (e.x * e.x + e.y * e.y).sqrt();
    summary.odom_error_per_100m = summary.odom_final_error_m / summary.distance_m.max(1e-9) * 100.0;
    let yaw_truth = outcome.last_map_from_base.rotation.euler_angles().2;
    summary.odom_final_yaw_error_rad =
        crate::drive::wrap(outcome.odom_in_map.rotation.euler_angles().2 - yaw_truth).abs();
    progress(summary.duration_s, summary.duration_s);
    log.finish()?;
    Ok(summary)
}

/// The true state of one physics step, passed from physics to the sensor stage.
struct Frame {
    step: u64,
    map_from_base: Isometry3<f64>,
    /// On odometry steps: mean (left, right) encoder angles, each wheel's angle and rate.
    wheels: Option<((f64, f64), Vec<f64>, Vec<f64>)>,
}

/// Readings, odometry and log records from the true states.
struct SensorStage<'a> {
    robot: &'a Robot,
    field: &'a TiledField,
    distortions: &'a [Distortion],
    noise: Noise,
    noise_ut: f64,
    odom_every: u32,
    odometry: WheelOdometry,
    map_from_odom: Isometry3<f64>,
    wheel_joints: Vec<String>,
}

struct SensorOutcome {
    messages: u64,
    odom_in_map: Isometry3<f64>,
    last_map_from_base: Isometry3<f64>,
}

impl SensorStage<'_> {
    fn run(
        mut self,
        rx: std::sync::mpsc::Receiver<Frame>,
        log: &mut LogWriter,
        rng: &mut impl rand::Rng,
    ) -> Result<SensorOutcome> {
        let mut messages = 0;
        let mut last = Isometry3::identity();
        let topics: Vec<(String, String)> = self
            .robot
            .sensors
            .iter()
            .map(|s| (msgs::mag_topic(s.index), msgs::truth_mag_topic(s.index)))
            .collect();
        // Frames arrive in batches; the batch's fields are computed in parallel (the
        // physics thread leaves a core partly idle), then written in step order with
        // the noise drawn sequentially, so the bytes do not depend on the threads.
        let mut batch: Vec<Frame> = Vec::with_capacity(BATCH);
        let mut fields: Vec<[f64; 3]> = Vec::new();
        let mut frames = rx.into_iter().peekable();
        while frames.peek().is_some() {
            batch.clear();
            batch.extend(frames.by_ref().take(BATCH));
            let points: Vec<[f64; 3]> = batch
                .iter()
                .flat_map(|f| {
                    self.robot
                        .sensors
                        .iter()
                        .map(move |s| (f.map_from_base * s.base_from_sensor).translation.vector)
                })
                .map(|p| [p.x, p.y, p.z])
                .collect();
            {
                use rayon::prelude::*;
                fields.clear();
                points
                    .par_iter()
                    .with_min_len(8)
                    .map(|&p| self.field.field(p))
                    .collect_into_vec(&mut fields);
            }
            for (k, frame) in batch.drain(..).enumerate() {
                let t_ns = frame.step * STEP_NS;
                let stamp = msgs::Time::from_nanos(t_ns);
                let map_from_base = frame.map_from_base;
                let n = self.robot.sensors.len();
                for (j, ((sensor, distortion), (raw_topic, truth_topic))) in self
                    .robot
                    .sensors
                    .iter()
                    .zip(self.distortions)
                    .zip(&topics)
                    .enumerate()
                {
                    let map_from_sensor = map_from_base * sensor.base_from_sensor;
                    let b_map = fields[k * n + j];
                    let b_sensor_ut =
                        map_from_sensor.rotation.inverse() * Vector3::from(b_map) * 1e6;
                    let raw_ut = distortion.distort(&b_sensor_ut) + self.noise.sample(rng);
                    let header = msgs::Header {
                        stamp,
                        frame_id: sensor.frame_id.clone(),
                    };
                    log.write(
                        raw_topic,
                        t_ns,
                        &magnetic_field(header.clone(), raw_ut, self.noise_ut),
                    )?;
                    log.write(truth_topic, t_ns, &magnetic_field(header, b_sensor_ut, 0.0))?;
                }
                log.write(
                    topics::GROUND_TRUTH_POSE,
                    t_ns,
                    &msgs::PoseStamped {
                        header: msgs::Header {
                            stamp,
                            frame_id: "map".into(),
                        },
                        pose: pose_msg(&map_from_base),
                    },
                )?;
                messages += 2 * n as u64 + 1;
                if let Some(((left, right), angles, rates)) = frame.wheels {
                    self.odometry
                        .update(left, right, STEP_S * f64::from(self.odom_every));
                    write_odometry(
                        log,
                        &self.wheel_joints,
                        angles,
                        rates,
                        &self.odometry,
                        stamp,
                        t_ns,
                    )?;
                    messages += 2;
                }
                last = map_from_base;
            }
        }
        let odom_in_map = self.map_from_odom
            * Isometry3::from_parts(
                nalgebra::Translation3::new(self.odometry.x, self.odometry.y, 0.0),
                nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, self.odometry.yaw),
            );
        Ok(SensorOutcome {
            messages,
            odom_in_map,
            last_map_from_base: last,
        })
    }
}

fn magnetic_field(header: msgs::Header, b_ut: Vector3<f64>, sigma_ut: f64) -> msgs::MagneticField {
    let var = (sigma_ut * 1e-6).powi(2);
    msgs::MagneticField {
        header,
        magnetic_field: msgs::Vector3 {
            x: b_ut.x * 1e-6,
            y: b_ut.y * 1e-6,
            z: b_ut.z * 1e-6,
        },
        magnetic_field_covariance: msgs::FixedF64([var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]),
    }
}

pub fn pose_msg(iso: &Isometry3<f64>) -> msgs::Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.into_inner().coords; // (i, j, k, w)
    msgs::Pose {
        position: msgs::Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: msgs::Quaternion {
            x: q[0],
            y: q[1],
            z: q[2],
            w: q[3],
        },
    }
}

/// The yaw-only part of a pose at floor level: the `odom` frame's origin.
fn planar(iso: Isometry3<f64>) -> Isometry3<f64> {
    let (_, _, yaw) = iso.rotation.euler_angles();
    let t = iso.translation.vector;
    Isometry3::from_parts(
        nalgebra::Translation3::new(t.x, t.y, 0.0),
        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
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

fn write_odometry(
    log: &mut LogWriter,
    joints: &[String],
    angles: Vec<f64>,
    rates: Vec<f64>,
    odo: &WheelOdometry,
    stamp: msgs::Time,
    t_ns: u64,
) -> Result<()> {
    log.write(
        topics::JOINT_STATES,
        t_ns,
        &msgs::JointState {
            header: msgs::Header {
                stamp,
                frame_id: String::new(),
            },
            name: joints.to_vec(),
            position: angles,
            velocity: rates,
            effort: Vec::new(),
        },
    )?;
    let pose = Isometry3::from_parts(
        nalgebra::Translation3::new(odo.x, odo.y, 0.0),
        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, odo.yaw),
    );
    // Covariances: the integrated pose's is unknown and growing; publish the per-step
    // twist noise a user would configure for a skid steer (documented, not used here).
    let mut twist_cov = [0.0; 36];
    twist_cov[0] = 0.05f64.powi(2);
    twist_cov[35] = 0.1f64.powi(2);
    log.write(
        topics::ODOM,
        t_ns,
        &msgs::Odometry {
            header: msgs::Header {
                stamp,
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: msgs::PoseWithCovariance {
                pose: pose_msg(&pose),
                covariance: msgs::FixedF64([0.0; 36]),
            },
            twist: msgs::TwistWithCovariance {
                twist: msgs::Twist {
                    linear: msgs::Vector3 {
                        x: odo.v,
                        y: 0.0,
                        z: 0.0,
                    },
                    angular: msgs::Vector3 {
                        x: 0.0,
                        y: 0.0,
                        z: odo.omega,
                    },
                },
                covariance: msgs::FixedF64(twist_cov),
            },
        },
    )?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn write_header(
    log: &mut LogWriter,
    world: &World,
    world_text: &str,
    robot: &Robot,
    config: &RunConfig,
    route: &crate::world::Route,
    distortions: &[Distortion],
    dipoles: usize,
) -> Result<()> {
    let mut settings = BTreeMap::new();
    let mut set = |k: &str, v: String| {
        settings.insert(k.to_string(), v);
    };
    set("version", env!("CARGO_PKG_VERSION").into());
    set("world", world.name.clone());
    set("robot", robot.name.clone());
    set("route", route.name.clone());
    set("route_kind", format!("{:?}", route.kind).to_lowercase());
    set("seed", config.seed.to_string());
    set(
        "duration_s",
        config
            .duration_s
            .map(|d| d.to_string())
            .unwrap_or_else(|| "route".into()),
    );
    set("distortion", config.distortion.to_string());
    set("noise_ut", config.noise_ut.to_string());
    set("mag_rate_hz", "100".into());
    set("odom_rate_hz", format!("{}", 100 / config.odom_every));
    set("ground_truth_rate_hz", "100".into());
    set("sensors", robot.sensors.len().to_string());
    set("dipoles", dipoles.to_string());
    set("magnetics_seed", world.magnetics.seed.to_string());
    set("wheel_radius_m", robot.wheel_radius_m.to_string());
    set(
        "odometry_effective_track_m",
        (robot.track_m * config.track_scale).to_string(),
    );
    set("units", "SI: tesla, metres, radians, seconds".into());
    log.metadata(topics::METADATA_NAME, settings)?;
    log.attach("world.toml", "application/toml", world_text.as_bytes())?;
    log.attach("robot.urdf", "application/xml", robot.urdf_text.as_bytes())?;

    let stamp = msgs::Time::from_nanos(0);
    let transforms = robot
        .sensors
        .iter()
        .map(|s| {
            let pose = pose_msg(&s.base_from_sensor);
            msgs::TransformStamped {
                header: msgs::Header {
                    stamp,
                    frame_id: "base_link".into(),
                },
                child_frame_id: s.frame_id.clone(),
                transform: msgs::Transform {
                    translation: pose.position,
                    rotation: pose.orientation,
                },
            }
        })
        .collect();
    log.write(topics::TF_STATIC, 0, &msgs::TfMessage { transforms })?;
    for (s, d) in robot.sensors.iter().zip(distortions) {
        log.write(
            topics::TRUTH_CALIBRATION,
            0,
            &msgs::MagnetometerCalibration {
                frame_id: s.frame_id.clone(),
                c: msgs::FixedF64(std::array::from_fn(|k| d.c[(k / 3, k % 3)])),
                b: msgs::FixedF64([d.b_ut.x * 1e-6, d.b_ut.y * 1e-6, d.b_ut.z * 1e-6]),
            },
        )?;
    }
    Ok(())
}
