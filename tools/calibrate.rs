//! `magsim calibrate`: offline pre-calibration (the paper's "p-cal",
//! `estimator::calib`), written in the calibration file format.

use anyhow::Result;

use crate::args::CalibrateArgs;

pub fn run(args: CalibrateArgs) -> Result<()> {
    magsim_msgs::atomic::check_writable(&args.out)?;
    let map = estimator::map::GridMap::read(&args.map)?;
    let p = estimator::calib::precalibrate(&args.log, &map, args.seed)?;
    magsim_msgs::calibration::write_file(
        &args.out,
        p.calibration.iter().map(|(f, c)| (f.as_str(), c)),
    )?;
    // The noise p-cal read from the readings, so that a user sees what it assumed
    // (a real sensor's is rarely its datasheet's).
    let axes = p.noise_ut.iter().flat_map(|v| v.iter().copied());
    let (low, high) = axes.fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(v), h.max(v)));
    eprintln!(
        "wrote {}: θ of {} sensors from {} frames; reading noise σ {low:.3}–{high:.3} µT per axis, read from the readings",
        args.out.display(),
        p.calibration.len(),
        p.frames
    );
    Ok(())
}
