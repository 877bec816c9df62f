//! One run: drive a route in physics, sample the sensors, write the log.
//!
//! Per physics step ([`PhysicsConfig::dt`], 100 Hz): follower → wheel motors →
//! rapier step → true pose → the sensor stage (`run/sensor_stage.rs`): for each
//! magnetometer `B_raw = C⁻¹ (R_map_from_sensorᵀ · M(p_sensor) − b) + n`
//! → `/mag/<i>`, `/truth/mag/<i>`, `/ground_truth/pose`, all with one stamp.
//! Every `odom_every` steps (50 Hz): encoders → `/joint_states`, wheel odometry →
//! `/odom`. `/tf_static` and `/truth/calibration` open the log; the world file and
//! the URDF travel as attachments, the settings as the `magsim` metadata record
//! (`run/header.rs`).

use std::path::Path;

use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::drive::{Follower, FollowerConfig};
use crate::error::{Error, Result};
use crate::physics::{Physics, PhysicsConfig};
use crate::robot::Robot;
use crate::sensors::{DistortionSpec, Noise};
use crate::world::{Route, World};
use magsim_msgs::LogWriter;

mod header;
mod physics_stage;
mod sensor_stage;

use header::Header;
use physics_stage::PhysicsStage;
use sensor_stage::{Frame, SensorOutcome, SensorStage};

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
    /// Odometry and joint states are published every this many physics steps (100 Hz).
    pub odom_every: u32,
    /// Skid-steer effective track as a multiple of the geometric track, for the
    /// drive's mixing and the odometry. Default [`SKID_TRACK_SCALE`].
    pub track_scale: f64,
    /// The magnetometers' readout ([`crate::sensor_model`]); `None` is `ideal`:
    /// Gaussian noise of `noise_ut` and no quantisation, today's bytes.
    pub sensor_model: Option<crate::sensor_model::SensorModel>,
    /// The robot's own field ([`crate::robot_field`]); `None`: the one the robot's
    /// URDF declares (`<magsim>` elements), and without those a non-magnetic robot.
    pub robot_field: Option<crate::robot_field::RobotField>,
}

/// A skid steer's effective track over its geometric track, as a user calibrates
/// it: the ratio of the yaw the encoders imply with the geometric track to the true
/// yaw. rapier's contact model gives 2.19 turning in place and 2.22 in moving turns
/// for the Scout Mini at wheel friction 0.8 (docs/architecture.md's physics notes: "about twice"); the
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
            sensor_model: None,
            robot_field: None,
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
    /// Steps in which the robot penetrated a mover's body (a forklift's route that
    /// crosses the robot's at the wrong time).
    #[serde(default)]
    pub mover_contact_steps: u64,
    /// Largest distance of the robot from the floor plane's expected height, m.
    pub max_height_error_m: f64,
    pub route_finished: bool,
    /// Odometry position error at the end, m, and per 100 m driven.
    pub odom_final_error_m: f64,
    pub odom_error_per_100m: f64,
    pub odom_final_yaw_error_rad: f64,
}

