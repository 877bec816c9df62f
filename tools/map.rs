//! `magsim map`: a magnetic grid map, from a survey log (`estimator::gp`) or from
//! the true field (`lab::truth_map`).

use std::collections::BTreeMap;

use anyhow::{bail, Context, Result};
use lab::recipe::{MapSettings, Recipe};

use crate::args::MapArgs;

pub fn run(args: MapArgs) -> Result<()> {
    anyhow::ensure!(
        args.resolution > 0.0 && args.resolution.is_finite() && args.resolution <= 5.0,
        "--resolution must be in (0, 5] m, got {}",
        args.resolution
    );
    magsim_msgs::atomic::check_writable(&args.out)?;
    let settings = MapSettings {
        resolution_m: args.resolution,
        pose_seed: args.seed,
        ..Default::default()
    };
    let mut meta = BTreeMap::new();
    let map = if args.truth {
        let (world, _) = sim::world::World::load(args.world.as_deref())?;
        meta.insert("world".into(), world.name.clone());
        lab::truth_map::truth_map(&world, &settings)
    } else if let Some(survey) = &args.survey {
        let started = std::time::Instant::now();
        let recipe = Recipe {
            map: settings,
            ..Default::default()
        };
        let (map, report) = recipe
            .survey_map(survey)
            .with_context(|| format!("mapping {}", survey.display()))?;
        eprintln!("{report} in {:.1} s", started.elapsed().as_secs_f64());
        meta.insert("survey".into(), survey.display().to_string());
        map
    } else {
        bail!("give --survey FILE or --truth [--world FILE]");
    };
    map.write(&args.out, meta)?;
    eprintln!(
        "wrote {}: {} × {} nodes at {} m, {} layers ({})",
        args.out.display(),
        map.nx,
        map.ny,
        map.resolution_m,
        map.heights_m.len(),
        map.source
    );
    Ok(())
}
