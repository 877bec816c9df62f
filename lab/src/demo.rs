//! The whole pipeline with pictures (`magsim demo`): the recipe's survey → GP map →
//! calibration drive and p-cal → the run (route once, default distortions, the
//! demo's seed) → RoSLAC, PF and RBPF on raw and p-cal readings → the comparison
//! tables → `report/`: the field map with the true and estimated trajectories,
//! RoSLAC's calibration convergence per sensor, position error over time, the
//! observability pictures, `view.mcap` and a Foxglove layout to open it with. Every
//! log is in `logs/`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use estimator::session::{Method, Outcome};
use magsim_msgs::atomic::write_atomic;
use nalgebra::Vector3;

use crate::compare::{Evaluation, Row, INPUTS};
use crate::error::{Error, Result};
use crate::plot;
use crate::recipe::{Recipe, Scene};

/// The Foxglove layout for `view.mcap` (and the run log), also in `lab/`.
pub const FOXGLOVE_LAYOUT: &str = include_str!("../foxglove_layout.json");

/// What the demo runs.
#[derive(Clone, Debug)]
pub struct DemoSettings {
    /// Output folder: `logs/` and `report/` are written inside it.
    pub out: PathBuf,
    /// Seed of the run (the survey, calibration drive and map are the recipe's).
    pub seed: u64,
    /// Simulated seconds of the run; `None` drives the localization route once.
    pub duration_s: Option<f64>,
}

/// What the demo made.
pub struct DemoReport {
    pub rows: Vec<Row>,
    /// The comparison tables (Markdown).
    pub tables: String,
    pub seconds: f64,
}

struct Clock<'a> {
    started: Instant,
    step: Instant,
    progress: crate::Progress<'a>,
}

impl Clock<'_> {
    fn step(&mut self, what: &str) {
        let line = format!(
            "demo: {what} ({:.1} s, {:.0} s in all)",
            self.step.elapsed().as_secs_f64(),
            self.started.elapsed().as_secs_f64()
        );
        (self.progress)(&line);
        self.step = Instant::now();
    }
}

/// Run the demo in `scene`.
pub fn run(
    scene: &Scene,
    settings: &DemoSettings,
    progress: crate::Progress,
) -> Result<DemoReport> {
    if let Some(d) = settings.duration_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::invalid(format!(
                "--duration must be a positive number of seconds, got {d}"
            )));
        }
    }
    let mut clock = Clock {
        started: Instant::now(),
        step: Instant::now(),
        progress,
    };
    let logs = settings.out.join("logs");
    let report = settings.out.join("report");
    for dir in [&logs, &report] {
        std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
    }
    let recipe = Recipe::default();
    let surveyed = recipe.survey_and_map(scene, &logs)?;
    clock.step("survey driven and GP map built");
    let files = recipe.seed_run(
        scene,
        &surveyed,
        settings.seed,
        settings.duration_s,
        (&logs, ""),
    )?;
    clock.step("calibration drive, p-cal and run driven");

    let input = estimator::log::read_robot_input(&files.log)?;
    let truth = estimator::log::read_truth(&files.log)?;
    let evaluation = Evaluation::new(
        &input,
        &files.log,
        &truth,
        &surveyed.map,
        &files.pcal,
        settings.seed,
    )?;
    let mut rows: Vec<Row> = Vec::new();
    let mut raw: BTreeMap<Method, Outcome> = BTreeMap::new();
    for method in Method::ALL {
        for input in INPUTS {
            let (row, outcome) = evaluation.run(method, input)?;
            let est = logs.join(format!("estimate_{method}_{input}.mcap"));
            estimator::output::write_estimate_log(
                &est,
                &outcome,
                &estimator::output::Provenance {
                    log: &files.log,
                    map: &surveyed.map_path,
                    precalibration: (input == "pcal").then_some(files.pcal_path.as_path()),
                },
            )?;
            (clock.progress)(&crate::compare::row_line(&row));
            rows.push(row);
            if input == "raw" {
                raw.insert(method, outcome);
            }
        }
    }
    clock.step("every method on raw and p-cal readings");
    let tables = crate::compare::tables(&rows, &scene.world.name, rayon::current_num_threads());
    write_atomic(
        &report.join("table.json"),
        crate::compare::rows_json(&rows).as_bytes(),
    )?;

    let outlines = plot::outlines(&scene.world);
    let errors = error_series(&raw, &truth);
    let route = crate::observability::read_route(&files.log)?;
    let sensor_height_m = route.sensor_height_m();
    pictures(
        &report,
        (&surveyed.map, sensor_height_m),
        &outlines,
        &raw,
        &truth,
        &errors,
    )?;
    let observability = crate::observability::Settings::new(
        report.clone(),
        surveyed.map_path.display().to_string(),
    );
    let summary = crate::observability::write_pictures(
        &observability,
        &surveyed.map,
        &outlines,
        &route.extrinsics,
        route.z0,
        Some(&route),
    )?;
    let json = serde_json::to_string_pretty(&summary).expect("the summary serializes") + "\n";
    write_atomic(&report.join("observability.json"), json.as_bytes())?;
    clock.step("pictures drawn");
    crate::view::write_view(
        &report.join("view.mcap"),
        &surveyed.map,
        &raw,
        &truth,
        &route,
    )?;
    write_atomic(
        &report.join("foxglove_layout.json"),
        FOXGLOVE_LAYOUT.as_bytes(),
    )?;
    clock.step("Foxglove view written");
    Ok(DemoReport {
        rows,
        tables,
        seconds: clock.started.elapsed().as_secs_f64(),
    })
}

