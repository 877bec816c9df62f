//! `magsim map --report`: the map's |B| and σ at the layer nearest the sensors'
//! height, and the held-out residuals (|B_map − B_reading| averaged per node cell).

use std::path::{Path, PathBuf};

use anyhow::Result;
use estimator::gp::pipeline::MapOutcome;
use lab::plot::{heat_map, Grid, Scale};

/// The three picture paths of `--report R`.
fn paths(r: &Path) -> [PathBuf; 3] {
    if r.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
        let stem = r
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        let dir = r.parent().unwrap_or(Path::new(""));
        [
            r.to_path_buf(),
            dir.join(format!("{stem}-sigma.png")),
            dir.join(format!("{stem}-residuals.png")),
        ]
    } else {
        [
            r.join("map_norm.png"),
            r.join("map_sigma.png"),
            r.join("map_residuals.png"),
        ]
    }
}

/// Refuse a report path that cannot be written before any work is done.
pub fn check(r: &Path) -> Result<()> {
    if r.extension().is_none() {
        std::fs::create_dir_all(r).map_err(|e| anyhow::anyhow!("--report {}: {e}", r.display()))?;
    }
    for p in paths(r) {
        magsim_msgs::atomic::check_writable(&p)?;
    }
    Ok(())
}

/// Layer nearest 0.2 m (a ground robot's sensors); the map's first otherwise.
fn layer(heights_m: &[f64]) -> usize {
    (0..heights_m.len())
        .min_by(|&a, &b| {
            (heights_m[a] - 0.2)
                .abs()
                .total_cmp(&(heights_m[b] - 0.2).abs())
        })
        .unwrap_or(0)
}

pub fn draw(r: &Path, outcome: &MapOutcome) -> Result<()> {
    let map = &outcome.map;
    let [norm_path, sigma_path, residual_path] = paths(r);
    let (nx, ny) = (map.nx, map.ny);
    let iz = layer(&map.heights_m);
    let at = |k: usize| (iz * ny) * nx + k;
    let norm: Vec<f64> = (0..nx * ny)
        .map(|k| {
            map.values_ut[at(k)]
                .iter()
                .map(|c| c * c)
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    // Centre the cells on the nodes.
    let origin = [
        map.origin_m[0] - map.resolution_m / 2.0,
        map.origin_m[1] - map.resolution_m / 2.0,
    ];
    let grid = |values: &[f64]| -> Vec<f64> { values.to_vec() };
    let range = |v: &[f64]| {
        let f = v.iter().copied().filter(|x| x.is_finite());
        let (lo, hi) = f.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
        if lo < hi {
            (lo, hi)
        } else {
            (lo - 1.0, lo + 1.0)
        }
    };
    let title = |what: &str| {
        format!(
            "{what} (model {}, z = {:.2} m)",
            outcome.metadata.get("model").map_or("", |s| s.as_str()),
            map.heights_m[iz]
        )
    };
    let (lo, hi) = range(&norm);
    let values = grid(&norm);
    heat_map(
        &norm_path,
        &title("Map |B|"),
        &Grid {
            origin,
            step: map.resolution_m,
            nx,
            ny,
            values: &values,
        },
        Scale::Linear { min: lo, max: hi },
        "|B| (µT)",
        &[],
        &[],
    )?;
    let sigma: Vec<f64> = match &map.sigma_ut {
        Some(s) => (0..nx * ny).map(|k| s[at(k)]).collect(),
        None => vec![0.0; nx * ny],
    };
    let (lo, hi) = range(&sigma);
    heat_map(
        &sigma_path,
        &title("Map σ"),
        &Grid {
            origin,
            step: map.resolution_m,
            nx,
            ny,
            values: &sigma,
        },
        Scale::Log10 {
            min: lo.max(1e-3),
            max: hi.max(lo.max(1e-3) * 10.0),
        },
        "σ (µT)",
        &[],
        &[],
    )?;
    let (mut sum, mut count) = (vec![0.0; nx * ny], vec![0.0; nx * ny]);
    if let Some(v) = &outcome.validation {
        for (p, e) in &v.residuals {
            let ix = ((p.x - origin[0]) / map.resolution_m).floor();
            let iy = ((p.y - origin[1]) / map.resolution_m).floor();
            if ix >= 0.0 && iy >= 0.0 && (ix as usize) < nx && (iy as usize) < ny {
                let k = iy as usize * nx + ix as usize;
                sum[k] += e.norm();
                count[k] += 1.0;
            }
        }
    }
    let residual: Vec<f64> = sum
        .iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0.0 { s / c } else { f64::NAN })
        .collect();
    let (lo, hi) = range(&residual);
    heat_map(
        &residual_path,
        &title("Held-out |B_map − B_reading|"),
        &Grid {
            origin,
            step: map.resolution_m,
            nx,
            ny,
            values: &residual,
        },
        Scale::Linear {
            min: 0.0_f64.min(lo),
            max: hi.max(1e-3),
        },
        "error (µT)",
        &[],
        &[],
    )?;
    eprintln!(
        "pictures: {}, {}, {}",
        norm_path.display(),
        sigma_path.display(),
        residual_path.display()
    );
    Ok(())
}
