//! The sensor stage of a run: the true state of each physics step in, readings,
//! wheel odometry and their log records out, in step order.
//!
//! Per frame: for each magnetometer `B_raw = C⁻¹ (R_map_from_sensorᵀ · M(p_sensor) − b) + n`
//! → `/mag/<i>`, `/truth/mag/<i>`, then `/ground_truth/pose`, all with the frame's
//! stamp; on odometry frames also `/joint_states` and `/odom`.

use nalgebra::{Isometry3, Vector3};

use magsim_msgs as msgs;
use msgs::topics;

use super::RunConfig;
use crate::error::Result;
use crate::field::TiledField;
use crate::robot::Robot;
use crate::sensor_model::Readout;
use crate::sensors::{Calibration, Noise, WheelOdometry};
use magsim_msgs::LogWriter;

/// Frames per batch of the sensor stage.
const BATCH_FRAMES: usize = 32;
/// Batches whose fields may be computed ahead of the writer.
const BATCH_QUEUE: usize = 4;
/// Fewest sensor positions one rayon task evaluates the field at.
const FIELD_MIN_POINTS_PER_TASK: usize = 8;
/// The twist noise published with `/odom`, as a user would configure it for a skid
/// steer: σ of the forward speed (m/s) and of the yaw rate (rad/s). Documented for
/// the log's readers; nothing here uses it.
const ODOM_SIGMA_V_MPS: f64 = 0.05;
const ODOM_SIGMA_YAW_RATE_RADPS: f64 = 0.1;

/// The true state of one physics step, passed from physics to the sensor stage.
pub(super) struct Frame {
    pub(super) step: u64,
    pub(super) map_from_base: Isometry3<f64>,
    /// Present on odometry steps.
    pub(super) wheels: Option<Encoders>,
    /// Each wheel motor's torque, N·m (for the robot's own field).
    /// Empty unless the run has a robot field.
    pub(super) motor_torques_nm: Vec<f64>,
}

/// A batch's fields at the sensors, frame-major ([`FieldSampler::fields_at_sensors`]).
#[derive(Default)]
struct Fields {
    building_t: Vec<[f64; 3]>,
    /// Empty for a world without movers, mains or changes.
    disturbance_t: Vec<[f64; 3]>,
}

/// One frame's part of [`Fields`], a value per sensor.
struct FrameFields<'f> {
    building_t: &'f [[f64; 3]],
    disturbance_t: Option<&'f [[f64; 3]]>,
}

/// The wheels' encoders at one step.
pub(super) struct Encoders {
    /// Mean encoder angle of the (left, right) side, rad.
    pub(super) side_angles_rad: (f64, f64),
    /// Each wheel's angle (rad) and rate (rad/s), in the URDF's wheel order.
    pub(super) angles_rad: Vec<f64>,
    pub(super) rates_radps: Vec<f64>,
}

/// Readings, odometry and log records from the true states: the fields at the
/// sensors (sums over many sources, computed in parallel) and the frames' records
/// (written in step order, with the noise drawn sequentially).
pub(super) struct SensorStage<'a> {
    sampler: FieldSampler<'a>,
    writer: FrameWriter<'a>,
}

/// The fields at the sensors of a batch of frames (read-only, shared with rayon's
/// threads).
struct FieldSampler<'a> {
    robot: &'a Robot,
    field: &'a TiledField,
    /// Movers, mains and changes, when the world has any ([`crate::disturbance`]).
    disturbances: Option<crate::disturbance::Sources<'a>>,
    /// The physics step, s (each frame's time is its step times this).
    step_s: f64,
}

/// The records of each frame, given its fields.
struct FrameWriter<'a> {
    robot: &'a Robot,
    distortions: &'a [Calibration],
    /// The ideal readout's noise and covariance (used without a sensor model).
    noise: Noise,
    noise_variance_t2: [f64; 3],
    odom_every: u32,
    /// The physics step, s and ns (each frame's stamp is its step times this).
    step_s: f64,
    step_ns: u64,
    odometry: WheelOdometry,
    map_from_odom: Isometry3<f64>,
    wheel_joints: Vec<String>,
    /// The sensor model's readout; `None` is `ideal`.
    readout: Option<Readout>,
    /// Steps between the `/truth/calibration` messages of a drifting readout.
    calibration_every_steps: Option<u64>,
    robot_field: Option<crate::robot_field::RobotField>,
    /// Each sensor's topics, built once.
    topics: Vec<SensorTopics>,
}

/// One sensor's topic names; the truth topics of the robot field and the
/// disturbances only when the run has them.
struct SensorTopics {
    raw: String,
    truth: String,
    robot_field: Option<String>,
    disturbance: Option<String>,
}

