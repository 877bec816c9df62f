//! What a magnetometer array can observe, as pictures (`magsim observability`).
//!
//! - `localizability.png`: over the floor, the array's weakest gradient (the RMS
//!   field gradient along the least informative floor direction, µT/m; see
//!   `estimator::observability`) at one heading, with the building drawn in.
//! - with `--log`: `route_information.png`, the weakest and strongest gradient along
//!   the logged route against distance, degenerate stretches shaded; and
//!   `calibration_excitation.png`, the twelve eigenvalues of one sensor's
//!   calibration information along that route, in a uniform field and in the map's
//!   field, with the unobservable directions named.
//! - `observability.json`: the figures behind the pictures.
//!
//! Analysis, not estimation: the route's poses are the log's ground truth.

use std::path::{Path, PathBuf};

use estimator::localizer::Planar;
use estimator::observability::{
    along_route, calibration_along_route, describe_direction, localizability_grid,
    CalibrationInformation,
};
use estimator::sensor_model::Mounting;

use crate::error::{Error, Result};
use nalgebra::Vector3;

use crate::plot;

/// What to draw.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Heading of the array for the floor map, degrees.
    pub heading_deg: f64,
    /// Cell of the floor map, m.
    pub step_m: f64,
    /// Degeneracy threshold on the weakest gradient, µT/m.
    pub threshold_ut_per_m: f64,
    /// Sensor whose calibration excitation is drawn.
    pub sensor: usize,
    /// Output folder (must exist).
    pub out: PathBuf,
    /// The map's name in captions and the summary.
    pub map_name: String,
}

impl Settings {
    /// Default cell of the floor map, m: twice the map's usual 0.1 m grid, fine
    /// against the array's 0.6 m size.
    pub const DEFAULT_STEP_M: f64 = 0.2;
    /// Default degeneracy threshold, µT/m: RoSLAC's.
    pub const DEFAULT_THRESHOLD_UT_PER_M: f64 = estimator::roslac::DEGENERATE_GRADIENT_UT_PER_M;

    /// Defaults: heading 0°, [`Self::DEFAULT_STEP_M`], RoSLAC's threshold, sensor 0.
    pub fn new(out: PathBuf, map_name: String) -> Self {
        Self {
            heading_deg: 0.0,
            step_m: Self::DEFAULT_STEP_M,
            threshold_ut_per_m: Self::DEFAULT_THRESHOLD_UT_PER_M,
            sensor: 0,
            out,
            map_name,
        }
    }

    /// Refuse settings no picture can be drawn with.
    pub fn validate(&self) -> Result<()> {
        if !(self.step_m.is_finite() && self.step_m > 0.0 && self.step_m <= 5.0) {
            return Err(Error::invalid(format!(
                "--step-m must be in (0, 5] m, got {}",
                self.step_m
            )));
        }
        if !(self.threshold_ut_per_m.is_finite() && self.threshold_ut_per_m > 0.0) {
            return Err(Error::invalid(format!(
                "--threshold must be a positive gradient in µT/m, got {}",
                self.threshold_ut_per_m
            )));
        }
        if !self.heading_deg.is_finite() {
            return Err(Error::invalid("--heading-deg must be finite"));
        }
        Ok(())
    }
}

/// What the pictures show, in numbers.
#[derive(serde::Serialize)]
pub struct Summary {
    pub map: String,
    pub heading_deg: f64,
    pub threshold_ut_per_m: f64,
    /// Floor cells (where the array fits on the map, outside obstacles) with a
    /// degenerate direction.
    pub degenerate_floor_fraction: f64,
    pub weakest_gradient_median_ut_per_m: f64,
    pub route: Option<RouteSummary>,
    pub pictures: Vec<String>,
}

#[derive(serde::Serialize)]
pub struct RouteSummary {
    pub log: String,
    pub distance_m: f64,
    pub degenerate_fraction: f64,
    pub sensor: String,
    /// Per-reading calibration information eigenvalues (ascending, scaled θ).
    pub uniform_field_eigenvalues: Vec<f64>,
    pub map_field_eigenvalues: Vec<f64>,
    /// Directions with eigenvalue below 1e-6 in the uniform field.
    pub uniform_field_unobservable: Vec<String>,
    pub map_field_unobservable: Vec<String>,
}

/// Unobservable: per-reading information below this (scaled θ units).
const UNOBSERVABLE: f64 = 1e-6;

/// A logged route: true poses and the robot's extrinsics.
pub struct Route {
    pub log: PathBuf,
    pub poses: Vec<Planar>,
    pub extrinsics: Vec<Mounting>,
    pub z0: f64,
}

impl Route {
    /// The sensors' mean height above the floor, m.
    pub fn sensor_height_m(&self) -> f64 {
        let n = self.extrinsics.len().max(1) as f64;
        self.z0 + self.extrinsics.iter().map(|(_, p)| p.z).sum::<f64>() / n
    }
}

