//! `magsim map --survey`: samples, lines kept and held out, hyperparameters,
//! the map, and its validation.
//!
//! The map returned and written is made from every kept line, so it uses all the
//! data the user gave it; `--validate LOG` and thinned lines test that map itself,
//! and only a hold-out makes a second map, from the training lines alone.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::fit::fit;
use super::model::{regress_fitted, Hyper, MapModel};
use super::validate::{detect_lines, evaluate, Metrics, Residual};
use super::{regress, survey_samples, GpConfig};
use crate::error::{Error, Result};
use crate::map::GridMap;

/// What to build and how to validate it.
#[derive(Clone, Debug)]
pub struct MapJob {
    pub model: MapModel,
    pub resolution_m: f64,
    pub heights_m: Vec<f64>,
    /// Seed of the LiDAR-like pose noise and of the fit's window sample.
    pub seed: u64,
    /// Hold out every K-th survey line (0: none).
    pub holdout_every: usize,
    /// Thin the survey to every N-th parallel line (1: all).
    pub lines_every: usize,
    /// Validate against this log instead of held-out lines.
    pub validate: Option<PathBuf>,
    /// How the survey and the validation log are read (stamps, input profile).
    pub read: crate::log::ReadOptions,
}

/// A validation's result.
pub struct Validation {
    /// What was compared (held-out lines or the log).
    pub against: String,
    pub metrics: Metrics,
    pub residuals: Vec<Residual>,
}

/// The map and what went into it.
pub struct MapOutcome {
    pub map: GridMap,
    pub hyper: Hyper,
    /// One line per step, for the user.
    pub report: Vec<String>,
    pub validation: Option<Validation>,
    /// For the map file's metadata.
    pub metadata: BTreeMap<String, String>,
    /// Time to make the final map (fit and regression; not reading, not validation), s.
    pub map_s: f64,
}

/// Today's model's settings as hyperparameters (σ_f is its largest).
fn fixed_hyper(config: &GpConfig) -> Hyper {
    Hyper {
        length_m: config.length_m,
        sigma_f_ut: config.sigma_f_ut,
        sigma_n_ut: config.sigma_n_ut,
        sigma_mean_ut: 0.0,
    }
}

/// Fit (unless `se-fixed`) and regress one map.
pub fn make_map(
    model: MapModel,
    positions: &[Vector3<f64>],
    fields: &[Vector3<f64>],
    resolution_m: f64,
    heights_m: &[f64],
    seed: u64,
) -> (GridMap, Hyper, String) {
    let config = GpConfig::default();
    if model == MapModel::SeFixed {
        let map = regress(positions, fields, resolution_m, heights_m, &config);
        return (map, fixed_hyper(&config), "fixed hyperparameters".into());
    }
    let started = std::time::Instant::now();
    let f = fit(model, positions, fields, config.block_m, seed);
    let fit_s = started.elapsed().as_secs_f64();
    let h = f.hyper;
    let mut note = format!(
        "fitted ℓ {:.3} m, σ_f {:.3} µT, σ_n {:.3} µT (σ_mean {:.3} µT) on {} windows, {} evaluations, log ML {:.1}, in {fit_s:.1} s",
        h.length_m, h.sigma_f_ut, h.sigma_n_ut, h.sigma_mean_ut, f.windows, f.evaluations, f.objective
    );
    let started = std::time::Instant::now();
    let map = regress_fitted(
        model,
        &h,
        positions,
        fields,
        resolution_m,
        heights_m,
        &config,
    );
    note += &format!("; regression {:.1} s", started.elapsed().as_secs_f64());
    (map, h, note)
}

/// Pick samples by a predicate on their index.
fn pick(
    positions: &[Vector3<f64>],
    fields: &[Vector3<f64>],
    keep: impl Fn(usize) -> bool,
) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    (0..positions.len())
        .filter(|&k| keep(k))
        .map(|k| (positions[k], fields[k]))
        .unzip()
}

