//! `magsim estimate`: run a localizer over a log and write the estimate log
//! (`estimator::session` runs it, `estimator::output` writes it).

use anyhow::Result;
use estimator::output::{write_estimate_log, Provenance};
use estimator::session::{estimate_files, SessionConfig};

use crate::args::EstimateArgs;

pub fn run(args: EstimateArgs) -> Result<()> {
    magsim_msgs::atomic::check_writable(&args.out)?;
    let config = SessionConfig {
        method: args.method.parse()?,
        seed: args.seed,
        roslac: match &args.roslac_config {
            Some(path) => estimator::roslac::RoslacConfig::from_file(path)?,
            None => Default::default(),
        },
        read: args.read.options()?,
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
