//! `magsim compare`: every method on raw and pre-calibrated readings over seeds,
//! the paper's Tables I and II (`lab::compare`).

use anyhow::{Context, Result};
use lab::recipe::{Recipe, Scene};

use crate::args::CompareArgs;

pub fn run(args: CompareArgs) -> Result<()> {
    anyhow::ensure!(
        (1..=1000).contains(&args.seeds),
        "--seeds must be between 1 and 1000, got {}",
        args.seeds
    );
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d}"
        );
    }
    for out in [&args.json, &args.csv].into_iter().flatten() {
        magsim_msgs::atomic::check_writable(out)?;
    }
    if let Some(suite) = &args.suite {
        return crate::suite::run(suite, &args);
    }
    // A profile's world and realism, --world over its world.
    let profile = match &args.profile {
        Some(path) => sim::profile::Profile::from_file(path)?,
        None => Default::default(),
    }
    .under(sim::profile::Profile {
        world: args.world.clone(),
        ..Default::default()
    });
    let scene = Scene::load(profile.world.as_deref(), None)?;
    scene.world.survey_route()?;
    let mut recipe = Recipe::default().with_profile(&profile, &scene.robot)?;
    recipe.map.source = args.map_model;
    let temporary = args.work_dir.is_none();
    let dir = args.work_dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("magsim-compare-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let result = lab::compare::compare(&scene, &recipe, args.seeds, args.duration, &dir, &|line| {
        eprintln!("{line}")
    });
    if temporary {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let rows = result?;
    out!("{}", args.map_model.tables_note().unwrap_or_default());
    out!(
        "{}",
        lab::compare::tables(&rows, &scene.world.name, rayon::current_num_threads())
    );
    if let Some(path) = &args.json {
        magsim_msgs::atomic::write_atomic(path, lab::compare::rows_json(&rows).as_bytes())?;
    }
    if let Some(path) = &args.csv {
        magsim_msgs::atomic::write_atomic(path, lab::compare::rows_csv(&rows).as_bytes())?;
    }
    Ok(())
}