/// Build a map from `survey` as `job` says.
pub fn build(survey: &Path, job: &MapJob) -> Result<MapOutcome> {
    let config = GpConfig::default();
    let s = survey_samples(survey, &config, job.seed, &job.read)?;
    let mut report = vec![s.report.clone()];
    let lines = detect_lines(&s.track);
    let keep = lines.keep_every(job.lines_every);
    let kept_lines: Vec<usize> = (0..lines.count).filter(|&l| keep[l]).collect();
    report.push(format!(
        "{} survey lines (pitch {:.2} m); {} kept{}",
        lines.count,
        lines.pitch_m,
        kept_lines.len(),
        if job.lines_every > 1 {
            format!(
                " (every {}: pitch {:.2} m)",
                job.lines_every,
                lines.pitch_m * job.lines_every as f64
            )
        } else {
            String::new()
        }
    ));
    let line_of = |k: usize| lines.of_frame[s.frame_of[k]];
    let kept = |k: usize| line_of(k).is_none_or(|l| keep[l]);
    let (positions, fields) = pick(&s.positions, &s.fields, kept);
    if positions.is_empty() {
        return Err(Error::Missing {
            path: survey.into(),
            what: "no survey readings left after thinning the lines".into(),
        });
    }
    // A second log to validate against is read first, so a bad one fails before
    // any regression.
    let other = match &job.validate {
        Some(log) => {
            let exact = GpConfig {
                pose_sigma_m: 0.0,
                pose_sigma_rad: 0.0,
                ..config
            };
            Some((log, survey_samples(log, &exact, job.seed, &job.read)?))
        }
        None => None,
    };
    let started = std::time::Instant::now();
    let (map, hyper, note) = make_map(
        job.model,
        &positions,
        &fields,
        job.resolution_m,
        &job.heights_m,
        job.seed,
    );
    let map_s = started.elapsed().as_secs_f64();
    let validation = if let Some((log, v)) = &other {
        // Another log tests the final map itself (made from every kept line).
        let (metrics, residuals) = evaluate(&map, hyper.sigma_n_ut, &v.positions, &v.fields);
        Some(Validation {
            against: format!("{} (calibrated readings at its true poses)", log.display()),
            metrics,
            residuals,
        })
    } else if job.lines_every > 1 && kept_lines.len() < lines.count {
        // The lines thinned away are the natural test: they lie between the kept
        // ones, where the final map of the thinner survey must interpolate.
        let dropped = |k: usize| line_of(k).is_some_and(|l| !keep[l]);
        let (test_p, test_b) = pick(&s.positions, &s.fields, dropped);
        let (metrics, residuals) = evaluate(&map, hyper.sigma_n_ut, &test_p, &test_b);
        Some(Validation {
            against: format!(
                "the {} lines thinned away (between the kept ones)",
                lines.count - kept_lines.len()
            ),
            metrics,
            residuals,
        })
    } else if job.holdout_every > 0 && kept_lines.len() >= 2 {
        // Held-out lines need a first map made without them.
        let k = job.holdout_every;
        let held: Vec<bool> = {
            let mut held = vec![false; lines.count];
            for (i, &l) in kept_lines.iter().enumerate() {
                held[l] = (i + 1) % k == 0;
            }
            held
        };
        let is_held = |k: usize| line_of(k).is_some_and(|l| held[l]);
        let (train_p, train_b) = pick(&s.positions, &s.fields, |k| kept(k) && !is_held(k));
        let (test_p, test_b) = pick(&s.positions, &s.fields, |k| kept(k) && is_held(k));
        let (held_map, h, _) = make_map(
            job.model,
            &train_p,
            &train_b,
            job.resolution_m,
            &job.heights_m,
            job.seed,
        );
        let (metrics, residuals) = evaluate(&held_map, h.sigma_n_ut, &test_p, &test_b);
        Some(Validation {
            against: format!(
                "{} held-out lines (every {k}-th kept line; map made from the other {})",
                held.iter().filter(|&&h| h).count(),
                kept_lines.len() - held.iter().filter(|&&h| h).count()
            ),
            metrics,
            residuals,
        })
    } else {
        None
    };
    report.push(format!(
        "model {}: {note}; map from all {} kept samples in {map_s:.1} s",
        job.model,
        positions.len()
    ));
    let mut metadata = hyper.metadata(job.model);
    metadata.insert("survey_lines_every".into(), job.lines_every.to_string());
    if let Some(v) = &validation {
        let m = &v.metrics;
        metadata.insert("validation".into(), v.against.clone());
        metadata.insert(
            "validation_rmse_ut".into(),
            format!(
                "{:.4},{:.4},{:.4}",
                m.rmse_ut[0], m.rmse_ut[1], m.rmse_ut[2]
            ),
        );
        metadata.insert(
            "validation_rmse_norm_ut".into(),
            format!("{:.4}", m.rmse_norm_ut),
        );
        metadata.insert(
            "validation_within_1_2_sigma".into(),
            format!("{:.4},{:.4}", m.within_1sigma, m.within_2sigma),
        );
    }
    Ok(MapOutcome {
        map,
        hyper,
        report,
        validation,
        metadata,
        map_s,
    })
}