/// What the sensor stage reports back for the run's summary.
pub(super) struct SensorOutcome {
    pub(super) messages: u64,
    pub(super) odom_in_map: Isometry3<f64>,
    pub(super) last_map_from_base: Isometry3<f64>,
}

impl<'a> SensorStage<'a> {
    /// `map_from_base` is the robot's pose at the first frame: the `odom` frame
    /// starts there.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        world: &'a crate::world::World,
        robot: &'a Robot,
        field: &'a TiledField,
        distortions: &'a [Calibration],
        noise: Noise,
        changes: &'a [crate::changes::Effect],
        config: &RunConfig,
        step_s: f64,
        map_from_base: Isometry3<f64>,
    ) -> Self {
        let readout = config
            .sensor_model
            .clone()
            .map(|m| Readout::new(m, robot.sensors.len(), config.seed, step_s));
        let disturbances = crate::disturbance::Sources::new(world, changes);
        let topics = robot
            .sensors
            .iter()
            .map(|s| SensorTopics {
                raw: msgs::mag_topic(s.index),
                truth: msgs::truth_mag_topic(s.index),
                robot_field: config
                    .robot_field
                    .as_ref()
                    .map(|_| crate::robot_field::truth_topic(s.index)),
                disturbance: disturbances
                    .as_ref()
                    .map(|_| crate::disturbance::truth_topic(s.index)),
            })
            .collect();
        let writer = FrameWriter {
            robot,
            distortions,
            noise,
            noise_variance_t2: [(config.noise_ut * 1e-6).powi(2); 3],
            odom_every: config.odom_every,
            step_s,
            step_ns: (step_s * 1e9).round() as u64,
            odometry: WheelOdometry::new(robot.wheel_radius_m, robot.track_m * config.track_scale),
            map_from_odom: planar(map_from_base),
            wheel_joints: robot.wheels.iter().map(|w| w.joint.clone()).collect(),
            calibration_every_steps: readout
                .as_ref()
                .filter(|r| r.drifts())
                .map(|_| ((1.0 / step_s).round() as u64).max(1)),
            readout,
            robot_field: config.robot_field.clone(),
            topics,
        };
        Self {
            sampler: FieldSampler {
                robot,
                field,
                disturbances,
                step_s,
            },
            writer,
        }
    }

    pub(super) fn run(
        self,
        rx: std::sync::mpsc::Receiver<Frame>,
        log: &mut LogWriter,
        rng: &mut impl rand::Rng,
    ) -> Result<SensorOutcome> {
        let Self {
            sampler,
            mut writer,
        } = self;
        let mut messages = 0;
        let mut last = Isometry3::identity();
        let n = sampler.robot.sensors.len();
        // Three stages, with physics: frames arrive in batches, a thread computes
        // each batch's fields (in parallel: sums over many sources), and this one
        // writes the batches in step order with the noise drawn sequentially, so the
        // bytes do not depend on the threads.
        let (tx, batches) = std::sync::mpsc::sync_channel::<(Vec<Frame>, Fields)>(BATCH_QUEUE);
        std::thread::scope(|scope| -> Result<()> {
            let sampler = &sampler;
            scope.spawn(move || {
                let mut frames = rx.into_iter().peekable();
                while frames.peek().is_some() {
                    let batch: Vec<Frame> = frames.by_ref().take(BATCH_FRAMES).collect();
                    let mut fields = Fields::default();
                    sampler.fields_at_sensors(&batch, &mut fields);
                    // A writer that failed has stopped listening: stop too.
                    if tx.send((batch, fields)).is_err() {
                        break;
                    }
                }
            });
            for (batch, fields) in batches {
                for (k, frame) in batch.into_iter().enumerate() {
                    last = frame.map_from_base;
                    let at_sensors = FrameFields {
                        building_t: &fields.building_t[k * n..(k + 1) * n],
                        disturbance_t: fields.disturbance_t.get(k * n..(k + 1) * n),
                    };
                    messages += writer.write_frame(sampler, frame, at_sensors, log, rng)?;
                }
            }
            Ok(())
        })?;
        Ok(SensorOutcome {
            messages,
            odom_in_map: writer.map_from_odom * odom_from_base(&writer.odometry),
            last_map_from_base: last,
        })
    }
}