pub fn read_route(log: &Path) -> Result<Route> {
    let input = estimator::log::read_robot_input(log)?;
    let truth = estimator::log::read_truth(log)?;
    let z0 = truth
        .poses
        .values()
        .next()
        .map(|p| p.translation.vector.z)
        .unwrap_or(0.0);
    let poses = truth
        .poses
        .values()
        .map(|p| {
            let t = p.translation.vector;
            Planar::new(t.x, t.y, p.rotation.euler_angles().2)
        })
        .collect();
    let extrinsics = input.extrinsics();
    Ok(Route {
        log: log.into(),
        poses,
        extrinsics,
        z0,
    })
}

/// Draw the pictures into `args.out` and return what they show.
pub fn write_pictures(
    args: &Settings,
    map: &estimator::map::GridMap,
    outlines: &[plot::Outline],
    extrinsics: &[Mounting],
    z0: f64,
    route: Option<&Route>,
) -> Result<Summary> {
    let yaw = args.heading_deg.to_radians();
    let mut grid = localizability_grid(map, extrinsics, z0, yaw, args.step_m);
    // Where the robot cannot stand (racks, pillars, conveyors), there is nothing to
    // localize: leave it blank.
    for (k, v) in grid.weakest_ut_per_m.iter_mut().enumerate() {
        let x = grid.origin_m[0] + (k % grid.nx) as f64 * grid.step_m;
        let y = grid.origin_m[1] + (k / grid.nx) as f64 * grid.step_m;
        if outlines
            .iter()
            .any(|o| x >= o.min[0] && x <= o.max[0] && y >= o.min[1] && y <= o.max[1])
        {
            *v = f64::NAN;
        }
    }
    let finite: Vec<f64> = grid
        .weakest_ut_per_m
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    if finite.is_empty() {
        return Err(Error::invalid(format!(
            "{}: the map is smaller than the array",
            args.map_name
        )));
    }
    let degenerate = finite
        .iter()
        .filter(|&&v| v < args.threshold_ut_per_m)
        .count() as f64
        / finite.len() as f64;
    let mut sorted = finite.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let mut pictures = Vec::new();

    let track: Vec<(f64, f64)> = route
        .map(|r| r.poses.iter().step_by(10).map(|p| (p.x, p.y)).collect())
        .unwrap_or_default();
    let tracks: Vec<plot::Track> = if track.is_empty() {
        Vec::new()
    } else {
        vec![plot::Track {
            label: "logged route",
            colour: plot::PALETTE[3],
            points: &track,
        }]
    };
    let path = args.out.join("localizability.png");
    plot::heat_map(
        &path,
        &format!(
            "Localizability at heading {}°: weakest field gradient of the array ({:.0} % of the floor below {} µT/m)",
            args.heading_deg,
            degenerate * 100.0,
            args.threshold_ut_per_m
        ),
        &plot::Grid {
            origin: [
                grid.origin_m[0] - grid.step_m / 2.0,
                grid.origin_m[1] - grid.step_m / 2.0,
            ],
            step: grid.step_m,
            nx: grid.nx,
            ny: grid.ny,
            values: &grid.weakest_ut_per_m,
        },
        plot::Scale::Log10 {
            min: 0.1,
            max: 30.0,
        },
        "weakest gradient (µT/m)",
        outlines,
        &tracks,
    )?;
    pictures.push("localizability.png".to_string());

    let route_summary = match route {
        Some(r) => Some(route_pictures(args, map, r, &mut pictures)?),
        None => None,
    };
    Ok(Summary {
        map: args.map_name.clone(),
        heading_deg: args.heading_deg,
        threshold_ut_per_m: args.threshold_ut_per_m,
        degenerate_floor_fraction: degenerate,
        weakest_gradient_median_ut_per_m: median,
        route: route_summary,
        pictures,
    })
}

