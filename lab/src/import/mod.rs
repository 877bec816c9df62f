//! `magsim import csv`: a public dataset's CSV tables as a log in magsim's contract
//! (docs/log-contract.md), so `estimate`, `score` and `map --survey` read it as they
//! read a generated log.
//!
//! ```text
//! R.csv (readings) ─┐   sensors file: mounting, field frame, calibrated
//! P.csv (poses)  ───┼─> /mag/<i>, /tf_static (base_link → mag_<i>),
//! O.csv or poses ───┘   /ground_truth/pose, /odom, /truth/calibration (identity if
//!  ─> synthetic odometry      calibrated), metadata `magsim` with `imported = csv`
//! ```
//!
//! Sensor i of the sensors file becomes `mag_<i>` on `/mag/<i>` (the contract's
//! names; its own `frame_id` is kept in the metadata). Every stamp is the CSV's time
//! (ns), and log time = stamp. A reading given in the map frame is rotated into its
//! sensor with the pose interpolated to its stamp (linear, slerp). Nothing is
//! written under the output's name unless the whole import succeeds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use magsim_msgs as msgs;
use msgs::topics;
use nalgebra::{Isometry3, Vector3};

use crate::error::{Error, Result};

pub mod odometry;
pub mod rows;
pub mod sensors;

pub use odometry::SyntheticOdometry;
pub use sensors::{FieldFrame, SensorSpec, SensorsFile};

/// What to import.
#[derive(Clone, Debug)]
pub struct CsvImport {
    pub readings: PathBuf,
    pub poses: Option<PathBuf>,
    pub odometry: Option<PathBuf>,
    pub synthetic_odometry: Option<SyntheticOdometry>,
    pub sensors: PathBuf,
    pub out: PathBuf,
}

/// What an import wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Imported {
    pub readings: usize,
    pub sensors: usize,
    pub poses: usize,
    pub odometry: usize,
    pub synthetic_odometry: bool,
    /// Readings rotated from the map frame into their sensor.
    pub rotated_from_map: usize,
}

/// One reading placed: its stamp, its sensor, its field in the sensor frame, µT.
struct Placed {
    t_ns: u64,
    sensor: usize,
    b_in_sensor_ut: Vector3<f64>,
}

/// Import the tables of `args` into `args.out` (see the module doc).
pub fn import_csv(args: &CsvImport) -> Result<Imported> {
    msgs::atomic::check_writable(&args.out)?;
    let sensors = SensorsFile::from_file(&args.sensors)?;
    let poses = match &args.poses {
        Some(path) => rows::read_poses(path)?
            .into_iter()
            .map(|r| (r.t_ns, r.row.isometry()))
            .collect(),
        None => Vec::new(),
    };
    let readings = place_readings(args, &sensors, &poses)?;
    let (odometry, synthetic) = match (&args.odometry, &args.synthetic_odometry) {
        (Some(_), Some(_)) => {
            return Err(Error::invalid(
                "give --odometry or --synthetic-odometry, not both",
            ))
        }
        (Some(path), None) => (
            rows::read_poses(path)?
                .into_iter()
                .map(|r| (r.t_ns, r.row.x_m, r.row.y_m, r.row.yaw_rad))
                .collect(),
            false,
        ),
        (None, Some(params)) => {
            if poses.len() < 2 {
                return Err(Error::invalid(
                    "--synthetic-odometry derives odometry from the poses: give --poses with two or more rows",
                ));
            }
            (odometry::synthesize(&poses, params), true)
        }
        (None, None) => {
            return Err(Error::invalid(
                "give --odometry O.csv or --synthetic-odometry SCALE,YAW_RW,SEED: magsim's estimators and survey mapping need /odom",
            ))
        }
    };
    if odometry.len() < 2 {
        return Err(Error::invalid(
            "the odometry needs two or more rows (the estimators integrate between them)",
        ));
    }
    let imported = Imported {
        readings: readings.len(),
        sensors: sensors.sensor.len(),
        poses: poses.len(),
        odometry: odometry.len(),
        synthetic_odometry: synthetic,
        rotated_from_map: readings
            .iter()
            .filter(|r| sensors.sensor[r.sensor].field_frame == FieldFrame::Map)
            .count(),
    };
    let metadata = metadata(args, &sensors, &readings, &odometry);
    let tables = Tables {
        readings: &readings,
        poses: &poses,
        odometry: &odometry,
    };
    write_log(&args.out, &sensors, &tables, metadata)?;
    Ok(imported)
}

