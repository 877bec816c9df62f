//! A large floor's map: 100 m × 100 m surveyed at 1 m pitch (the issue's
//! ≤ 60 s on 2 cores), on a synthetic survey so no log is needed: a boustrophedon
//! of lines along x, a frame every 5 cm, four sensors across the robot (±0.05,
//! ±0.14 m at 0.2 m, the Scout Mini's front row), the Earth's field plus
//! seeded dipoles, one per square metre, 0.3–1 m under the floor, reading noise 0.2 µT. Runs each model
//! once (no criterion statistics: one run is a minute) and prints the wall time
//! and the process's peak resident memory.
//!
//! `cargo bench --bench map_floor [-- se|curl-free|se-fixed] [-- SIZE_M]`

use estimator::gp::model::MapModel;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let models: Vec<MapModel> = match args.iter().find_map(|a| a.parse().ok()) {
        Some(m) => vec![m],
        None => vec![MapModel::Se, MapModel::CurlFree],
    };
    let size_m: f64 = args.iter().find_map(|a| a.parse().ok()).unwrap_or(100.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    // One dipole per square metre, jittered off a 1 m grid, 0.3–1 m under the
    // floor, moments up to 3 A m² per axis: a field whose anomaly varies over
    // decimetres to metres with a spread of a few µT, like a reinforced floor's.
    let cells = size_m as usize + 6;
    let dipoles: Vec<(Vector3<f64>, Vector3<f64>)> = (0..cells * cells)
        .map(|k| {
            let (i, j) = ((k % cells) as f64 - 3.0, (k / cells) as f64 - 3.0);
            let at = Vector3::new(
                i + rng.random_range(0.0..1.0),
                j + rng.random_range(0.0..1.0),
                -rng.random_range(0.3..1.0),
            );
            let m = Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0));
            (at, m)
        })
        .collect();
    // Sources within 4 m (their field there is under 0.005 µT each).
    let field = |p: &Vector3<f64>| -> Vector3<f64> {
        let mut b = Vector3::new(0.0, 20.0, -42.0);
        let (ci, cj) = (p.x.floor() as i64 + 3, p.y.floor() as i64 + 3);
        for j in (cj - 4).max(0)..=(cj + 4).min(cells as i64 - 1) {
            for i in (ci - 4).max(0)..=(ci + 4).min(cells as i64 - 1) {
                let (at, m) = &dipoles[j as usize * cells + i as usize];
                let r = p - at;
                let d2 = r.norm_squared();
                let d = d2.sqrt();
                let u = r / d;
                b += (u * (3.0 * m.dot(&u)) - m) * (0.1 / (d2 * d));
            }
        }
        b
    };
    let noise = rand_distr::Normal::new(0.0, 0.2).unwrap();
    let (mut positions, mut fields) = (Vec::new(), Vec::new());
    let steps = (size_m / 0.05) as usize;
    for l in 0..=(size_m as usize) {
        for s in 0..=steps {
            let x = s as f64 * 0.05;
            for off in [-0.14, -0.05, 0.05, 0.14] {
                let p = Vector3::new(x, l as f64 + off, 0.2);
                positions.push(p);
                fields.push(field(&p) + Vector3::from_fn(|_, _| rng.sample(noise)));
            }
        }
    }
    let mean = fields.iter().sum::<Vector3<f64>>() / fields.len() as f64;
    let spread = (fields
        .iter()
        .map(|b| (b - mean).norm_squared())
        .sum::<f64>()
        / (3 * fields.len()) as f64)
        .sqrt();
    println!(
        "{size_m} m × {size_m} m at 1 m pitch: {} samples, field spread {spread:.2} µT per component",
        positions.len()
    );
    // Points halfway between lines, where the map must interpolate, to say the
    // map is a map and not just fast.
    let between: Vec<Vector3<f64>> = (0..2000)
        .map(|_| {
            Vector3::new(
                rng.random_range(1.0..size_m - 1.0),
                rng.random_range(1..size_m as usize - 1) as f64 + 0.5,
                0.2,
            )
        })
        .collect();
    for model in models {
        let started = std::time::Instant::now();
        let (map, h, note) =
            estimator::gp::pipeline::make_map(model, &positions, &fields, 0.1, &[0.1, 0.2, 0.3], 1);
        println!(
            "{model}: {:.1} s, {} × {} × {} nodes, peak RSS {:.0} MB ({note}; ℓ {:.3} m)",
            started.elapsed().as_secs_f64(),
            map.nx,
            map.ny,
            map.heights_m.len(),
            peak_rss_mb(),
            h.length_m
        );
        let rmse = (between
            .iter()
            .map(|p| (map.sample_at([p.x, p.y, p.z]).b_ut - field(p)).norm_squared())
            .sum::<f64>()
            / (3 * between.len()) as f64)
            .sqrt();
        println!("{model}: RMSE halfway between lines {rmse:.2} µT per component");
    }
}
