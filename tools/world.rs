//! `magsim world generate|stats|plot` and `magsim stats --log`: procedural worlds
//! (`sim::worldgen`) and field statistics (`lab::field_stats`).

use anyhow::{Context, Result};
use sim::world::World;
use sim::worldgen::{Kind, Params};

use crate::args::{
    StatsArgs, WorldArgs, WorldCommand, WorldGenerateArgs, WorldPlotArgs, WorldStatsArgs,
};

pub fn run(args: WorldArgs) -> Result<()> {
    match args.command {
        WorldCommand::Generate(a) => generate(a),
        WorldCommand::Stats(a) => stats(a),
        WorldCommand::Plot(a) => plot(a),
    }
}

fn generate(args: WorldGenerateArgs) -> Result<()> {
    let params = Params {
        seed: args.seed,
        kind: args.kind.as_deref().map(str::parse::<Kind>).transpose()?,
        latitude_deg: args.latitude_deg,
        anomaly_ut: args.anomaly_ut,
        size_m: args.size_m.as_deref().map(parse_size).transpose()?,
        grain_m: args.grain_m,
    };
    params.check()?;
    magsim_msgs::atomic::check_writable(&args.out)?;
    let g = sim::worldgen::generate(&params)?;
    magsim_msgs::atomic::write_atomic(&args.out, g.text.as_bytes())?;
    eprintln!(
        "magsim: wrote {} ({}: {} m x {} m, |B| std {:.2} µT at {} m)",
        args.out.display(),
        g.world.name,
        g.world.size_m[0],
        g.world.size_m[1],
        g.anomaly_ut,
        g.world.magnetics.sensor_height_m
    );
    Ok(())
}

/// "X,Y" in metres.
fn parse_size(s: &str) -> Result<[f64; 2]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("--size-m must be X,Y in metres, e.g. 30,20; got '{s}'"))?;
    match v[..] {
        [x, y] => Ok([x, y]),
        _ => anyhow::bail!("--size-m must be X,Y in metres, e.g. 30,20; got '{s}'"),
    }
}

fn height(h: Option<f64>, world: &World) -> Result<f64> {
    let h = h.unwrap_or(world.magnetics.sensor_height_m);
    anyhow::ensure!(
        h.is_finite() && (-10.0..=100.0).contains(&h),
        "--height-m must be a height in [-10, 100] m, got {h}"
    );
    Ok(h)
}

fn stats(args: WorldStatsArgs) -> Result<()> {
    let paths: Vec<Option<&std::path::Path>> = if args.world.is_empty() {
        vec![None]
    } else {
        args.world.iter().map(|p| Some(p.as_path())).collect()
    };
    let mut rows = Vec::new();
    for path in paths {
        let (world, _) = World::load(path)?;
        rows.push(lab::field_stats::of_world(
            &world,
            height(args.height_m, &world)?,
        ));
    }
    if args.json {
        out!("{}", lab::field_stats::json(&rows));
    } else {
        out!("{}", lab::field_stats::table(&rows));
    }
    Ok(())
}

fn plot(args: WorldPlotArgs) -> Result<()> {
    let (world, _) = World::load(args.world.as_deref())?;
    let h = height(args.height_m, &world)?;
    magsim_msgs::atomic::check_writable(&args.out)?;
    lab::field_stats::world_png(&world, h, &args.out)
        .with_context(|| format!("cannot draw {}", args.out.display()))
}

pub fn stats_log(args: StatsArgs) -> Result<()> {
    let row = lab::field_stats::of_log(&args.log)?;
    if args.json {
        out!("{}", lab::field_stats::json(&[row]));
    } else {
        out!("{}", lab::field_stats::table(&[row]));
    }
    Ok(())
}
