//! `magsim map`: a magnetic grid map, from a survey log or from the true field.

use std::collections::BTreeMap;

use anyhow::{bail, Context, Result};

use crate::args::MapArgs;

/// Sensor heights the map's layers bracket, m (the Scout Mini's sensors sit at 0.20).
const HEIGHTS_M: [f64; 3] = [0.1, 0.2, 0.3];

pub fn run(args: MapArgs) -> Result<()> {
    anyhow::ensure!(
        args.resolution > 0.0 && args.resolution.is_finite() && args.resolution <= 5.0,
        "--resolution must be in (0, 5] m, got {}",
        args.resolution
    );
    crate::generate::check_output(&args.out)?;
    let mut meta = BTreeMap::new();
    let map = if args.truth {
        let (world, _) = crate::generate::load_world(args.world.as_deref())?;
        let dipoles = sim::steel::world_dipoles(&world);
        let field = sim::steel::world_field(&world, &dipoles);
        let nx = (world.size_m[0] / args.resolution).floor() as usize + 1;
        let ny = (world.size_m[1] / args.resolution).floor() as usize + 1;
        meta.insert("world".into(), world.name.clone());
        estimator::map::GridMap::sample(
            [0.0, 0.0],
            args.resolution,
            nx,
            ny,
            HEIGHTS_M.to_vec(),
            "truth",
            |p| field.field(p).map(|b| b * 1e6),
        )
    } else if let Some(survey) = &args.survey {
        let started = std::time::Instant::now();
        let (map, report) =
            estimator::gp::map_from_survey(survey, args.resolution, &HEIGHTS_M, args.seed)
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
