//! `magsim generate`: one run as an MCAP log.

use anyhow::Result;

use crate::args::GenerateArgs;

pub fn run(args: GenerateArgs) -> Result<()> {
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d}"
        );
    }
    if let Some(n) = args.noise_ut {
        anyhow::ensure!(
            n.is_finite() && n >= 0.0,
            "--noise-ut must be a finite σ ≥ 0 µT, got {n}"
        );
    }
    // A profile fills what the flags leave unset.
    let profile = match &args.profile {
        Some(path) => sim::profile::Profile::from_file(path)?,
        None => Default::default(),
    }
    .under(sim::profile::Profile {
        sensor_model: args.sensor_model.clone(),
        robot_field: args.robot_field.clone(),
        world: args.world.clone(),
        distortion: args.distortion.clone(),
        noise_ut: args.noise_ut,
    });
    magsim_msgs::atomic::check_writable(&args.out)?;
    let timing = sim::timing::Timing::parse(&args.timing)?;
    // Recorder timing rewrites the ideal log: it is generated next to the output
    // first (the ideal bytes stay those of the same seed), under a hidden
    // temporary name that an interrupt removes.
    let ideal_out = match timing {
        sim::timing::Timing::Ideal => args.out.clone(),
        sim::timing::Timing::Recorder(_) => {
            let mut name = magsim_msgs::atomic::temporary_path(&args.out).into_os_string();
            name.push(".ideal-timing");
            name.into()
        }
    };
    let (world, world_text) = sim::world::World::load(profile.world.as_deref())?;
    let robot = match &args.robot {
        Some(path) => sim::robot::Robot::from_file(path)?,
        None => sim::robot::Robot::scout_mini(),
    };
    let mut config = sim::run::RunConfig {
        route: args.route.clone(),
        seed: args.seed,
        duration_s: args.duration,
        ..Default::default()
    };
    profile.apply(&mut config, &robot)?;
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
        &ideal_out,
        &mut |t, total| {
            bar.set_length(total.ceil() as u64);
            bar.set_position(t.floor() as u64);
        },
    )?;
    bar.finish_and_clear();
    if let sim::timing::Timing::Recorder(recorder) = &timing {
        magsim_msgs::atomic::register(&ideal_out);
        let retimed = sim::timing::retime(&ideal_out, &args.out, recorder, args.seed);
        std::fs::remove_file(&ideal_out).ok();
        magsim_msgs::atomic::unregister(&ideal_out);
        let r = retimed?;
        eprintln!(
            "recorder timing: {} messages, {} readings and {} odometry messages dropped",
            r.messages, r.dropped_readings, r.dropped_odometry
        );
    }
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
    if summary.mover_contact_steps > 0 {
        eprintln!(
            "WARNING: a mover struck the robot ({} steps in contact): the movers' routes and times cross the robot's",
            summary.mover_contact_steps
        );
    }
    Ok(())
}