fn route_pictures(
    args: &Settings,
    map: &estimator::map::GridMap,
    route: &Route,
    pictures: &mut Vec<String>,
) -> Result<RouteSummary> {
    if args.sensor >= route.extrinsics.len() {
        return Err(Error::invalid(format!(
            "--sensor {} but {} has {} sensors",
            args.sensor,
            route.log.display(),
            route.extrinsics.len()
        )));
    }
    // Information along the route, one pose in ten (10 Hz).
    let poses: Vec<Planar> = route.poses.iter().step_by(10).copied().collect();
    let along = along_route(map, &route.extrinsics, route.z0, &poses);
    let on_map = along.len();
    let weakest: Vec<(f64, f64)> = along
        .iter()
        .map(|(d, c)| (*d, c.gradients_ut_per_m[0]))
        .collect();
    let strongest: Vec<(f64, f64)> = along
        .iter()
        .map(|(d, c)| (*d, c.gradients_ut_per_m[1]))
        .collect();
    let travelled = along.last().map_or(0.0, |(d, _)| *d);
    let (mut shade, mut flat_from, mut degenerate) = (Vec::new(), None, 0usize);
    for &(d, g) in &weakest {
        let flat = g < args.threshold_ut_per_m;
        degenerate += flat as usize;
        match (flat, flat_from) {
            (true, None) => flat_from = Some(d),
            (false, Some(a)) => {
                shade.push((a, d));
                flat_from = None;
            }
            _ => {}
        }
    }
    if let Some(a) = flat_from {
        shade.push((a, travelled));
    }
    if on_map <= 1 {
        return Err(Error::invalid(format!(
            "the route of {} lies off the map",
            route.log.display()
        )));
    }
    let path = args.out.join("route_information.png");
    plot::lines(
        &path,
        "Pose information along the route (grey: degenerate, readings cannot fix the position)",
        "distance along the route (m)",
        "RMS field gradient (µT/m)",
        &[
            plot::Series {
                label: "weakest floor direction".into(),
                colour: plot::PALETTE[1],
                points: &weakest,
            },
            plot::Series {
                label: "strongest floor direction".into(),
                colour: plot::PALETTE[2],
                points: &strongest,
            },
        ],
        true,
        &[(args.threshold_ut_per_m, "degeneracy threshold")],
        &shade,
    )?;
    pictures.push("route_information.png".to_string());
    let excitation = calibration_picture(args, map, route, &poses)?;
    pictures.push("calibration_excitation.png".to_string());
    Ok(RouteSummary {
        log: route.log.display().to_string(),
        distance_m: travelled,
        degenerate_fraction: degenerate as f64 / on_map as f64,
        sensor: excitation.sensor,
        uniform_field_eigenvalues: excitation.uniform_field_eigenvalues,
        map_field_eigenvalues: excitation.map_field_eigenvalues,
        uniform_field_unobservable: excitation.uniform_field_unobservable,
        map_field_unobservable: excitation.map_field_unobservable,
    })
}

/// What the calibration-excitation picture shows.
struct Excitation {
    sensor: String,
    uniform_field_eigenvalues: Vec<f64>,
    map_field_eigenvalues: Vec<f64>,
    uniform_field_unobservable: Vec<String>,
    map_field_unobservable: Vec<String>,
}

/// `calibration_excitation.png`: one sensor's calibration information along the
/// route's poses, in a uniform field and in the map's.
fn calibration_picture(
    args: &Settings,
    map: &estimator::map::GridMap,
    route: &Route,
    poses: &[Planar],
) -> Result<Excitation> {
    // Calibration excitation of one sensor: the route's rotations in a uniform field
    // (the map's mean) against the map's own field. Readings are the environment
    // field in the sensor frame (an ideal sensor: θ's information barely depends
    // on the distortion for real ones).
    let mean = map
        .values_ut
        .iter()
        .fold(Vector3::zeros(), |a, v| a + Vector3::from(*v))
        / map.values_ut.len() as f64;
    let extrinsic = &route.extrinsics[args.sensor];
    let uniform = calibration_along_route(map, extrinsic, route.z0, poses, Some(mean));
    let anomalous = calibration_along_route(map, extrinsic, route.z0, poses, None);
    let (u_values, _) = uniform.spectrum();
    let (a_values, _) = anomalous.spectrum();
    let describe = |info: &CalibrationInformation| -> Vec<String> {
        info.unobservable(UNOBSERVABLE)
            .iter()
            .map(describe_direction)
            .collect()
    };
    let (u_null, a_null) = (describe(&uniform), describe(&anomalous));
    let sensor = format!("mag_{}", args.sensor);
    let mut notes = vec![format!(
        "Uniform field: {} of 12 directions unobservable{}",
        u_null.len(),
        if u_null.is_empty() {
            String::new()
        } else {
            format!(": {}", u_null.join(";  "))
        }
    )];
    notes.push(if a_null.is_empty() {
        format!(
            "Map's field: all 12 observable (smallest eigenvalue {:.1e}: anomalies vary B_z and |B| from place to place)",
            a_values[0]
        )
    } else {
        format!("Map's field: {} unobservable: {}", a_null.len(), a_null.join(";  "))
    });
    let path = args.out.join("calibration_excitation.png");
    plot::log_bars(
        &path,
        &format!(
            "Calibration directions the route excites ({sensor}, eigenvalues of Σ HᵀH per reading)"
        ),
        "eigen-direction of θ, weakest to strongest",
        "information (θ in units of 50 µT)",
        &(1..=12).map(|k| k.to_string()).collect::<Vec<_>>(),
        &[
            ("route in a uniform field".into(), u_values.to_vec()),
            ("route in the map's field".into(), a_values.to_vec()),
        ],
        1e-9,
        &notes,
    )?;
    Ok(Excitation {
        sensor,
        uniform_field_eigenvalues: u_values.to_vec(),
        map_field_eigenvalues: a_values.to_vec(),
        uniform_field_unobservable: u_null,
        map_field_unobservable: a_null,
    })
}

/// A robot's sensor mountings as the analysis takes them, and the base's height
/// (its wheel radius: the base frame sits on the wheel axles).
pub fn robot_extrinsics(robot: &sim::robot::Robot) -> (Vec<Mounting>, f64) {
    let extrinsics = robot
        .sensors
        .iter()
        .map(|s| estimator::sensor_model::mounting_of(&s.base_from_sensor))
        .collect();
    (extrinsics, robot.wheel_radius_m)
}