/// The readings with their sensor resolved and their field in the sensor frame;
/// a sensor twice at one stamp is an error.
fn place_readings(
    args: &CsvImport,
    sensors: &SensorsFile,
    poses: &[(u64, Isometry3<f64>)],
) -> Result<Vec<Placed>> {
    let path = &args.readings;
    let at = |line: u64, message: String| Error::Input {
        path: path.clone(),
        line: Some(line as usize),
        message,
    };
    let truth = estimator::log::Truth {
        poses: poses.iter().copied().collect(),
        ..Default::default()
    };
    let names: Vec<&str> = sensors.sensor.iter().map(|s| s.frame_id.as_str()).collect();
    let mut placed: Vec<Placed> = Vec::new();
    let mut at_instant: BTreeMap<usize, u64> = BTreeMap::new();
    for r in rows::read_readings(path)? {
        let sensor = sensors.index_of(&r.row.sensor).ok_or_else(|| {
            at(
                r.line,
                format!(
                    "unknown sensor '{}' ({} has {}; or give an index 0–{})",
                    r.row.sensor,
                    args.sensors.display(),
                    names.join(", "),
                    names.len() - 1
                ),
            )
        })?;
        if placed.last().is_some_and(|p| p.t_ns != r.t_ns) {
            at_instant.clear();
        }
        if let Some(first) = at_instant.insert(sensor, r.line) {
            return Err(at(
                r.line,
                format!(
                    "sensor {} has a second reading at t_s {} (first on line {first})",
                    names[sensor], r.row.t_s
                ),
            ));
        }
        let spec = &sensors.sensor[sensor];
        let b = r.row.field_ut();
        let b_in_sensor_ut = match spec.field_frame {
            FieldFrame::Sensor => b,
            FieldFrame::Map => {
                let pose = truth.pose_at(r.t_ns).ok_or_else(|| {
                    at(
                        r.line,
                        format!(
                            "sensor {} has field_frame = \"map\" but t_s {} is outside the poses' time span (the reading cannot be rotated into the sensor)",
                            spec.frame_id, r.row.t_s
                        ),
                    )
                })?;
                let map_from_sensor = pose * spec.base_from_sensor();
                map_from_sensor.rotation.inverse() * b
            }
        };
        placed.push(Placed {
            t_ns: r.t_ns,
            sensor,
            b_in_sensor_ut,
        });
    }
    Ok(placed)
}

/// The `magsim` metadata record of an imported log (docs/log-contract.md).
fn metadata(
    args: &CsvImport,
    sensors: &SensorsFile,
    readings: &[Placed],
    odometry: &[odometry::PlanarPose],
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut set = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    let shown = |p: &Option<PathBuf>| {
        p.as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "none".into())
    };
    set("version", env!("CARGO_PKG_VERSION").into());
    set("imported", "csv".into());
    set("readings_file", args.readings.display().to_string());
    set("poses_file", shown(&args.poses));
    set("sensors_file", args.sensors.display().to_string());
    match &args.synthetic_odometry {
        Some(params) => {
            set("odometry", "synthetic".into());
            set("synthetic_odometry", params.to_string());
        }
        None => {
            set("odometry", "csv".into());
            set("odometry_file", shown(&args.odometry));
        }
    }
    set("sensors", sensors.sensor.len().to_string());
    let join = |f: &dyn Fn(usize, &SensorSpec) -> String| {
        sensors
            .sensor
            .iter()
            .enumerate()
            .map(|(i, s)| format!("{}={}", msgs::mag_frame(i), f(i, s)))
            .collect::<Vec<_>>()
            .join(",")
    };
    set("sensor_frame_ids", join(&|_, s| s.frame_id.clone()));
    set(
        "field_frames",
        join(&|_, s| format!("{:?}", s.field_frame).to_lowercase()),
    );
    set("calibrated", join(&|_, s| s.calibrated.to_string()));
    let rate = |period: Option<u64>| {
        period
            .filter(|&p| p > 0)
            .map(|p| format!("{:.3}", 1e9 / p as f64))
            .unwrap_or_else(|| "unknown".into())
    };
    let stamps: Vec<(u64, usize)> = readings.iter().map(|r| (r.t_ns, r.sensor)).collect();
    set(
        "mag_rate_hz",
        rate(estimator::log::stamps::reading_period_ns(&stamps)),
    );
    let odom_stamps: Vec<(u64, usize)> = odometry.iter().map(|o| (o.0, 0)).collect();
    set(
        "odom_rate_hz",
        rate(estimator::log::stamps::reading_period_ns(&odom_stamps)),
    );
    set("units", "SI: tesla, metres, radians, seconds".into());
    m
}

