//! `magsim calibrate`: offline pre-calibration (the paper's "p-cal",
//! `estimator::calib`), written in the calibration file format.

use anyhow::Result;

use crate::args::CalibrateArgs;

pub fn run(args: CalibrateArgs) -> Result<()> {
    magsim_msgs::atomic::check_writable(&args.out)?;
    let map = estimator::map::GridMap::read(&args.map)?;
    let (calibration, frames) = estimator::calib::precalibrate(&args.log, &map, args.seed)?;
    magsim_msgs::calibration::write_file(
        &args.out,
        calibration.iter().map(|(f, c)| (f.as_str(), c)),
    )?;
    eprintln!(
        "wrote {}: θ of {} sensors from {frames} frames",
        args.out.display(),
        calibration.len()
    );
    Ok(())
}
