//! Property tests of the fitted models on a known, analytic field: dipoles under
//! the floor (a source-free, curl-free field where the sensors are), surveyed by
//! synthetic lines, no log involved.

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use super::model::{curl_free_kernel, Hyper, MapModel};
use super::pipeline::make_map;
use super::validate::{detect_lines, evaluate};

/// Earth's field plus two dipoles 0.5–0.7 m under the sensors, µT.
fn dipole_field(p: &Vector3<f64>) -> Vector3<f64> {
    let mut b = Vector3::new(0.0, 20.0, -42.0);
    for (at, m) in [
        (Vector3::new(1.3, 1.6, -0.4), Vector3::new(3.0, -2.0, 6.0)),
        (Vector3::new(2.9, 2.4, -0.5), Vector3::new(-4.0, 1.0, -3.0)),
    ] {
        let r = p - at;
        let d = r.norm();
        let u = r / d;
        // µ0/4π = 1e-7 T m/A = 0.1 µT m³/(A m²).
        b += (u * (3.0 * m.dot(&u)) - m) * (0.1 / d.powi(3));
    }
    b
}

/// A boustrophedon survey over [0, 4] × [0, 4] m at `pitch_m`: four sensors across
/// the robot (±0.05, ±0.14 m) at 0.2 m, a frame every 5 cm, reading noise 0.2 µT.
/// Returns samples, the frame of each, and the track.
#[allow(clippy::type_complexity)]
fn survey(
    pitch_m: f64,
    seed: u64,
) -> (
    Vec<Vector3<f64>>,
    Vec<Vector3<f64>>,
    Vec<usize>,
    Vec<[f64; 3]>,
) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.2).unwrap();
    let (mut pos, mut field, mut frame_of, mut track) = (vec![], vec![], vec![], vec![]);
    let lines = (4.0 / pitch_m).round() as usize + 1;
    for l in 0..lines {
        let y = l as f64 * pitch_m;
        let forward = l % 2 == 0;
        for s in 0..=80 {
            let x = if forward {
                s as f64 * 0.05
            } else {
                4.0 - s as f64 * 0.05
            };
            let yaw = if forward { 0.0 } else { std::f64::consts::PI };
            track.push([x, y, yaw]);
            for off in [-0.14, -0.05, 0.05, 0.14] {
                let p = Vector3::new(x, y + off, 0.2);
                let b = dipole_field(&p);
                pos.push(p);
                field.push(b + Vector3::from_fn(|_, _| noise.sample(&mut rng)));
                frame_of.push(track.len() - 1);
            }
        }
    }
    (pos, field, frame_of, track)
}

/// Map from every line but every 3rd, evaluated on the held-out lines.
fn held_out(model: MapModel, pitch_m: f64) -> super::validate::Metrics {
    let (pos, field, frame_of, track) = survey(pitch_m, 5);
    let lines = detect_lines(&track);
    assert_eq!(lines.count, (4.0 / pitch_m).round() as usize + 1);
    let held = |k: usize| lines.of_frame[frame_of[k]].is_some_and(|l| l % 3 == 1);
    let split = |test: bool| -> (Vec<_>, Vec<_>) {
        (0..pos.len())
            .filter(|&k| held(k) == test)
            .map(|k| (pos[k], field[k]))
            .unzip()
    };
    let (train_p, train_b) = split(false);
    let (test_p, test_b) = split(true);
    let (map, h, _) = make_map(model, &train_p, &train_b, 0.1, &[0.1, 0.2, 0.3], 3);
    evaluate(&map, h.sigma_n_ut, &test_p, &test_b).0
}