/// Which message an event of the log is (and its order within one instant: the
/// readings, then the true pose, then odometry, as a generated log has them).
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Event {
    Reading(usize),
    Pose(usize),
    Odometry(usize),
}

/// What the log is written from.
struct Tables<'a> {
    readings: &'a [Placed],
    poses: &'a [(u64, Isometry3<f64>)],
    odometry: &'a [odometry::PlanarPose],
}

fn write_log(
    out: &Path,
    sensors: &SensorsFile,
    tables: &Tables,
    metadata: BTreeMap<String, String>,
) -> Result<()> {
    let Tables {
        readings,
        poses,
        odometry,
    } = *tables;
    let mut log = msgs::LogWriter::create(out)?;
    log.metadata(topics::METADATA_NAME, metadata)?;
    let header = |t_ns: u64, frame: &str| msgs::Header {
        stamp: msgs::Time::from_nanos(t_ns),
        frame_id: frame.into(),
    };
    let transforms = sensors
        .sensor
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let pose = msgs::Pose::from_isometry(&s.base_from_sensor());
            msgs::TransformStamped {
                header: header(0, "base_link"),
                child_frame_id: msgs::mag_frame(i),
                transform: msgs::Transform {
                    translation: pose.position,
                    rotation: pose.orientation,
                },
            }
        })
        .collect();
    log.write(topics::TF_STATIC, 0, &msgs::TfMessage { transforms })?;
    for (i, s) in sensors.sensor.iter().enumerate() {
        if s.calibrated {
            let theta = msgs::Calibration::identity().to_msg(&msgs::mag_frame(i));
            log.write(topics::TRUTH_CALIBRATION, 0, &theta)?;
        }
    }
    let mut events: Vec<(u64, Event)> = readings
        .iter()
        .enumerate()
        .map(|(k, r)| (r.t_ns, Event::Reading(k)))
        .chain(poses.iter().enumerate().map(|(k, p)| (p.0, Event::Pose(k))))
        .chain(
            odometry
                .iter()
                .enumerate()
                .map(|(k, o)| (o.0, Event::Odometry(k))),
        )
        .collect();
    events.sort();
    let mag_topics: Vec<String> = (0..sensors.sensor.len()).map(msgs::mag_topic).collect();
    for (t_ns, event) in events {
        match event {
            Event::Reading(k) => {
                let r = &readings[k];
                let b = r.b_in_sensor_ut * 1e-6;
                let msg = msgs::MagneticField {
                    header: header(t_ns, &msgs::mag_frame(r.sensor)),
                    magnetic_field: msgs::Vector3::from([b.x, b.y, b.z]),
                    // All zeros: "unknown" in ROS (a CSV gives no noise figure).
                    magnetic_field_covariance: msgs::FixedF64::default(),
                };
                log.write(&mag_topics[r.sensor], t_ns, &msg)?;
            }
            Event::Pose(k) => {
                let msg = msgs::PoseStamped {
                    header: header(t_ns, "map"),
                    pose: msgs::Pose::from_isometry(&poses[k].1),
                };
                log.write(topics::GROUND_TRUTH_POSE, t_ns, &msg)?;
            }
            Event::Odometry(k) => {
                let (_, x, y, yaw) = odometry[k];
                let pose = Isometry3::from_parts(
                    nalgebra::Translation3::new(x, y, 0.0),
                    nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                );
                // The twist is not given by the tables: left zero (the readers use
                // the pose only).
                let msg = msgs::Odometry {
                    header: header(t_ns, "odom"),
                    child_frame_id: "base_link".into(),
                    pose: msgs::PoseWithCovariance {
                        pose: msgs::Pose::from_isometry(&pose),
                        covariance: msgs::FixedF64::default(),
                    },
                    twist: msgs::TwistWithCovariance::default(),
                };
                log.write(topics::ODOM, t_ns, &msg)?;
            }
        }
    }
    log.finish()?;
    Ok(())
}