/// Simulated time the robot settles onto its wheels before the log starts, s.
const SETTLE_S: f64 = 0.5;
/// A run without a duration drives the route once: it is expected to take this
/// many laps' time plus a margin (for the progress bar and the tile prefetch)...
const EXPECTED_LAPS: f64 = 1.3;
const EXPECTED_MARGIN_S: f64 = 10.0;
/// ...and is stopped after this many laps' time plus a margin, so that a route that
/// cannot be finished (robot stuck) does not run forever.
const LIMIT_LAPS: f64 = 3.0;
const LIMIT_MARGIN_S: f64 = 60.0;
/// Slack when comparing the simulated time, a sum of steps, with a duration, s.
const DURATION_SLACK_S: f64 = 1e-9;
/// The most a run may simulate, s (24 h): about 7 GB of log, and 4–7 minutes of
/// generation at the generator's 200–400× real time. A longer run, whether asked
/// for or implied by a route too slow to finish, is refused before any work.
pub const MAX_RUN_S: f64 = 86_400.0;
/// Frames the physics thread may run ahead of the sensor stage.
const FRAME_QUEUE: usize = 512;
/// The tile prefetch samples the route every this many metres, for at most this
/// many laps, with the robot's sensors placed at this many headings between the
/// path's direction at a sample and at the next (a turn in place sweeps them).
const PREFETCH_STEP_M: f64 = 0.5;
const PREFETCH_HEADINGS: usize = 4;
const PREFETCH_MAX_LAPS: f64 = 3.0;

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
    // The robot's own field: the settings', else its URDF's `<magsim>` sources.
    let config = &RunConfig {
        robot_field: config
            .robot_field
            .clone()
            .or_else(|| robot.magnetic_sources.clone()),
        ..config.clone()
    };
    // Check the settings; resolve the route, the noise and (the seed's first draws)
    // the distortions.
    let route = resolve_route(world, config)?;
    // (A sensor model brings its own noise, from its own RNG stream; this one is
    // the ideal readout's.)
    let noise = Noise::new(config.noise_ut)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let distortions = config.distortion.resolve(robot.sensors.len(), &mut rng)?;

    // How long the run lasts: refused up front if it could not finish.
    let follower = Follower::new(
        route,
        FollowerConfig::default(),
        config.duration_s.is_some(),
    );
    let physics_config = PhysicsConfig::default();
    let schedule = Schedule::new(config, physics_config.dt, &follower, route)?;

    // The building's field; the robot in physics at the route's start, settled.
    let dipoles = crate::steel::world_dipoles(world);
    let field = crate::steel::world_field(world, &dipoles);
    let changes = crate::changes::effects(world);
    let mut physics = Physics::new(world, robot, follower.start_pose(), physics_config)?;
    for _ in 0..schedule.steps_in(SETTLE_S) {
        physics.step();
    }

    // The log opens with the header.
    let mut log = LogWriter::create(out)?;
    Header {
        world,
        world_text,
        robot,
        config,
        route,
        distortions: &distortions,
        dipoles: dipoles.len(),
        step_rate_hz: schedule.steps_per_s() as u32,
    }
    .write(&mut log)?;

    // Stages on their own threads: physics produces the true state of every step,
    // the sensor stage turns it into readings and log records, in step order (its
    // fields computed on one thread, its records written on another); another
    // builds the field's tiles ahead of the robot.
    let sensor_stage = SensorStage::new(
        world,
        robot,
        &field,
        &distortions,
        noise,
        &changes,
        config,
        schedule.dt_s,
        physics.map_from_base(),
    );
    let route_points = prefetch_points(&follower, robot, &schedule, route.speed_mps);
    let physics_stage = PhysicsStage {
        physics,
        follower,
        robot,
        effective_track_m: robot.track_m * config.track_scale,
        schedule,
        needs_motor_torques: config.robot_field.is_some(),
        changes: &changes,
    };
    let mut summary = RunSummary {
        route: route.name.clone(),
        dipoles: dipoles.len(),
        ..Default::default()
    };
    let (tx, rx) = std::sync::mpsc::sync_channel::<Frame>(FRAME_QUEUE);
    let outcome = std::thread::scope(|scope| {
        let field_ref = &field;
        scope.spawn(move || field_ref.prefetch(&route_points));
        let worker =
            scope.spawn(move || sensor_stage.run(rx, &mut log, &mut rng).map(|o| (o, log)));
        physics_stage.run(tx, &mut summary, progress);
        worker
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    });
    let (outcome, log) = outcome?;

    // The summary: what the sensor stage wrote and how far the odometry drifted.
    summary.messages = outcome.messages;
    record_odometry_error(&mut summary, &outcome);
    progress(summary.duration_s, summary.duration_s);
    log.finish()?;
    Ok(summary)
}

/// The route `config` names (or the world's default), once the settings are checked.
fn resolve_route<'w>(world: &'w World, config: &RunConfig) -> Result<&'w Route> {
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
    match &config.route {
        Some(name) => world.route(name),
        None => world.default_route(),
    }
}

/// The run's clock: one frame (readings and ground truth) per physics step of
/// `dt_s`, and how long the run lasts.
#[derive(Clone, Copy, Debug)]
struct Schedule {
    dt_s: f64,
    /// The requested duration, s; `None` drives the route once.
    duration_s: Option<f64>,
    /// How long the run is expected to last (the progress bar's end), s.
    total_s: f64,
    /// When it is stopped at the latest, s.
    limit_s: f64,
    odom_every: u32,
}