/// Fraction of component errors within 3σ, from the 1σ/2σ counts' source.
fn within_3sigma(model: MapModel, pitch_m: f64) -> f64 {
    let (pos, field, frame_of, track) = survey(pitch_m, 5);
    let lines = detect_lines(&track);
    let held = |k: usize| lines.of_frame[frame_of[k]].is_some_and(|l| l % 3 == 1);
    let (train_p, train_b): (Vec<_>, Vec<_>) = (0..pos.len())
        .filter(|&k| !held(k))
        .map(|k| (pos[k], field[k]))
        .unzip();
    let (map, h, _) = make_map(model, &train_p, &train_b, 0.1, &[0.1, 0.2, 0.3], 3);
    let (mut inside, mut n) = (0, 0);
    for k in (0..pos.len()).filter(|&k| held(k)) {
        let s = map.sample_at([pos[k].x, pos[k].y, pos[k].z]);
        let sigma = (s.sigma_ut.powi(2) + h.sigma_n_ut.powi(2)).sqrt();
        for e in (s.b_ut - field[k]).iter() {
            inside += usize::from(e.abs() <= 3.0 * sigma);
            n += 1;
        }
    }
    inside as f64 / n as f64
}

#[test]
fn fitted_maps_hold_their_own_3_sigma_on_held_out_lines() {
    for model in [MapModel::Se, MapModel::CurlFree] {
        let f = within_3sigma(model, 0.5);
        assert!(
            f >= 0.99,
            "{model}: {:.2} % of held-out errors within 3σ",
            100.0 * f
        );
    }
}

#[test]
fn the_curl_free_model_beats_se_between_lines_1_m_apart() {
    let se = held_out(MapModel::Se, 1.0);
    let cf = held_out(MapModel::CurlFree, 1.0);
    let rms =
        |m: &super::validate::Metrics| (m.rmse_ut.iter().map(|v| v * v).sum::<f64>() / 3.0).sqrt();
    assert!(rms(&cf) < rms(&se), "curl-free {cf} vs se {se}");
}

/// The curl-free posterior mean is a sum of kernel columns, each the gradient of
/// a function: its curl (by central differences) vanishes, an SE field's does not.
#[test]
fn the_curl_free_kernel_gives_a_field_without_curl() {
    let h = Hyper {
        length_m: 0.4,
        sigma_f_ut: 3.0,
        sigma_n_ut: 0.2,
        sigma_mean_ut: 1.0,
    };
    let centres = [Vector3::new(0.1, -0.2, 0.0), Vector3::new(-0.3, 0.25, 0.1)];
    let weights = [Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.3, 0.7, -1.1)];
    let field = |p: &Vector3<f64>| -> Vector3<f64> {
        centres
            .iter()
            .zip(&weights)
            .map(|(c, w)| curl_free_kernel(&h, p, c) * w)
            .sum()
    };
    let se_field = |p: &Vector3<f64>| -> Vector3<f64> {
        centres
            .iter()
            .zip(&weights)
            .map(|(c, w)| w * super::model::se_kernel(&h, p, c))
            .sum()
    };
    let curl = |f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>, p: Vector3<f64>| {
        let e = 1e-5;
        let d = |a: usize, b: usize| {
            let mut dp = Vector3::zeros();
            dp[b] = e;
            (f(&(p + dp))[a] - f(&(p - dp))[a]) / (2.0 * e)
        };
        Vector3::new(d(2, 1) - d(1, 2), d(0, 2) - d(2, 0), d(1, 0) - d(0, 1))
    };
    for p in [Vector3::new(0.0, 0.0, 0.05), Vector3::new(0.2, 0.1, -0.1)] {
        let c = curl(&field, p).norm();
        let s = curl(&se_field, p).norm();
        assert!(c < 1e-6 * s.max(1.0) && s > 0.1, "curl-free {c}, se {s}");
    }
}

#[test]
fn lines_are_found_and_thinned_to_twice_the_pitch() {
    let (_, _, _, track) = survey(0.5, 1);
    let lines = detect_lines(&track);
    assert_eq!(lines.count, 9);
    assert!((lines.pitch_m - 0.5).abs() < 1e-9, "{}", lines.pitch_m);
    let keep = lines.keep_every(2);
    assert_eq!(keep, (0..9).map(|l| l % 2 == 0).collect::<Vec<_>>());
    assert!(lines.keep_every(1).iter().all(|&k| k));
}

