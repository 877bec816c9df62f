use nalgebra::{Matrix3, Vector3};

use super::*;
use crate::sensors::Calibration;

/// A model with only white noise of these σ, sampled every step.
fn white(noise_rms_ut: [f64; 3]) -> SensorModel {
    let mut m = from_str("", "white").unwrap();
    m.noise_rms_ut = noise_rms_ut;
    m
}

#[test]
fn quantisation_is_the_nearest_count_and_saturates_at_the_last() {
    let lsb = 1.0 / 75.0;
    let q = quantise(Vector3::new(0.02, -0.0066, 13.337), lsb, [800.0; 3]);
    // 0.02 µT = 1.5 counts → 2; −0.0066 = −0.495 → 0; 13.337 = 1000.275 → 1000.
    assert_eq!(q, Vector3::new(2.0 * lsb, 0.0, 1000.0 * lsb));
    // Beyond ±800 µT: the last count, 60 000 (800 · 75), on both sides.
    let s = quantise(Vector3::new(900.0, -5000.0, 799.99), lsb, [800.0; 3]);
    assert_eq!(
        s,
        Vector3::new(60_000.0 * lsb, -60_000.0 * lsb, 59_999.0 * lsb)
    );
    // Per-axis ranges (BMM150) and a continuous output that only clamps.
    let b = quantise(
        Vector3::new(2000.0, 2000.0, 2000.0),
        0.3,
        [1300.0, 1300.0, 2500.0],
    );
    assert_eq!(b, Vector3::new(4333.0 * 0.3, 4333.0 * 0.3, 6667.0 * 0.3));
    let c = quantise(Vector3::new(1.2345, -7.0, 3.0), 0.0, [5.0; 3]);
    assert_eq!(c, Vector3::new(1.2345, -5.0, 3.0));
}

#[test]
fn readings_are_whole_counts() {
    let model = builtin("rm3100").unwrap();
    let lsb = model.lsb_ut;
    let mut r = Readout::new(model, 1, 3, 0.01);
    for step in 0..200 {
        let t = step as f64 * 0.01;
        r.begin_step(t);
        let v = r.read(0, t, Vector3::new(20.0 + t, -3.3, 41.7)).unwrap();
        for k in 0..3 {
            let counts = v[k] / lsb;
            assert!((counts - counts.round()).abs() < 1e-9, "{counts}");
        }
    }
}

/// One-sided averaged periodogram of `x` (segments of `len`, no window), per bin,
/// normalised so white noise of σ gives σ² in every bin.
fn periodogram(x: &[f64], len: usize) -> Vec<f64> {
    let segments = x.len() / len;
    let mut psd = vec![0.0; len / 2];
    for seg in x.chunks_exact(len) {
        for (k, p) in psd.iter_mut().enumerate().skip(1) {
            let (mut re, mut im) = (0.0, 0.0);
            for (n, v) in seg.iter().enumerate() {
                let a = std::f64::consts::TAU * (k * n) as f64 / len as f64;
                re += v * a.cos();
                im -= v * a.sin();
            }
            *p += (re * re + im * im) / len as f64;
        }
    }
    psd.iter().map(|p| p / segments as f64).collect()
}

#[test]
fn the_noise_is_white_with_the_configured_sigma_per_axis() {
    let sigma = [0.015, 0.32, 0.41];
    let mut r = Readout::new(white(sigma), 1, 11, 0.01);
    let n = 1 << 17;
    let mut axes: Vec<Vec<f64>> = (0..3).map(|_| Vec::with_capacity(n)).collect();
    for step in 0..n {
        let t = step as f64 * 0.01;
        r.begin_step(t);
        let v = r.read(0, t, Vector3::zeros()).unwrap();
        for k in 0..3 {
            axes[k].push(v[k]);
        }
    }
    for (k, x) in axes.iter().enumerate() {
        let psd = periodogram(x, 64);
        // Four bands from near DC to near Nyquist: each flat at σ² within 5 %.
        for band in psd[1..].chunks(8) {
            let mean = band.iter().sum::<f64>() / band.len() as f64;
            let rel = mean / (sigma[k] * sigma[k]) - 1.0;
            assert!(rel.abs() < 0.05, "axis {k}: band PSD off by {rel:.3}");
        }
    }
}

#[test]
fn the_offset_random_walk_grows_as_configured() {
    let mut model = white([0.0; 3]);
    model.drift.random_walk_ut_per_sqrt_s = [0.01, 0.02, 0.05];
    let sensors = 20;
    let step_s = 0.01;
    let mut r = Readout::new(model.clone(), sensors, 5, step_s);
    // Increments over non-overlapping 1 s windows have variance σ_rw² · 1 s.
    let window = 100;
    let windows = 1000;
    let mut sums = [0.0f64; 3];
    let mut last: Vec<Vector3<f64>> = vec![Vector3::zeros(); sensors];
    for w in 1..=windows {
        for _ in 0..window {
            r.begin_step(0.0);
        }
        for (i, l) in last.iter_mut().enumerate() {
            let o = r.offset_ut(i, (w * window) as f64 * step_s);
            let d = o - *l;
            for k in 0..3 {
                sums[k] += d[k] * d[k];
            }
            *l = o;
        }
    }
    for (k, sum) in sums.iter().enumerate() {
        let var = sum / (windows * sensors) as f64;
        let want = model.drift.random_walk_ut_per_sqrt_s[k].powi(2);
        assert!((var / want - 1.0).abs() < 0.05, "axis {k}: {var} vs {want}");
    }
}

