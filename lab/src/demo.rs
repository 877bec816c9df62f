//! `magsim demo`: the whole pipeline on the embedded warehouse, with pictures.
//!
//! survey (route `survey`, seed 11, calibrated sensors) → GP map → a 120 s
//! calibration drive and its offline p-cal → the run (route `aisles` once, the
//! default distortions, `--seed`) → RoSLAC, PF and RBPF on raw and p-cal readings
//! → the comparison table on stdout → `report/`: the field map with the true and
//! estimated trajectories, RoSLAC's calibration convergence per sensor, position
//! error over time, the observability pictures, `view.mcap` and a Foxglove layout
//! to open it with. Every log is in `logs/`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use magsim_msgs as msgs;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::compare::{evaluate, Row, METHODS};
use crate::plot;

/// The Foxglove layout for `view.mcap` (and the run log), also in `tools/`.
pub const FOXGLOVE_LAYOUT: &str = include_str!("foxglove_layout.json");

#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Output folder: `logs/` and `report/` are written inside it.
    #[arg(long, default_value = "magsim-demo")]
    pub out: PathBuf,
    /// Seed of the run (the survey, calibration drive and map are fixed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulated seconds of the run. Default: the route `aisles` once (287 m).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// World file. Default: the embedded warehouse.
    #[arg(long)]
    pub world: Option<PathBuf>,
}

struct Clock {
    started: Instant,
    step: Instant,
}

impl Clock {
    fn step(&mut self, what: &str) {
        eprintln!(
            "demo: {what} ({:.1} s, {:.0} s in all)",
            self.step.elapsed().as_secs_f64(),
            self.started.elapsed().as_secs_f64()
        );
        self.step = Instant::now();
    }
}

