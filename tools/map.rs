//! `magsim map`: a magnetic grid map, from a survey log (`estimator::gp`) or from
//! the true field (`lab::truth_map`).

use std::collections::BTreeMap;

use anyhow::{bail, Context, Result};
use estimator::gp::pipeline::{build, MapJob};
use lab::recipe::MapSettings;

use crate::args::MapArgs;

mod report;

pub fn run(args: MapArgs) -> Result<()> {
    anyhow::ensure!(
        args.resolution > 0.0 && args.resolution.is_finite() && args.resolution <= 5.0,
        "--resolution must be in (0, 5] m, got {}",
        args.resolution
    );
    anyhow::ensure!(
        args.survey_lines_every >= 1,
        "--survey-lines-every must be at least 1"
    );
    magsim_msgs::atomic::check_writable(&args.out)?;
    if let Some(r) = &args.report {
        report::check(r)?;
    }
    let settings = MapSettings {
        resolution_m: args.resolution,
        pose_seed: args.seed,
        source: lab::recipe::MapSource::Survey(args.model),
        ..Default::default()
    };
    let mut meta = BTreeMap::new();
    let map = if args.truth {
        let (world, _) = sim::world::World::load(args.world.as_deref())?;
        meta.insert("world".into(), world.name.clone());
        lab::truth_map::truth_map(&world, &settings)
    } else if let Some(survey) = &args.survey {
        let started = std::time::Instant::now();
        let job = MapJob {
            holdout_every: args.holdout_lines,
            lines_every: args.survey_lines_every,
            validate: args.validate.clone(),
            read: args.read.options()?,
            ..settings.survey_job()?
        };
        let outcome =
            build(survey, &job).with_context(|| format!("mapping {}", survey.display()))?;
        for line in &outcome.report {
            eprintln!("{line}");
        }
        if let Some(v) = &outcome.validation {
            outln!("validation against {}", v.against);
            outln!("{}", v.metrics);
        }
        outln!(
            "hyperparameters ({}): length_m {:.4} sigma_f_ut {:.4} sigma_n_ut {:.4} sigma_mean_ut {:.4}",
            args.model,
            outcome.hyper.length_m,
            outcome.hyper.sigma_f_ut,
            outcome.hyper.sigma_n_ut,
            outcome.hyper.sigma_mean_ut
        );
        eprintln!(
            "map in {:.1} s ({:.1} s in all)",
            outcome.map_s,
            started.elapsed().as_secs_f64()
        );
        if let Some(r) = &args.report {
            report::draw(r, &outcome)?;
        }
        meta.extend(outcome.metadata);
        meta.insert("survey".into(), survey.display().to_string());
        outcome.map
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