#[test]
fn the_temperature_term_follows_the_profile_and_the_truth_follows_the_offset() {
    let mut model = white([0.0; 3]);
    model.drift.tempco_ut_per_c = [0.01, -0.02, 0.5];
    model.temperature = TemperatureProfile {
        start_c: 20.0,
        reference_c: 25.0,
        ramp_c_per_s: 0.01,
        amplitude_c: 2.0,
        period_s: 100.0,
    };
    assert!(model.drift.is_active(&model.temperature));
    let mut r = Readout::new(model, 1, 0, 0.01);
    let d = Calibration::checked(
        Matrix3::new(1.05, 0.02, 0.0, -0.01, 0.97, 0.03, 0.0, 0.01, 1.02),
        Vector3::new(4.0, -6.5, 2.0),
    )
    .unwrap();
    let b_env = Vector3::new(21.0, -4.0, -42.0);
    for t in [0.0, 25.0, 130.0] {
        let dt_c = 20.0 + 0.01 * t + 2.0 * (std::f64::consts::TAU * t / 100.0).sin() - 25.0;
        let want = Vector3::new(0.01, -0.02, 0.5) * dt_c;
        assert!((r.offset_ut(0, t) - want).norm() < 1e-12);
        // Without noise and quantisation, the time's θ calibrates the reading exactly.
        r.begin_step(t);
        let reading = r.read(0, t, d.distort(&b_env)).unwrap();
        let theta = r.calibration_at(0, t, &d);
        assert!((theta.apply(&reading) - b_env).norm() < 1e-9);
    }
}

#[test]
fn a_slower_sensor_publishes_at_its_rate_and_axes_lag_in_sequence() {
    let mut lis = Readout::new(builtin("lis3mdl").unwrap(), 1, 0, 0.01);
    let published = (0..1000)
        .filter(|s| lis.begin_step(*s as f64 * 0.01))
        .count();
    assert_eq!(published, 800, "80 Hz over 10 s of 100 Hz steps");

    // RM3100 (147 Hz, sequential): on a field ramping 1 µT per step, x was sampled
    // two thirds of a period before the stamp, y one third, z at it.
    let mut model = builtin("rm3100").unwrap();
    model.noise_rms_ut = [0.0; 3];
    model.lsb_ut = 0.0;
    model.drift = Drift::default();
    let mut r = Readout::new(model, 1, 0, 0.01);
    r.begin_step(0.0);
    r.read(0, 0.0, Vector3::repeat(0.0));
    r.begin_step(0.01);
    let v = r.read(0, 0.01, Vector3::repeat(1.0)).unwrap();
    let third = 1.0 / (3.0 * 147.0) / 0.01;
    assert!((v.x - (1.0 - 2.0 * third)).abs() < 1e-12);
    assert!((v.y - (1.0 - third)).abs() < 1e-12);
    assert!((v.z - 1.0).abs() < 1e-12);
}

#[test]
fn builtins_are_valid_and_ideal_is_no_model() {
    for name in BUILTIN_NAMES {
        let m = SensorModel::resolve(name).unwrap().unwrap();
        assert_eq!(m.validate(), Ok(()));
    }
    assert!(SensorModel::resolve("ideal").unwrap().is_none());
    let e = SensorModel::resolve("rm3101").unwrap_err().to_string();
    assert!(
        e.contains("unknown sensor model 'rm3101'") && e.contains("rm3100"),
        "{e}"
    );
}

#[test]
fn a_file_overrides_its_base_and_converts_a_density() {
    let m = from_str(
        "base = \"rm3100\"\nnoise_density_ut_per_sqrt_hz = 0.002\nrate_hz = 50\n[drift]\ntempco_ut_per_c = [0.1, 0.2, 0.3]\n[temperature]\nramp_c_per_h = 36\n",
        "mine",
    )
    .unwrap();
    assert_eq!(m.name, "mine");
    assert_eq!(m.lsb_ut, 1.0 / 75.0);
    assert!(
        (m.noise_rms_ut[0] - 0.002 * 5.0).abs() < 1e-15,
        "σ = d √(50/2)"
    );
    assert_eq!(m.drift.tempco_ut_per_c, [0.1, 0.2, 0.3]);
    assert!((m.temperature.ramp_c_per_s - 0.01).abs() < 1e-15);
}

#[test]
fn bad_model_files_name_the_line() {
    let cases = [
        (
            "lsb_ut = 0.01\nnoise_rms_ut = -0.2\n",
            ":2:",
            "noise_rms_ut",
        ),
        ("base = \"rm3101\"\n", ":1:", "unknown sensor model"),
        (
            "lsb_ut = 0.01\n\nrange_ut = [800, 0, 800]\n",
            ":3:",
            "range_ut",
        ),
        ("rate_hz = 10\nnoise = 3\n", ":2:", "unknown field"),
        (
            "[drift]\nrandom_walk_ut_per_sqrt_s = -1\n",
            ":2:",
            "random_walk",
        ),
        ("sequential_axes = true\n", ":1:", "rate_hz"),
    ];
    let dir = tempdir();
    for (text, line, what) in cases {
        let path = dir.join("bad.toml");
        std::fs::write(&path, text).unwrap();
        let e = SensorModel::resolve(path.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("bad.toml{line}")) && e.contains(what),
            "{text:?}: {e}"
        );
        assert_eq!(e.lines().count(), 1, "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn tempdir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("magsim-sensor-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
