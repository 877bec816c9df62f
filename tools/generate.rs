//! `magsim generate`: one run as an MCAP log.

use anyhow::{Context, Result};

use crate::args::GenerateArgs;

pub fn run(args: GenerateArgs) -> Result<()> {
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d}"
        );
    }
    anyhow::ensure!(
        args.noise_ut.is_finite() && args.noise_ut >= 0.0,
        "--noise-ut must be a finite σ ≥ 0 µT, got {}",
        args.noise_ut
    );
    check_output(&args.out)?;
    let (world, world_text) = load_world(args.world.as_deref())?;
    let robot = match &args.robot {
        Some(path) => sim::robot::Robot::from_file(path)?,
        None => sim::robot::Robot::scout_mini(),
    };
    let config = sim::run::RunConfig {
        route: args.route.clone(),
        seed: args.seed,
        duration_s: args.duration,
        distortion: args
            .distortion
            .parse()
            .unwrap_or(sim::sensors::DistortionSpec::Default),
        noise_ut: args.noise_ut,
        ..Default::default()
    };
    // Resolve the route early so a typo fails before any work.
    match &config.route {
        Some(name) => world.route(name).map(|_| ())?,
        None => world.default_route().map(|_| ())?,
    }
    let bar = crate::progress::simulated_seconds("generate", args.quiet);
    let started = std::time::Instant::now();
    let summary = sim::run::generate(
        &world,
        &world_text,
        &robot,
        &config,
        &args.out,
        &mut |t, total| {
            bar.set_length(total.ceil() as u64);
            bar.set_position(t.floor() as u64);
        },
    )?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "wrote {}: route '{}', {:.1} s simulated ({:.0}× real time), {:.1} m driven, {} messages, {} dipoles; odometry drift {:.2} m per 100 m{}",
        args.out.display(),
        summary.route,
        summary.duration_s,
        summary.duration_s / wall.max(1e-9),
        summary.distance_m,
        summary.messages,
        summary.dipoles,
        summary.odom_error_per_100m,
        if summary.contact_steps > 0 { format!("; WARNING: the robot touched obstacles in {} steps", summary.contact_steps) } else { String::new() },
    );
    Ok(())
}

/// Fail before any work if the output cannot be written (its folder missing or
/// read-only), naming the file.
pub fn check_output(out: &std::path::Path) -> Result<()> {
    let dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    anyhow::ensure!(
        dir.is_dir(),
        "cannot write {}: folder {} does not exist",
        out.display(),
        dir.display()
    );
    anyhow::ensure!(
        !out.is_dir(),
        "cannot write {}: it is a folder",
        out.display()
    );
    let probe = sim::log::temporary_path(out);
    std::fs::File::create(&probe).with_context(|| format!("cannot write {}", out.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// A world file, or the embedded warehouse; with its text for the log's attachment.
pub fn load_world(path: Option<&std::path::Path>) -> Result<(sim::world::World, String)> {
    match path {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read world file {}", path.display()))?;
            let world = sim::world::World::from_str(&text).map_err(|e| e.in_file(path))?;
            Ok((world, text))
        }
        None => Ok((
            sim::world::World::warehouse(),
            sim::world::WAREHOUSE_TOML.to_string(),
        )),
    }
}