impl Schedule {
    /// The schedule of a run, or an error saying how long it would take when that
    /// is more than [`MAX_RUN_S`].
    fn new(config: &RunConfig, dt_s: f64, follower: &Follower, route: &Route) -> Result<Self> {
        let lap_s = follower.lap_length_m() / route.speed_mps;
        let too_long = |what: String| Error::Invalid {
            what: format!(
                "{what}; a run may simulate at most {MAX_RUN_S} s ({} h)",
                MAX_RUN_S / 3600.0
            ),
        };
        match config.duration_s {
            Some(d) if d > MAX_RUN_S => {
                return Err(too_long(format!("a duration of {d} s is too long")));
            }
            // A lap time that is not a number is refused too.
            None if lap_s.is_nan() || lap_s * LIMIT_LAPS + LIMIT_MARGIN_S > MAX_RUN_S => {
                return Err(too_long(format!(
                    "route '{}' ({:.0} m at {} m/s) takes {lap_s:.3e} s to drive once",
                    route.name,
                    follower.lap_length_m(),
                    route.speed_mps
                )));
            }
            _ => {}
        }
        Ok(Self {
            dt_s,
            duration_s: config.duration_s,
            total_s: config
                .duration_s
                .unwrap_or(lap_s * EXPECTED_LAPS + EXPECTED_MARGIN_S),
            limit_s: config
                .duration_s
                .unwrap_or(lap_s * LIMIT_LAPS + LIMIT_MARGIN_S),
            odom_every: config.odom_every,
        })
    }

    /// Simulated time at a step, s.
    fn time_s(&self, step: u64) -> f64 {
        step as f64 * self.dt_s
    }

    /// Physics steps in `t_s` seconds.
    fn steps_in(&self, t_s: f64) -> u64 {
        (t_s / self.dt_s).round() as u64
    }

    /// Physics steps per second: the rate of the magnetometers and ground truth.
    fn steps_per_s(&self) -> u64 {
        self.steps_in(1.0)
    }

    /// Whether the step at `t_s` is the last one the requested duration holds.
    fn duration_reached(&self, t_s: f64) -> bool {
        self.duration_s
            .is_some_and(|d| t_s + self.dt_s > d + DURATION_SLACK_S)
    }

    fn odometry_step(&self, step: u64) -> bool {
        step % u64::from(self.odom_every) == 0
    }
}

/// Where the robot's sensors will be along the path, so the far-field tiles can be
/// built ahead of it: the robot on the ideal path, heading along it, its sensors
/// where the URDF puts them. Only the tiles the sensors reach are built: for the
/// first 60 s of the warehouse's aisles, 26 fine and 8 coarse tiles, where an
/// earlier fixed ±0.8 m band built 48 and 10 (the aisles' centre lines run 0.4 m
/// from a tile edge). A tile the real path reaches
/// beyond these (pure pursuit cuts corners) is built when first visited; the field
/// does not depend on who builds a tile or when.
fn prefetch_points(
    follower: &Follower,
    robot: &Robot,
    schedule: &Schedule,
    speed_mps: f64,
) -> Vec<[f64; 3]> {
    let ahead_m = (schedule.total_s.min(schedule.limit_s) * speed_mps)
        .min(follower.lap_length_m() * PREFETCH_MAX_LAPS);
    let heading_at = |s: f64| {
        let (a, b) = (follower.point_at(s), follower.point_at(s + PREFETCH_STEP_M));
        (b[1] - a[1]).atan2(b[0] - a[0])
    };
    (0..=(ahead_m / PREFETCH_STEP_M) as usize)
        .flat_map(|k| {
            let s = k as f64 * PREFETCH_STEP_M;
            let a = follower.point_at(s);
            let (h0, h1) = (heading_at(s), heading_at(s + PREFETCH_STEP_M));
            let turn = crate::drive::wrap(h1 - h0);
            (0..PREFETCH_HEADINGS).flat_map(move |j| {
                let yaw = h0 + turn * j as f64 / PREFETCH_HEADINGS as f64;
                let (sin, cos) = yaw.sin_cos();
                robot.sensors.iter().map(move |sensor| {
                    let o = sensor.base_from_sensor.translation.vector;
                    [
                        a[0] + cos * o.x - sin * o.y,
                        a[1] + sin * o.x + cos * o.y,
                        o.z + robot.wheel_radius_m,
                    ]
                })
            })
        })
        .collect()
}

/// The odometry's error at the end against the truth: position, per 100 m driven,
/// and yaw.
fn record_odometry_error(summary: &mut RunSummary, outcome: &SensorOutcome) {
    let e = outcome.odom_in_map.translation.vector - outcome.last_map_from_base.translation.vector;
    summary.odom_final_error_m = (e.x * e.x + e.y * e.y).sqrt();
    summary.odom_error_per_100m = summary.odom_final_error_m / summary.distance_m.max(1e-9) * 100.0;
    let yaw_truth = outcome.last_map_from_base.rotation.euler_angles().2;
    summary.odom_final_yaw_error_rad =
        crate::drive::wrap(outcome.odom_in_map.rotation.euler_angles().2 - yaw_truth).abs();
}
