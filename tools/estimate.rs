//! `magsim estimate`: run a localizer over a log and write the estimate log
//! (`/estimate/pose` every frame, `/estimate/calibration` once a second and at the
//! end, `/estimate/diagnostics` every frame).
//!
//! The estimator gets what a real robot has: raw readings, odometry, extrinsics,
//! the map, and a start pose — the log's first ground-truth pose plus noise of
//! σ = 5 cm per axis and 1° in yaw (seeded by --seed), as a robot placed by hand at
//! a surveyed spot. Nothing else of the truth is read here.

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use magsim_msgs as msgs;
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use estimator::localizer::{drive, Localizer, Planar};

use crate::args::EstimateArgs;

/// Start-pose noise: position per axis (m) and yaw (rad).
pub const START_SIGMA_M: f64 = 0.05;
pub const START_SIGMA_RAD: f64 = 0.0175;

/// An estimator run over a log: what `estimate` writes and `compare` scores.
pub struct Outcome {
    pub run: estimator::localizer::Run,
    pub input: estimator::log::RobotInput,
    pub start: Planar,
    pub z0: f64,
    pub name: &'static str,
}

/// Run `method` over `log` with `map`, optionally on pre-calibrated readings.
pub fn estimate(
    log: &std::path::Path,
    map: &std::path::Path,
    method: &str,
    precalibration: Option<&std::path::Path>,
    seed: u64,
    roslac: estimator::roslac::RoslacConfig,
) -> Result<Outcome> {
    let mut input = estimator::log::read_robot_input(log)?;
    if let Some(damage) = &input.report.damage {
        eprintln!(
            "magsim: warning: {}: {damage}; using the {} messages before it",
            log.display(),
            input.report.messages
        );
    }
    if input.non_finite > 0 || input.report.undecodable > 0 {
        eprintln!(
            "magsim: warning: {}: skipped {} non-finite and {} undecodable messages",
            log.display(),
            input.non_finite,
            input.report.undecodable
        );
    }
    let map_path = map;
    let map = estimator::map::GridMap::read(map)?;
    let precal = match precalibration {
        Some(path) => Some(crate::calibrate::read(path, input.sensors.len())?),
        None => None,
    };
    if let Some(p) = &precal {
        for frame in &mut input.frames {
            for (r, c) in frame.readings_ut.iter_mut().zip(p) {
                *r = r.map(|b| c.apply(&b));
            }
        }
    }
    let (_, first) = estimator::log::read_first_pose(log)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n_xy = Normal::new(0.0, START_SIGMA_M).expect("σ > 0");
    let n_yaw = Normal::new(0.0, START_SIGMA_RAD).expect("σ > 0");
    let (_, _, yaw) = first.rotation.euler_angles();
    let t = first.translation.vector;
    let start = Planar::new(
        t.x + n_xy.sample(&mut rng),
        t.y + n_xy.sample(&mut rng),
        yaw + n_yaw.sample(&mut rng),
    );

    // The odometry path from the start pose must lie on the map.
    let o0 = input.odometry[0];
    let origin = Planar::new(o0.x, o0.y, o0.yaw);
    let outside = input
        .odometry
        .iter()
        .filter(|o| {
            let p = start.compose(&origin.between(&Planar::new(o.x, o.y, o.yaw)));
            !map.contains(p.x, p.y)
        })
        .count();
    anyhow::ensure!(
        map.contains(start.x, start.y) && outside * 10 < input.odometry.len(),
        "{} does not cover the route of {}: the start pose or {outside} of {} odometry poses lie off its extent {:?}",
        map_path.display(),
        log.display(),
        input.odometry.len(),
        map.extent()
    );

    let extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)> = input.extrinsics();
    let mut localizer: Box<dyn Localizer> = match method {
        "pf" | "rbpf" => Box::new(estimator::pf::ParticleFilter::new(
            estimator::pf::PfConfig {
                seed,
                ..Default::default()
            },
            map,
            extrinsics,
            start,
            t.z,
            method == "rbpf",
        )),
        _ => Box::new(estimator::roslac::Roslac::new(
            roslac, map, extrinsics, start, t.z,
        )),
    };
    let mut run = drive(localizer.as_mut(), &input);
    // On pre-calibrated readings the estimated θ acts after the pre-calibration:
    // report the composite, C = C_e C_p, b = C_e b_p + b_e.
    if let Some(p) = &precal {
        for e in &mut run.estimates {
            for (c, pc) in e.calibration.iter_mut().zip(p) {
                *c = estimator::localizer::Calibration {
                    c: c.c * pc.c,
                    b_ut: c.c * pc.b_ut + c.b_ut,
                };
            }
        }
    }
    Ok(Outcome {
        run,
        input,
        start,
        z0: t.z,
        name: localizer.name(),
    })
}

/// Read RoSLAC settings from a TOML file (unknown keys are errors).
pub fn read_roslac_config(path: &std::path::Path) -> Result<estimator::roslac::RoslacConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let config: estimator::roslac::RoslacConfig = toml::from_str(&text).map_err(|e| {
        let line = e
            .span()
            .map(|s| format!(":{}", text[..s.start].matches('\n').count() + 1))
            .unwrap_or_default();
        anyhow::anyhow!("{}{line}: {}", path.display(), e.message())
    })?;
    Ok(config)
}

