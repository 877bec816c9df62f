//! `magsim export csv`: a log as the tables `magsim import csv` reads (`lab::export`).

use anyhow::Result;

use crate::args::{ExportArgs, ExportCommand};

pub fn run(args: ExportArgs) -> Result<()> {
    let ExportCommand::Csv(a) = args.command;
    let done = lab::export::export_csv(&a.log, &a.out_dir)?;
    eprintln!(
        "wrote {}: {} readings from {} sensors, {} poses, {} odometry poses",
        a.out_dir.display(),
        done.readings,
        done.sensors,
        done.poses,
        done.odometry
    );
    Ok(())
}