impl FieldSampler<'_> {
    /// The building's field and the disturbances' (T, map frame) at every sensor of
    /// every frame, frame-major. Both are sums over many sources (a small change
    /// since the survey is summed dipole by dipole), so both are spread over
    /// rayon's threads here rather than summed in the sequential stage; the bytes
    /// do not depend on which thread computes a value.
    fn fields_at_sensors(&self, batch: &[Frame], fields: &mut Fields) {
        use rayon::prelude::*;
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
        points
            .par_iter()
            .with_min_len(FIELD_MIN_POINTS_PER_TASK)
            .map(|&p| self.field.field(p))
            .collect_into_vec(&mut fields.building_t);
        fields.disturbance_t.clear();
        if let Some(sources) = &self.disturbances {
            let n = self.robot.sensors.len();
            let instants: Vec<_> = batch
                .iter()
                .map(|f| sources.at(f.step as f64 * self.step_s))
                .collect();
            points
                .par_iter()
                .enumerate()
                .with_min_len(FIELD_MIN_POINTS_PER_TASK)
                .map(|(i, &p)| instants[i / n].field_t(p))
                .collect_into_vec(&mut fields.disturbance_t);
        }
    }
}

impl FrameWriter<'_> {
    /// One frame's records, given the field at each of its sensors; returns how
    /// many were written.
    fn write_frame(
        &mut self,
        sampler: &FieldSampler,
        frame: Frame,
        at_sensors: FrameFields,
        log: &mut LogWriter,
        rng: &mut impl rand::Rng,
    ) -> Result<u64> {
        let t_ns = frame.step * self.step_ns;
        let stamp = msgs::Time::from_nanos(t_ns);
        let map_from_base = frame.map_from_base;
        let t_s = frame.step as f64 * self.step_s;
        let mut messages = 0;
        if let Some(readout) = &mut self.readout {
            readout.begin_step(t_s);
            if let Some(every) = self.calibration_every_steps {
                if frame.step != 0 && frame.step % every == 0 {
                    messages +=
                        write_calibration(readout, self.robot, self.distortions, t_s, t_ns, log)?;
                }
            }
        }
        // The sources that move, placed once per step.
        let robot_dipoles = self
            .robot_field
            .as_ref()
            .map(|field| field.dipoles_in_base(&frame.motor_torques_nm));
        let disturbances = sampler.disturbances.as_ref().map(|d| d.at(t_s));
        for (i, ((sensor, distortion), (topics, b_map))) in self
            .robot
            .sensors
            .iter()
            .zip(self.distortions)
            .zip(self.topics.iter().zip(at_sensors.building_t))
            .enumerate()
        {
            let map_from_sensor = map_from_base * sensor.base_from_sensor;
            let b_sensor_ut = map_from_sensor.rotation.inverse() * Vector3::from(*b_map) * 1e6;
            // The sensor reads the building's field and the robot's own.
            let b_robot_ut = robot_dipoles.as_ref().map(|dipoles| {
                sensor.base_from_sensor.rotation.inverse()
                    * crate::robot_field::field_of(
                        dipoles,
                        sensor.base_from_sensor.translation.vector,
                    )
                    * 1e6
            });
            let b_disturbance_ut = at_sensors
                .disturbance_t
                .map(|b| map_from_sensor.rotation.inverse() * Vector3::from(b[i]) * 1e6);
            let b_read_ut = b_sensor_ut
                + b_robot_ut.unwrap_or_else(Vector3::zeros)
                + b_disturbance_ut.unwrap_or_else(Vector3::zeros);
            let (raw_ut, variance_t2) = match &mut self.readout {
                None => (
                    distortion.distort(&b_read_ut) + self.noise.sample(rng),
                    self.noise_variance_t2,
                ),
                // Between a slower sensor's samples nothing is published.
                Some(readout) => {
                    let fast =
                        lagged_mains(readout, disturbances.as_ref(), &map_from_sensor, distortion);
                    let read = match fast {
                        // The mains' part, taken at each axis's instant, out of what is
                        // interpolated.
                        Some((now_ut, lagged_raw_ut)) => readout.read_lagged(
                            i,
                            t_s,
                            distortion.distort(&(b_read_ut - now_ut)),
                            Some(lagged_raw_ut),
                        ),
                        None => readout.read(i, t_s, distortion.distort(&b_read_ut)),
                    };
                    match read {
                        Some(raw) => (raw, readout.model().variance_t2()),
                        None => continue,
                    }
                }
            };
            let header = msgs::Header {
                stamp,
                frame_id: sensor.frame_id.clone(),
            };
            log.write(
                &topics.raw,
                t_ns,
                &magnetic_field(header.clone(), raw_ut, variance_t2),
            )?;
            log.write(
                &topics.truth,
                t_ns,
                &magnetic_field(header.clone(), b_sensor_ut, [0.0; 3]),
            )?;
            messages += 2;
            for (topic, b_ut) in [
                (&topics.robot_field, b_robot_ut),
                (&topics.disturbance, b_disturbance_ut),
            ] {
                if let (Some(topic), Some(b_ut)) = (topic, b_ut) {
                    log.write(topic, t_ns, &magnetic_field(header.clone(), b_ut, [0.0; 3]))?;
                    messages += 1;
                }
            }
        }
        log.write(
            topics::GROUND_TRUTH_POSE,
            t_ns,
            &msgs::PoseStamped {
                header: msgs::Header {
                    stamp,
                    frame_id: "map".into(),
                },
                pose: msgs::Pose::from_isometry(&map_from_base),
            },
        )?;
        messages += 1;
        if let Some(wheels) = frame.wheels {
            let (left, right) = wheels.side_angles_rad;
            self.odometry
                .update(left, right, self.step_s * f64::from(self.odom_every));
            write_odometry(log, &self.wheel_joints, wheels, &self.odometry, stamp, t_ns)?;
            messages += 2;
        }
        Ok(messages)
    }
}

