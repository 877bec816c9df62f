//! `magsim import csv`: CSV tables as a log in magsim's contract (`lab::import`).

use anyhow::Result;

use crate::args::{ImportArgs, ImportCommand};

pub fn run(args: ImportArgs) -> Result<()> {
    let ImportCommand::Csv(a) = args.command;
    let import = lab::import::CsvImport {
        synthetic_odometry: a
            .synthetic_odometry
            .as_deref()
            .map(str::parse)
            .transpose()?,
        readings: a.readings,
        poses: a.poses,
        odometry: a.odometry,
        sensors: a.sensors,
        out: a.out,
    };
    let done = lab::import::import_csv(&import)?;
    eprintln!(
        "wrote {}: {} readings from {} sensors ({} rotated from the map frame), {} poses, {} odometry poses ({})",
        import.out.display(),
        done.readings,
        done.sensors,
        done.rotated_from_map,
        done.poses,
        done.odometry,
        if done.synthetic_odometry {
            "synthetic"
        } else {
            "from the CSV"
        }
    );
    Ok(())
}