/// Per method (raw readings): (time s, position error m) at the estimate's frames.
fn error_series(
    raw: &BTreeMap<Method, Outcome>,
    truth: &estimator::log::Truth,
) -> BTreeMap<String, Vec<(f64, f64)>> {
    raw.iter()
        .map(|(m, o)| {
            let series = o
                .run
                .t_ns
                .iter()
                .zip(&o.run.estimates)
                .step_by(PLOT_EVERY_FRAMES)
                .filter_map(|(t, e)| {
                    let g = truth.pose_at(*t)?.translation.vector;
                    Some((
                        *t as f64 * 1e-9,
                        ((e.pose.x - g.x).powi(2) + (e.pose.y - g.y).powi(2)).sqrt(),
                    ))
                })
                .collect();
            (m.name().to_string(), series)
        })
        .collect()
}

/// Each method's label and colour (an index into the palette; 0 is the truth's).
const LABELS: [(Method, &str, usize); 3] = [
    (Method::Roslac, "RoSLAC", 5),
    (Method::Rbpf, "RBPF", 2),
    (Method::Pf, "PF", 3),
];

/// The pictures draw one frame in this many (10 Hz at the readings' 100 Hz): finer
/// than a line's width at the pictures' scale.
const PLOT_EVERY_FRAMES: usize = 10;

fn pictures(
    report: &Path,
    (map, height_m): (&estimator::map::GridMap, f64),
    outlines: &[plot::Outline],
    raw: &BTreeMap<Method, Outcome>,
    truth: &estimator::log::Truth,
    errors: &BTreeMap<String, Vec<(f64, f64)>>,
) -> Result<()> {
    // The map's |B| at sensor height, with the trajectories.
    let (magnitude, lo, hi) = field_magnitude(map, height_m);
    let truth_track: Vec<(f64, f64)> = truth
        .poses
        .values()
        .step_by(PLOT_EVERY_FRAMES)
        .map(|p| (p.translation.vector.x, p.translation.vector.y))
        .collect();
    // Per method: label, colour, points.
    type Path2 = Vec<(f64, f64)>;
    let tracks_xy: Vec<(String, usize, Path2)> = LABELS
        .iter()
        .filter_map(|(m, label, colour)| {
            let o = raw.get(m)?;
            Some((
                format!("{label} (raw readings)"),
                *colour,
                o.run
                    .estimates
                    .iter()
                    .step_by(PLOT_EVERY_FRAMES)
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
    for (label, colour, points) in &tracks_xy {
        tracks.push(plot::Track {
            label,
            colour: plot::PALETTE[*colour],
            points,
        });
    }
    let r = map.resolution_m;
    plot::heat_map(
        &report.join("trajectories.png"),
        &format!("Magnetic map |B| at {height_m:.2} m (GP from the survey) with the true and estimated trajectories"),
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
    if let Some(o) = raw.get(&Method::Roslac) {
        let per_sensor: Vec<Vec<(f64, f64)>> = (0..o.input.sensors.len())
            .map(|i| {
                o.run
                    .t_ns
                    .iter()
                    .zip(&o.run.estimates)
                    .step_by(PLOT_EVERY_FRAMES)
                    .filter_map(|(t, e)| {
                        let g = truth.last_calibration(&o.input.sensors[i].frame_id)?;
                        let error = e.calibration.get(i)?.error_to(&g);
                        Some((*t as f64 * 1e-9, error.total_ut))
                    })
                    .collect()
            })
            .collect();
        let series: Vec<plot::Series> = per_sensor
            .iter()
            .enumerate()
            .map(|(i, points)| plot::Series {
                label: o.input.sensors[i].frame_id.clone(),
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
        .filter_map(|(m, label, colour)| {
            Some(plot::Series {
                label: format!("{label} (raw readings)"),
                colour: plot::PALETTE[*colour],
                points: errors.get(m.name())?,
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

/// |B| of the map's layer nearest `height_m`, and its 1st and 99th percentiles.
pub fn field_magnitude(map: &estimator::map::GridMap, height_m: f64) -> (Vec<f64>, f64, f64) {
    let layer = map
        .heights_m
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 - height_m).abs().total_cmp(&(b.1 - height_m).abs()))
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