/// A fitted map stores its model's analytic Jacobian at the nodes: between nodes
/// its horizontal columns are nearer the true field's than the bilinear
/// interpolant's (piecewise constant, so off by O(spacing)). From a survey at one
/// height the `se` model knows nothing of ∂B/∂z (2.6 µT/m RMSE on ∂B_x,y/∂z,
/// analytic or not); the curl-free one knows ∂B_x/∂z and ∂B_y/∂z (0.32 µT/m:
/// its Jacobian is symmetric, ∂B_x/∂z = ∂B_z/∂x, as a potential's must be, and
/// its layers carry the same, so the layers' difference is as good), though not
/// ∂B_z/∂z (the prior is curl-free, not also divergence-free).
#[test]
fn fitted_maps_carry_the_models_analytic_gradient() {
    let (pos, field, _, _) = survey(0.5, 7);
    let true_grad = |p: Vector3<f64>| {
        Matrix3::from_fn(|a, b| {
            let mut d = Vector3::zeros();
            d[b] = 1e-6;
            (dipole_field(&(p + d))[a] - dipole_field(&(p - d))[a]) / 2e-6
        })
    };
    for model in [MapModel::Se, MapModel::CurlFree] {
        let (map, _, _) = make_map(model, &pos, &field, 0.1, &[0.1, 0.2, 0.3], 3);
        let jacobians = map
            .gradient_ut_per_m
            .clone()
            .expect("a fitted map holds its gradient");
        let mut interpolant = map.clone();
        interpolant.gradient_ut_per_m = None;
        // Squared errors per column (∂/∂x, ∂/∂y, ∂/∂z): analytic, interpolant.
        let (mut analytic, mut by_interpolant) = ([0.0; 3], [0.0; 3]);
        // And of ∂B_x/∂z, ∂B_y/∂z.
        let (mut vertical_a, mut vertical_b) = (0.0, 0.0);
        // Points off the nodes over the surveyed square's inside, at the sensors' height.
        let n = 400;
        for i in 0..n {
            let p = Vector3::new(
                0.5 + 3.0 * ((i as f64 * 0.618_034) % 1.0),
                0.5 + 3.0 * ((i as f64 * 0.414_214) % 1.0),
                0.2,
            );
            let truth = true_grad(p);
            let ea = map.sample_at(p.into()).grad - truth;
            let eb = interpolant.sample_at(p.into()).grad - truth;
            vertical_a += (ea[(0, 2)].powi(2) + ea[(1, 2)].powi(2)) / (2 * n) as f64;
            vertical_b += (eb[(0, 2)].powi(2) + eb[(1, 2)].powi(2)) / (2 * n) as f64;
            for c in 0..3 {
                analytic[c] += ea.column(c).norm_squared() / (3 * n) as f64;
                by_interpolant[c] += eb.column(c).norm_squared() / (3 * n) as f64;
            }
        }
        let rms = |v: [f64; 3]| v.map(f64::sqrt);
        let (a, b) = (rms(analytic), rms(by_interpolant));
        let (va, vb) = (f64::sqrt(vertical_a), f64::sqrt(vertical_b));
        eprintln!("{model}: gradient RMSE per column {a:.3?} µT/m analytic, {b:.3?} by the interpolant; ∂B_x,y/∂z {va:.3} vs {vb:.3}");
        let horizontal = |v: [f64; 3]| (v[0] + v[1]).sqrt();
        assert!(
            horizontal(analytic) < horizontal(by_interpolant),
            "{model}: horizontal {a:?} vs {b:?}"
        );
        if model == MapModel::CurlFree {
            assert!(va < 1.0 && vb < 1.0, "curl-free ∂B_x,y/∂z: {va} vs {vb}");
            for j in &jacobians {
                let m = Matrix3::from_row_slice(j);
                assert!(
                    (m - m.transpose()).norm() <= 1e-9 * m.norm().max(1.0),
                    "{m}"
                );
            }
        }
    }
}
