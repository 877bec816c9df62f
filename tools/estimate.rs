//! `magsim estimate`: run a localizer over a log and write the estimate log
//! (`estimator::session` runs it, `estimator::output` writes it).

use anyhow::Result;
use estimator::output::{write_estimate_log, Provenance};
use estimator::session::{estimate_files, Method, SessionConfig};

use crate::args::EstimateArgs;

pub fn run(args: EstimateArgs) -> Result<()> {
    magsim_msgs::atomic::check_writable(&args.out)?;
    let method: Method = args.method.parse()?;
    // A settings file for another method than the one run would be ignored.
    for (flag, given, for_method) in [
        ("--roslac-config", &args.roslac_config, Method::Roslac),
        ("--pf-config", &args.pf_config, Method::Pf),
        ("--rbpf-config", &args.rbpf_config, Method::Rbpf),
    ] {
        if let Some(path) = given.as_ref().filter(|_| method != for_method) {
            anyhow::bail!(
                "{}: {flag} sets {for_method}'s settings, but the method is {method}",
                path.display()
            );
        }
    }
    let config = SessionConfig {
        method,
        seed: args.seed,
        roslac: match &args.roslac_config {
            Some(path) => estimator::roslac::RoslacConfig::from_file(path)?,
            None => Default::default(),
        },
        pf: match &args.pf_config {
            Some(path) => estimator::particles::ParticleConfig::from_file(path)?,
            None => Default::default(),
        },
        rbpf: match &args.rbpf_config {
            Some(path) => estimator::rbpf::RbpfConfig::from_file(path)?,
            None => Default::default(),
        },
        read: args.read.options()?,
        start_noise: estimator::session::StartNoise {
            offset: match &args.start_offset {
                Some(text) => start_offset(text)?,
                None => Default::default(),
            },
            ..Default::default()
        },
        ..Default::default()
    };
    let outcome = estimate_files(&args.log, &args.map, args.precalibration.as_deref(), config)?;
    crate::warn_about_input(&args.log, &outcome.input);
    for w in &outcome.run.warnings {
        eprintln!(
            "magsim: warning: {}: {}: {w}",
            args.log.display(),
            outcome.method
        );
    }
    write_estimate_log(
        &args.out,
        &outcome,
        &Provenance {
            log: &args.log,
            map: &args.map,
            precalibration: args.precalibration.as_deref(),
        },
    )?;
    let (mean, p99) = estimator::score::mean_p99(&outcome.run.frame_ms);
    eprintln!(
        "wrote {}: {} frames by {}, {mean:.3} ms per frame (p99 {p99:.3}), {} skipped readings",
        args.out.display(),
        outcome.run.estimates.len(),
        outcome.method,
        outcome.run.skipped_readings
    );
    Ok(())
}

/// `--start-offset DX,DY,DYAW_DEG`: three finite numbers, the yaw in degrees.
fn start_offset(text: &str) -> anyhow::Result<estimator::localizer::Planar> {
    let values: Vec<f64> = text
        .split(',')
        .filter_map(|v| v.trim().parse::<f64>().ok())
        .filter(|v| v.is_finite())
        .collect();
    match (values.as_slice(), text.split(',').count()) {
        (&[x, y, yaw_deg], 3) => Ok(estimator::localizer::Planar::new(
            x,
            y,
            yaw_deg.to_radians(),
        )),
        _ => anyhow::bail!(
            "--start-offset {text:?}: expected DX,DY,DYAW_DEG (three finite numbers: m, m, degrees)"
        ),
    }
}
