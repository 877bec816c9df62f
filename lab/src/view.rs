//! `view.mcap`: what Foxglove draws beside the run log (lab/foxglove_layout.md): the
//! map as an occupancy grid of |B|, the true and estimated poses and paths, each
//! method's position error, RoSLAC's diagnostics, tf.

use std::collections::BTreeMap;
use std::path::Path;

use estimator::localizer::Planar;
use estimator::output::{diagnostics, map_header};
use estimator::session::{Method, Outcome};
use magsim_msgs as msgs;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::error::Result;
use crate::observability::Route;

fn header(t_ns: u64, frame: &str) -> msgs::Header {
    msgs::Header {
        stamp: msgs::Time::from_nanos(t_ns),
        frame_id: frame.into(),
    }
}

/// A level pose at height `z`: `Planar::at_height` as a message.
fn planar_pose(x: f64, y: f64, z: f64, yaw: f64) -> msgs::Pose {
    msgs::Pose::from_isometry(&Planar::new(x, y, yaw).at_height(z))
}

/// Messages every this many frames (10 Hz at the readings' 100 Hz): smooth enough
/// to scrub through, a tenth of the run log's size.
const VIEW_EVERY_FRAMES: usize = 10;
/// A path gains a pose every this many frames (2 Hz) and is republished every
/// [`PATH_EVERY_FRAMES`] (1 Hz): a path message carries the whole path so far.
const PATH_POINT_EVERY_FRAMES: usize = 50;
const PATH_EVERY_FRAMES: usize = 100;

/// Write the view of the demo's raw-input estimates; the map picture is the map's
/// layer nearest the route's sensors.
pub fn write_view(
    path: &Path,
    map: &estimator::map::GridMap,
    raw: &BTreeMap<Method, Outcome>,
    truth: &estimator::log::Truth,
    route: &Route,
) -> Result<()> {
    let mut log = msgs::LogWriter::create(path)?;
    log.metadata(
        "magsim_view",
        BTreeMap::from([
            (
                "what".into(),
                "magsim demo: map picture, paths, estimates, errors".into(),
            ),
            ("version".into(), env!("CARGO_PKG_VERSION").into()),
        ]),
    )?;
    let t0 = truth.poses.keys().next().copied().unwrap_or(0);
    write_map_and_mounts(&mut log, (map, route.sensor_height_m()), route, t0)?;
    // Messages in time order: every 10th frame (10 Hz), paths at 1 Hz.
    let mut truth_path = Vec::new();
    let mut paths: BTreeMap<Method, Vec<msgs::PoseStamped>> = BTreeMap::new();
    let z0 = route.z0;
    for (k, (t, g)) in truth.poses.iter().enumerate().step_by(VIEW_EVERY_FRAMES) {
        let (x, y, yaw) = (
            g.translation.vector.x,
            g.translation.vector.y,
            g.rotation.euler_angles().2,
        );
        let truth_pose = msgs::PoseStamped {
            header: header(*t, "map"),
            pose: planar_pose(x, y, z0, yaw),
        };
        log.write(msgs::topics::GROUND_TRUTH_POSE, *t, &truth_pose)?;
        log.write(
            "/tf",
            *t,
            &msgs::TfMessage {
                transforms: vec![msgs::TransformStamped {
                    header: header(*t, "map"),
                    child_frame_id: "base_link".into(),
                    transform: msgs::Transform {
                        translation: truth_pose.pose.position,
                        rotation: truth_pose.pose.orientation,
                    },
                }],
            },
        )?;
        if k % PATH_POINT_EVERY_FRAMES == 0 {
            truth_path.push(truth_pose.clone());
        }
        let mut error = msgs::TrajectoryError {
            header: header(*t, "map"),
            roslac_m: f64::NAN,
            rbpf_m: f64::NAN,
            pf_m: f64::NAN,
        };
        for (m, o) in raw {
            let Ok(i) = o.run.t_ns.binary_search(t) else {
                continue;
            };
            let e = &o.run.estimates[i];
            let pose = msgs::PoseStamped {
                header: header(*t, "map"),
                pose: planar_pose(e.pose.x, e.pose.y, z0, e.pose.yaw),
            };
            log.write(&format!("/estimate/{m}/pose"), *t, &pose)?;
            if k % PATH_POINT_EVERY_FRAMES == 0 {
                paths.entry(*m).or_default().push(pose);
            }
            let err = ((e.pose.x - x).powi(2) + (e.pose.y - y).powi(2)).sqrt();
            match m {
                Method::Roslac => error.roslac_m = err,
                Method::Rbpf => error.rbpf_m = err,
                Method::Pf => error.pf_m = err,
            }
            if *m == Method::Roslac {
                let d = diagnostics(map_header(*t), o, i);
                log.write("/estimate/roslac/diagnostics", *t, &d)?;
            }
        }
        log.write("/score/error", *t, &error)?;
        if k % PATH_EVERY_FRAMES == 0 {
            log.write(
                "/ground_truth/path",
                *t,
                &msgs::Path {
                    header: header(*t, "map"),
                    poses: truth_path.clone(),
                },
            )?;
            for (m, poses) in &paths {
                log.write(
                    &format!("/estimate/{m}/path"),
                    *t,
                    &msgs::Path {
                        header: header(*t, "map"),
                        poses: poses.clone(),
                    },
                )?;
            }
        }
    }
    log.finish()?;
    Ok(())
}

/// The map picture (|B| at sensor height scaled to 0–100) and the sensor mountings.
fn write_map_and_mounts(
    log: &mut msgs::LogWriter,
    (map, height_m): (&estimator::map::GridMap, f64),
    route: &Route,
    t0: u64,
) -> Result<()> {
    // The map as a picture: |B| at sensor height scaled to 0–100.
    let (magnitude, lo, hi) = crate::demo::field_magnitude(map, height_m);
    log.write(
        "/map/field",
        t0,
        &msgs::OccupancyGrid {
            header: header(t0, "map"),
            info: msgs::MapMetaData {
                map_load_time: msgs::Time::from_nanos(t0),
                resolution: map.resolution_m as f32,
                width: map.nx as u32,
                height: map.ny as u32,
                origin: planar_pose(
                    map.origin_m[0] - map.resolution_m / 2.0,
                    map.origin_m[1] - map.resolution_m / 2.0,
                    -0.05,
                    0.0,
                ),
            },
            data: magnitude
                .iter()
                .map(|v| (((v - lo) / (hi - lo)).clamp(0.0, 1.0) * 100.0).round() as i8)
                .collect(),
        },
    )?;
    log.write(
        msgs::topics::TF_STATIC,
        t0,
        &msgs::TfMessage {
            transforms: (0..route.extrinsics.len())
                .map(|i| {
                    let (r, p) = route.extrinsics[i];
                    let iso = Isometry3::from_parts(
                        Translation3::from(p),
                        UnitQuaternion::from_matrix(&r),
                    );
                    let pose = msgs::Pose::from_isometry(&iso);
                    msgs::TransformStamped {
                        header: header(t0, "base_link"),
                        child_frame_id: msgs::mag_frame(i),
                        transform: msgs::Transform {
                            translation: pose.position,
                            rotation: pose.orientation,
                        },
                    }
                })
                .collect(),
        },
    )?;
    Ok(())
}
