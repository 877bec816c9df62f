//! `magsim calibrate`: offline pre-calibration (the paper's "p-cal").

use anyhow::{Context, Result};

use crate::args::CalibrateArgs;

pub fn run(args: CalibrateArgs) -> Result<()> {
    crate::generate::check_output(&args.out)?;
    let map = estimator::map::GridMap::read(&args.map)?;
    let (calibration, frames) = estimator::calib::precalibrate(&args.log, &map, args.seed)?;
    write(&args.out, &calibration)?;
    eprintln!(
        "wrote {}: θ of {} sensors from {frames} frames",
        args.out.display(),
        calibration.len()
    );
    Ok(())
}

/// Write θ in the `--distortion FILE` format (temporary name, then renamed).
pub fn write(
    path: &std::path::Path,
    calibration: &[estimator::localizer::Calibration],
) -> Result<()> {
    let distortions = calibration
        .iter()
        .map(|c| sim::sensors::Distortion::new(c.c, c.b_ut))
        .collect::<Result<Vec<_>, _>>()
        .context("the estimated calibration is singular")?;
    let tmp = sim::log::temporary_path(path);
    std::fs::write(&tmp, sim::sensors::distortion_file_text(&distortions))
        .with_context(|| format!("cannot write {}", path.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// Read a calibration file for `n` sensors.
pub fn read(path: &std::path::Path, n: usize) -> Result<Vec<estimator::localizer::Calibration>> {
    Ok(sim::sensors::read_distortion_file(path, n)?
        .into_iter()
        .map(|d| estimator::localizer::Calibration {
            c: d.c,
            b_ut: d.b_ut,
        })
        .collect())
}