/// `/truth/calibration` while the sensors' offsets drift (at 1 Hz): each sensor's
/// θ at this instant (`sensor_model` module docs). Returns the messages written.
fn write_calibration(
    readout: &Readout,
    robot: &Robot,
    distortions: &[Calibration],
    t_s: f64,
    t_ns: u64,
    log: &mut LogWriter,
) -> Result<u64> {
    for (i, (sensor, distortion)) in robot.sensors.iter().zip(distortions).enumerate() {
        let theta = readout.calibration_at(i, t_s, distortion);
        log.write(
            topics::TRUTH_CALIBRATION,
            t_ns,
            &theta.to_msg(&sensor.frame_id),
        )?;
    }
    Ok(robot.sensors.len() as u64)
}

/// A `MagneticField` message with a diagonal covariance of these variances, T².
fn magnetic_field(header: msgs::Header, b_ut: Vector3<f64>, var: [f64; 3]) -> msgs::MagneticField {
    msgs::MagneticField {
        header,
        magnetic_field: msgs::Vector3 {
            x: b_ut.x * 1e-6,
            y: b_ut.y * 1e-6,
            z: b_ut.z * 1e-6,
        },
        magnetic_field_covariance: msgs::FixedF64([
            var[0], 0.0, 0.0, 0.0, var[1], 0.0, 0.0, 0.0, var[2],
        ]),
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

/// The integrated odometry pose, in the `odom` frame.
fn odom_from_base(odo: &WheelOdometry) -> Isometry3<f64> {
    Isometry3::from_parts(
        nalgebra::Translation3::new(odo.x, odo.y, 0.0),
        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, odo.yaw),
    )
}

fn write_odometry(
    log: &mut LogWriter,
    joints: &[String],
    wheels: Encoders,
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
            position: wheels.angles_rad,
            velocity: wheels.rates_radps,
            effort: Vec::new(),
        },
    )?;
    // Covariances: the integrated pose's is unknown and growing (left zero); the
    // twist's is the configured noise above.
    let mut twist_cov = [0.0; 36];
    twist_cov[0] = ODOM_SIGMA_V_MPS.powi(2);
    twist_cov[35] = ODOM_SIGMA_YAW_RATE_RADPS.powi(2);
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
                pose: msgs::Pose::from_isometry(&odom_from_base(odo)),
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

/// For a readout that converts its axes one after another in a world with a mains
/// field: the mains field at the sensor now (µT, sensor frame) and, per axis k, the
/// raw reading's mains part at axis k's own instant, stamp − τ_k. The readout
/// interpolates the rest of the field between physics steps, which is exact enough
/// for fields that change over centimetres of travel but not for a 50 Hz wave,
/// which changes sign within a 10 ms step (at 100 Hz steps a 50 Hz sine
/// interpolated between steps is zero at every lag). `None` otherwise.
fn lagged_mains(
    readout: &Readout,
    disturbances: Option<&crate::disturbance::Instant<'_>>,
    map_from_sensor: &Isometry3<f64>,
    distortion: &Calibration,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let model = readout.model();
    let now = disturbances?;
    if !model.sequential_axes {
        return None;
    }
    let p = map_from_sensor.translation.vector;
    let in_sensor_ut = |lag_s: f64| {
        now.mains_t([p.x, p.y, p.z], lag_s)
            .map(|b| map_from_sensor.rotation.inverse() * Vector3::from(b) * 1e6)
    };
    let now_ut = in_sensor_ut(0.0)?;
    // The distortion is affine: its linear part C⁻¹ maps a field change to a raw one.
    let c_inv = distortion.c.try_inverse()?;
    let lagged = Vector3::from_fn(|k, _| {
        let lag = model.axis_lag_s(k);
        (c_inv * in_sensor_ut(lag).unwrap_or(now_ut))[k]
    });
    Some((now_ut, lagged))
}