pub fn run(args: DemoArgs) -> Result<()> {
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d}"
        );
    }
    let mut clock = Clock {
        started: Instant::now(),
        step: Instant::now(),
    };
    let (world, text) = crate::generate::load_world(args.world.as_deref())?;
    let survey_route = world.survey_route()?.name.clone();
    let robot = sim::robot::Robot::scout_mini();
    let logs = args.out.join("logs");
    let report = args.out.join("report");
    for dir in [&logs, &report] {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }

    let survey = logs.join("survey.mcap");
    let generate = |config: sim::run::RunConfig, out: &Path| {
        crate::compare::generate(&world, &text, &robot, config, out)
    };
    generate(
        sim::run::RunConfig {
            route: Some(survey_route),
            seed: 11,
            distortion: sim::sensors::DistortionSpec::Identity,
            ..Default::default()
        },
        &survey,
    )?;
    clock.step("survey driven");
    let (map, _) = estimator::gp::map_from_survey(&survey, 0.1, &[0.1, 0.2, 0.3], 0)?;
    let map_path = logs.join("map.mcap");
    map.write(
        &map_path,
        BTreeMap::from([("survey".into(), "survey.mcap".into())]),
    )?;
    clock.step("GP map built");
    let calib_log = logs.join("calibration.mcap");
    generate(
        sim::run::RunConfig {
            seed: 1000 + args.seed,
            duration_s: Some(120.0),
            ..Default::default()
        },
        &calib_log,
    )?;
    let (pcal, _) = estimator::calib::precalibrate(&calib_log, &map, args.seed)?;
    let pcal_path = logs.join("pcal.toml");
    crate::calibrate::write(&pcal_path, &pcal)?;
    clock.step("calibration drive and p-cal");
    let log = logs.join("run.mcap");
    generate(
        sim::run::RunConfig {
            seed: args.seed,
            duration_s: args.duration,
            ..Default::default()
        },
        &log,
    )?;
    clock.step("run driven");

    let truth = estimator::log::read_truth(&log)?;
    let mut rows: Vec<Row> = Vec::new();
    let mut raw: BTreeMap<&str, crate::estimate::Outcome> = BTreeMap::new();
    for method in METHODS {
        for input in ["raw", "pcal"] {
            let (row, outcome) = evaluate(
                &log, &map_path, &pcal_path, method, input, args.seed, &truth,
            )?;
            let est = logs.join(format!("estimate_{method}_{input}.mcap"));
            crate::estimate::write_log(
                &est,
                &outcome,
                &log,
                &map_path,
                (input == "pcal").then_some(pcal_path.as_path()),
                args.seed,
            )?;
            rows.push(row);
            if input == "raw" {
                raw.insert(method, outcome);
            }
        }
    }
    clock.step("every method on raw and p-cal readings");
    println!();
    crate::compare::print_tables(&rows, &world.name);
    println!();
    std::fs::write(
        report.join("table.json"),
        serde_json::to_string_pretty(&rows)? + "\n",
    )?;

    let outlines = plot::outlines(&world);
    let errors = error_series(&raw, &truth);
    pictures(&report, &map, &outlines, &raw, &truth, &errors)?;
    let observability = crate::observability::ObservabilityArgs {
        map: map_path.clone(),
        world: None,
        log: Some(log.clone()),
        heading_deg: 0.0,
        step_m: 0.2,
        threshold: 1.0,
        sensor: 0,
        out: report.clone(),
    };
    let route = crate::observability::read_route(&log)?;
    let summary = crate::observability::write_pictures(
        &observability,
        &map,
        &outlines,
        &route.extrinsics,
        route.z0,
        Some(&route),
    )?;
    std::fs::write(
        report.join("observability.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )?;
    clock.step("pictures drawn");
    write_view(&report.join("view.mcap"), &map, &raw, &truth, &route)?;
    std::fs::write(report.join("foxglove_layout.json"), FOXGLOVE_LAYOUT)?;
    clock.step("Foxglove view written");

    let secs = clock.started.elapsed().as_secs_f64();
    eprintln!();
    eprintln!(
        "demo finished in {secs:.0} s. Everything is in {}:",
        args.out.display()
    );
    eprintln!("  logs/survey.mcap, map.mcap        the survey and its GP map");
    eprintln!("  logs/calibration.mcap, pcal.toml  the calibration drive and its p-cal");
    eprintln!("  logs/run.mcap                     the run (raw readings, odometry, ground truth)");
    eprintln!("  logs/estimate_<method>_<raw|pcal>.mcap  each method's estimate log");
    eprintln!(
        "  report/trajectories.png           the field map with the true and estimated paths"
    );
    eprintln!(
        "  report/calibration.png            RoSLAC's calibration error per sensor over time"
    );
    eprintln!("  report/error.png                  position error over time, every method");
    eprintln!("  report/localizability.png, route_information.png, calibration_excitation.png");
    eprintln!(
        "                                    what the array can observe (magsim observability)"
    );
    eprintln!("  report/table.json                 the table above");
    eprintln!("  report/view.mcap + foxglove_layout.json  open logs/run.mcap and report/view.mcap");
    eprintln!("                                    together in Foxglove, import the layout");
    Ok(())
}

/// Per method (raw readings): (time s, position error m) at the estimate's frames.
fn error_series(
    raw: &BTreeMap<&str, crate::estimate::Outcome>,
    truth: &estimator::log::Truth,
) -> BTreeMap<String, Vec<(f64, f64)>> {
    raw.iter()
        .map(|(m, o)| {
            let series = o
                .run
                .t_ns
                .iter()
                .zip(&o.run.estimates)
                .step_by(10)
                .filter_map(|(t, e)| {
                    let g = truth.poses.get(t)?.translation.vector;
                    Some((
                        *t as f64 * 1e-9,
                        ((e.pose.x - g.x).powi(2) + (e.pose.y - g.y).powi(2)).sqrt(),
                    ))
                })
                .collect();
            (m.to_string(), series)
        })
        .collect()
}

const LABELS: [(&str, &str); 3] = [("roslac", "RoSLAC"), ("rbpf", "RBPF"), ("pf", "PF")];

fn pictures(
    report: &Path,
    map: &estimator::map::GridMap,
    outlines: &[plot::Outline],
    raw: &BTreeMap<&str, crate::estimate::Outcome>,
    truth: &estimator::log::Truth,
    errors: &BTreeMap<String, Vec<(f64, f64)>>,
) -> Result<()> {
    // The map's |B| at sensor height, with the trajectories.
    let (magnitude, lo, hi) = field_magnitude(map);
    let truth_track: Vec<(f64, f64)> = truth
        .poses
        .values()
        .step_by(10)
        .map(|p| (p.translation.vector.x, p.translation.vector.y))
        .collect();
    let tracks_xy: Vec<(String, Vec<(f64, f64)>)> = LABELS
        .iter()
        .filter_map(|(m, label)| {
            let o = raw.get(m)?;
            Some((
                format!("{label} (raw readings)"),
                o.run
                    .estimates
                    .iter()
                    .step_by(10)
                    .map(|e| (e.pose.x, e.pose.y))
                    .collect(),
            ))
        })
        .collect();
    let mut tracks = vec![plot::Track {
        label: "ground truth",
        colour: plot::PALETTE[0],
        points: &truth_track,
    }];
    for (k, (label, points)) in tracks_xy.iter().enumerate() {
        tracks.push(plot::Track {
            label,
            colour: plot::PALETTE[[5, 2, 3][k % 3]],
            points,
        });
    }
    let r = map.resolution_m;
    plot::heat_map(
        &report.join("trajectories.png"),
        "Magnetic map |B| at 0.2 m (GP from the survey) with the true and estimated trajectories",
        &plot::Grid {
            origin: [map.origin_m[0] - r / 2.0, map.origin_m[1] - r / 2.0],
            step: r,
            nx: map.nx,
            ny: map.ny,
            values: &magnitude,
        },
        plot::Scale::Linear { min: lo, max: hi },
        "|B| (µT)",
        outlines,
        &tracks,
    )?;

    // RoSLAC's calibration error per sensor over time (the paper's Fig. 5).
    if let Some(o) = raw.get("roslac") {
        let per_sensor: Vec<Vec<(f64, f64)>> = (0..o.input.sensors.len())
            .map(|i| {
                o.run
                    .t_ns
                    .iter()
                    .zip(&o.run.estimates)
                    .step_by(10)
                    .filter_map(|(t, e)| {
                        let (c, b) = truth.calibration.get(&i)?;
                        let est = e.calibration.get(i)?;
                        let dc: f64 = (0..9).map(|k| (est.c[(k / 3, k % 3)] - c[k]).powi(2)).sum();
                        let db: f64 = (0..3).map(|k| (est.b_ut[k] - b[k]).powi(2)).sum();
                        Some((*t as f64 * 1e-9, (dc + db).sqrt()))
                    })
                    .collect()
            })
            .collect();
        let series: Vec<plot::Series> = per_sensor
            .iter()
            .enumerate()
            .map(|(i, points)| plot::Series {
                label: format!("mag_{i}"),
                colour: plot::PALETTE[i % plot::PALETTE.len()],
                points,
            })
            .collect();
        plot::lines(
            &report.join("calibration.png"),
            "RoSLAC calibration convergence from C = I, b = 0: e_θ = ‖θ_est − θ_true‖ per sensor",
            "time (s)",
            "e_θ (µT; C entries count as 1 µT per 1)",
            &series,
            true,
            &[(1.0, "1 µT")],
            &[],
        )?;
    }

    let series: Vec<plot::Series> = LABELS
        .iter()
        .enumerate()
        .filter_map(|(k, (m, label))| {
            Some(plot::Series {
                label: format!("{label} (raw readings)"),
                colour: plot::PALETTE[[5, 2, 3][k]],
                points: errors.get(*m)?,
            })
        })
        .collect();
    plot::lines(
        &report.join("error.png"),
        "Position error against the ground truth (no resets)",
        "time (s)",
        "position error (m)",
        &series,
        true,
        &[(0.05, "0.05 m"), (0.15, "0.15 m")],
        &[],
    )?;
    Ok(())
}

/// |B| of the map's layer nearest 0.2 m, and its 1st and 99th percentiles.
fn field_magnitude(map: &estimator::map::GridMap) -> (Vec<f64>, f64, f64) {
    let layer = map
        .heights_m
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 - 0.2).abs().total_cmp(&(b.1 - 0.2).abs()))
        .map(|(k, _)| k)
        .unwrap_or(0);
    let n = map.nx * map.ny;
    let magnitude: Vec<f64> = map.values_ut[layer * n..(layer + 1) * n]
        .iter()
        .map(|v| Vector3::from(*v).norm())
        .collect();
    let (lo, hi) = percentiles(&magnitude, 0.01, 0.99);
    (magnitude, lo, hi)
}