pub fn run(args: EstimateArgs) -> Result<()> {
    crate::generate::check_output(&args.out)?;
    let roslac = match &args.roslac_config {
        Some(path) => read_roslac_config(path)?,
        None => Default::default(),
    };
    let outcome = estimate(
        &args.log,
        &args.map,
        &args.method,
        args.precalibration.as_deref(),
        args.seed,
        roslac,
    )?;
    write_log(
        &args.out,
        &outcome,
        &args.log,
        &args.map,
        args.precalibration.as_deref(),
        args.seed,
    )?;
    let (mean, p99) = estimator::score::mean_p99(&outcome.run.frame_ms);
    eprintln!(
        "wrote {}: {} frames by {}, {mean:.3} ms per frame (p99 {p99:.3}), {} skipped readings",
        args.out.display(),
        outcome.run.estimates.len(),
        outcome.name,
        outcome.run.skipped_readings
    );
    Ok(())
}

/// One frame's `magsim_msgs/msg/EstimatorDiagnostics` (NaN and false where the
/// method reports no conditioning).
pub fn diagnostics(
    header: msgs::Header,
    method: &str,
    e: &estimator::localizer::Estimate,
    frame_ms: f64,
    skipped_readings: u32,
) -> msgs::EstimatorDiagnostics {
    let d = e.degeneracy;
    msgs::EstimatorDiagnostics {
        header,
        method: method.to_string(),
        frame_ms,
        residual_ut: e.residual_ut,
        skipped_readings,
        gradient_ut_per_m: msgs::FixedF64(
            d.map_or([f64::NAN; 2], |d| d.conditioning.gradients_ut_per_m),
        ),
        weakest_direction: msgs::FixedF64(d.map_or([f64::NAN; 2], |d| {
            let u = d.conditioning.directions.column(0);
            [u[0], u[1]]
        })),
        information_per_m2: msgs::FixedF64(d.map_or([f64::NAN; 2], |d| d.information_per_m2)),
        yaw_gradient_ut_per_rad: d.map_or(f64::NAN, |d| d.conditioning.yaw_gradient_ut_per_rad),
        suppressed_directions: d.map_or(0, |d| d.suppressed),
        degenerate: d.is_some_and(|d| d.degenerate()),
    }
}

/// Write an estimate log: `/estimate/pose` and `/estimate/diagnostics` every
/// frame, `/estimate/calibration` once a second and at the end.
pub fn write_log(
    out: &std::path::Path,
    outcome: &Outcome,
    log_path: &std::path::Path,
    map_path: &std::path::Path,
    precalibration: Option<&std::path::Path>,
    seed: u64,
) -> Result<()> {
    let Outcome {
        run,
        input,
        start,
        z0,
        name,
    } = outcome;
    let (start, z0) = (*start, *z0);
    let mut log = sim::log::LogWriter::create(out)?;
    let mut meta = BTreeMap::new();
    meta.insert("method".into(), name.to_string());
    meta.insert("log".into(), log_path.display().to_string());
    meta.insert("map".into(), map_path.display().to_string());
    meta.insert(
        "precalibration".into(),
        precalibration
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "none".into()),
    );
    meta.insert(
        "start_pose".into(),
        format!("{} {} {}", start.x, start.y, start.yaw),
    );
    meta.insert(
        "start_pose_noise".into(),
        format!("sigma_xy_m={START_SIGMA_M} sigma_yaw_rad={START_SIGMA_RAD} seed={seed}"),
    );
    meta.insert("resets".into(), "0".into());
    meta.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    log.metadata("magsim_estimate", meta)?;
    let last = run.estimates.len().saturating_sub(1);
    for (k, ((t_ns, e), ms)) in run
        .t_ns
        .iter()
        .zip(&run.estimates)
        .zip(&run.frame_ms)
        .enumerate()
    {
        let stamp = msgs::Time::from_nanos(*t_ns);
        let pose = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(e.pose.x, e.pose.y, z0),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, e.pose.yaw),
        );
        log.write(
            msgs::topics::ESTIMATE_POSE,
            *t_ns,
            &msgs::PoseStamped {
                header: msgs::Header {
                    stamp,
                    frame_id: "map".into(),
                },
                pose: sim::run::pose_msg(&pose),
            },
        )?;
        let skipped = input.frames[k]
            .readings_ut
            .iter()
            .filter(|r| r.is_none())
            .count() as u32;
        log.write(
            msgs::topics::ESTIMATE_DIAGNOSTICS,
            *t_ns,
            &diagnostics(
                msgs::Header {
                    stamp,
                    frame_id: "map".into(),
                },
                name,
                e,
                *ms,
                skipped,
            ),
        )?;
        if k % 100 == 0 || k == last {
            for (i, c) in e.calibration.iter().enumerate() {
                log.write(
                    msgs::topics::ESTIMATE_CALIBRATION,
                    *t_ns,
                    &msgs::MagnetometerCalibration {
                        frame_id: msgs::mag_frame(i),
                        c: msgs::FixedF64(std::array::from_fn(|j| c.c[(j / 3, j % 3)])),
                        b: msgs::FixedF64([c.b_ut.x * 1e-6, c.b_ut.y * 1e-6, c.b_ut.z * 1e-6]),
                    },
                )?;
            }
        }
    }
    log.finish()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
