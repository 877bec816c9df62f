//! `magsim demo`: the whole pipeline with pictures (`lab::demo`).

use anyhow::Result;
use lab::demo::DemoSettings;
use lab::recipe::Scene;

use crate::args::DemoArgs;

pub fn run(args: DemoArgs) -> Result<()> {
    let scene = Scene::load(args.world.as_deref(), None)?;
    let settings = DemoSettings {
        out: args.out.clone(),
        seed: args.seed,
        duration_s: args.duration,
    };
    let report = lab::demo::run(&scene, &settings, &|line| eprintln!("{line}"))?;
    outln!();
    out!("{}", report.tables);
    outln!();
    eprintln!();
    eprintln!(
        "demo finished in {:.0} s. Everything is in {}:",
        report.seconds,
        args.out.display()
    );
    for (file, what) in [
        ("logs/survey.mcap, map.mcap", "the survey and its GP map"),
        (
            "logs/calibration.mcap, pcal.toml",
            "the calibration drive and its p-cal",
        ),
        (
            "logs/run.mcap",
            "the run (raw readings, odometry, ground truth)",
        ),
        (
            "logs/estimate_<method>_<raw|pcal>.mcap",
            "each method's estimate log",
        ),
        (
            "report/trajectories.png",
            "the field map with the true and estimated paths",
        ),
        (
            "report/calibration.png",
            "RoSLAC's calibration error per sensor over time",
        ),
        ("report/error.png", "position error over time, every method"),
        (
            "report/localizability.png, route_information.png, calibration_excitation.png",
            "what the array can observe (magsim observability)",
        ),
        ("report/table.json", "the table above"),
        (
            "report/view.mcap + foxglove_layout.json",
            "open logs/run.mcap and report/view.mcap together in Foxglove, import the layout",
        ),
    ] {
        eprintln!("  {file}\n      {what}");
    }
    Ok(())
}