fn percentiles(v: &[f64], a: f64, b: f64) -> (f64, f64) {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return (0.0, 1.0);
    }
    let at = |q: f64| s[((s.len() - 1) as f64 * q).round() as usize];
    let (lo, hi) = (at(a), at(b));
    if hi > lo {
        (lo, hi)
    } else {
        (lo, lo + 1.0)
    }
}

fn header(t_ns: u64, frame: &str) -> msgs::Header {
    msgs::Header {
        stamp: msgs::Time::from_nanos(t_ns),
        frame_id: frame.into(),
    }
}

fn planar_pose(x: f64, y: f64, z: f64, yaw: f64) -> msgs::Pose {
    sim::run::pose_msg(&Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    ))
}

/// `view.mcap`: what Foxglove draws beside the run log (see tools/foxglove_layout.md).
fn write_view(
    path: &Path,
    map: &estimator::map::GridMap,
    raw: &BTreeMap<&str, crate::estimate::Outcome>,
    truth: &estimator::log::Truth,
    route: &crate::observability::Route,
) -> Result<()> {
    let mut log = sim::log::LogWriter::create(path)?;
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
    // The map as a picture: |B| at 0.2 m scaled to 0–100.
    let (magnitude, lo, hi) = field_magnitude(map);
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
                    let pose = sim::run::pose_msg(&iso);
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
    // Messages in time order: every 10th frame (10 Hz), paths at 1 Hz.
    let mut truth_path = Vec::new();
    let mut paths: BTreeMap<&str, Vec<msgs::PoseStamped>> = BTreeMap::new();
    let z0 = route.z0;
    for (k, (t, g)) in truth.poses.iter().enumerate().step_by(10) {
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
        if k % 50 == 0 {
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
            if k % 50 == 0 {
                paths.entry(m).or_default().push(pose);
            }
            let err = ((e.pose.x - x).powi(2) + (e.pose.y - y).powi(2)).sqrt();
            match *m {
                "roslac" => error.roslac_m = err,
                "rbpf" => error.rbpf_m = err,
                _ => error.pf_m = err,
            }
            if *m == "roslac" {
                let skipped = o.input.frames[i]
                    .readings_ut
                    .iter()
                    .filter(|r| r.is_none())
                    .count() as u32;
                log.write(
                    "/estimate/roslac/diagnostics",
                    *t,
                    &crate::estimate::diagnostics(
                        header(*t, "map"),
                        "roslac",
                        e,
                        o.run.frame_ms[i],
                        skipped,
                    ),
                )?;
            }
        }
        log.write("/score/error", *t, &error)?;
        if k % 100 == 0 {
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
    log.finish()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
