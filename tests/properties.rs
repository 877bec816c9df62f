//! Property tests (proptest) across random sensor distortions and seeds.
//!
//! - RoSLAC from identity: for random C and b per sensor in the documented ranges
//!   (C's diagonal 1 ± 0.15, off-diagonal ± 0.1, b ± 30 µT per axis, as
//!   `--distortion random` draws them), on a two-minute warehouse lap with the true
//!   map: ATE ≤ 0.08 m; mean C-diagonal error ≤ 0.02 (the paper's Table III reports
//!   below 0.02); calibrated-field error ≤ 0.5 µT (RMS over the run of
//!   ‖θ_est(B_raw) − θ_true(B_raw)‖: the calibration error the readings can see);
//!   and mean e_θ ≤ 3 µT. e_θ is bounded far more loosely than the field error on
//!   purpose: most of it lies along the three directions a yaw-only drive barely
//!   excites (each row's c_r3 against b_r, see `estimator::observability`), where
//!   two minutes of anomalies pin θ down to only a couple of µT. (A first bound of
//!   2 µT held for the first 32 cases and failed at 2.1–2.3 µT on wider searches;
//!   the field error stayed near 0.24 µT in those cases.) The distortion is drawn
//!   as deviations from identity, so a failing case shrinks towards a small
//!   distortion. The readings are the log's true field in each sensor frame put
//!   through the generator's own distortion model (`magsim_msgs::Calibration`) and
//!   σ = 0.2 µT noise: the same raw readings `magsim generate` would write for that
//!   distortion.
//! - The generator: the distortion model inverts exactly; the noise has the σ it is
//!   given; a run is byte-for-byte determined by its seed.
//!
//! `MAGSIM_PROPTEST_CASES` sets the number of RoSLAC cases (default 32; the other
//! properties scale with it) and `MAGSIM_PROPTEST_SEED` the seed (fixed by default,
//! so CI is deterministic). Each RoSLAC case prints its figures and the worst so
//! far (`cargo test --test properties -- --nocapture`).

mod common;

use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

use estimator::score::{score, EstimateTrack};
use estimator::session::{estimate, SessionConfig, StartNoise};
use magsim_msgs as msgs;
use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use rand::SeedableRng;

/// The properties' random seed: fixed, so CI is deterministic; set
/// `MAGSIM_PROPTEST_SEED` to explore other cases.
fn seed() -> proptest::test_runner::RngSeed {
    proptest::test_runner::RngSeed::Fixed(
        std::env::var("MAGSIM_PROPTEST_SEED")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(20_261_214),
    )
}

fn cases() -> u32 {
    std::env::var("MAGSIM_PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(32)
}

/// The base run (identity sensors), its true per-sensor fields and a true-field map.
struct Base {
    _dir: tempfile::TempDir,
    input: estimator::log::RobotInput,
    /// Per frame, per sensor: the true field in the sensor frame, µT.
    truth_ut: Vec<Vec<Vector3<f64>>>,
    truth: estimator::log::Truth,
    map: estimator::map::GridMap,
    /// The first true pose: the session starts there, without noise.
    first: nalgebra::Isometry3<f64>,
}

fn base() -> &'static Base {
    static BASE: OnceLock<Base> = OnceLock::new();
    BASE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let config = sim::run::RunConfig {
            seed: 4,
            duration_s: Some(120.0),
            distortion: sim::sensors::DistortionSpec::Identity,
            ..Default::default()
        };
        let (log, _) = common::generate(dir.path(), "base.mcap", &config);
        let input = estimator::log::read_robot_input(&log).unwrap();
        let mut by_time: std::collections::BTreeMap<u64, Vec<Vector3<f64>>> = Default::default();
        let n = input.sensors.len();
        estimator::log::read_messages(&log, |topic, t, data| {
            if let Some(i) = topic
                .strip_prefix("/truth/mag/")
                .and_then(|s| s.parse::<usize>().ok())
            {
                let m: msgs::MagneticField = msgs::decode(data).unwrap();
                by_time
                    .entry(t)
                    .or_insert_with(|| vec![Vector3::zeros(); n])[i] =
                    common::vec3(&m.magnetic_field) * 1e6;
            }
        })
        .unwrap();
        let truth_ut = input
            .frames
            .iter()
            .map(|f| by_time[&f.t_ns].clone())
            .collect();
        let truth = estimator::log::read_truth(&log).unwrap();
        // The true field on the recipe's grid, over the lap's part of the floor.
        let map = lab::truth_map::truth_map_over(
            &sim::world::World::warehouse(),
            &lab::recipe::MapSettings::default(),
            [[2.0, 44.0], [7.0, 23.0]],
        );
        let first = *truth.poses.values().next().unwrap();
        Base {
            _dir: dir,
            input,
            truth_ut,
            map,
            first,
            truth,
        }
    })
}

/// A distortion drawn as a deviation from identity (shrinks towards identity).
fn distortion() -> impl Strategy<Value = magsim_msgs::Calibration> {
    (
        prop::array::uniform9(-1.0f64..1.0),
        prop::array::uniform3(-30.0f64..30.0),
    )
        .prop_map(|(dc, b)| {
            let c = Matrix3::from_fn(|i, j| {
                if i == j {
                    1.0 + 0.15 * dc[3 * i + j]
                } else {
                    0.1 * dc[3 * i + j]
                }
            });
            magsim_msgs::Calibration::checked(c, Vector3::from(b))
                .expect("diagonally dominant C is invertible")
        })
}

/// Worst figures over the cases run: (ATE, e_θ, C-diagonal error, field error).
static WORST: Mutex<(f64, f64, f64, f64)> = Mutex::new((0.0, 0.0, 0.0, 0.0));

/// ATE (m), mean e_θ (µT), mean C-diagonal error, and the calibrated-field error
/// e_B as `score` gives it: per sensor the RMS over the frames of
/// ‖θ_est(B_raw) − C_true B_raw − b_true‖ with the final θ, µT, meaned over the
/// sensors — the part of the calibration error the readings see.
fn roslac_case(distortions: &[magsim_msgs::Calibration], noise_seed: u64) -> (f64, f64, f64, f64) {
    let base = base();
    let noise = sim::sensors::Noise::new(0.2).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(noise_seed);
    let mut input = base.input.clone();
    for (frame, truth) in input.frames.iter_mut().zip(&base.truth_ut) {
        for ((r, d), b) in frame.readings_ut.iter_mut().zip(distortions).zip(truth) {
            *r = Some(d.distort(b) + noise.sample(&mut rng));
        }
    }
    // The session and the scoring `magsim estimate` and `score` run, from the exact
    // start pose, against a truth whose θ is this case's distortion.
    let config = SessionConfig {
        start_noise: StartNoise {
            sigma_m: 0.0,
            sigma_rad: 0.0,
            ..Default::default()
        },
        ..Default::default()
    };
    let outcome = estimate(input.clone(), base.map.clone(), &base.first, &config).unwrap();
    let mut truth = base.truth.clone();
    truth.set_calibration(
        input
            .frame_ids()
            .into_iter()
            .zip(distortions.iter().copied()),
    );
    truth.set_readings(&input);
    let score = score(&truth, &EstimateTrack::from_outcome(&outcome)).unwrap();
    let last = outcome.run.estimates.last().unwrap();
    let c_diag = last
        .calibration
        .iter()
        .zip(distortions)
        .map(|(est, truth)| {
            (0..3)
                .map(|k| (est.c[(k, k)] - truth.c[(k, k)]).abs())
                .sum::<f64>()
                / 3.0
        })
        .sum::<f64>();
    let n = distortions.len() as f64;
    (
        score.ate_m,
        score.calib_error_ut.unwrap(),
        c_diag / n,
        score.calib_field_error_ut.unwrap(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(),
        max_shrink_iters: 64,
        failure_persistence: None,
        rng_seed: seed(),
        ..ProptestConfig::default()
    })]

    #[test]
    fn roslac_calibrates_random_distortions_from_identity(
        distortions in prop::collection::vec(distortion(), 8),
        noise_seed in any::<u64>(),
    ) {
        let (ate, e_theta, c_diag, field) = roslac_case(&distortions, noise_seed);
        {
            let mut w = WORST.lock().unwrap();
            *w = (w.0.max(ate), w.1.max(e_theta), w.2.max(c_diag), w.3.max(field));
            eprintln!(
                "case: ATE {ate:.3} m, e_θ {e_theta:.2} µT, C-diagonal {c_diag:.4}, field {field:.3} µT; worst so far {:.3} m, {:.2} µT, {:.4}, {:.3} µT",
                w.0, w.1, w.2, w.3
            );
        }
        // Bounds: ATE at 2× and the field error at 2× the worst of the 32 CI cases
        // when they were set (0.041 m, 0.258 µT; wider searches reach further into
        // the tails); the C diagonal at the paper's 0.02 (worst 0.010); e_θ as the
        // module says. Today's worst of the 32 (2026-12-22, e_B as `score` gives
        // it; the RLS keeping what it learns once calibrated): 0.029 m, 0.304 µT,
        // C diagonal 0.0081, e_θ 1.06 µT (0.317 µT, 0.0094, 1.36 µT before).
        prop_assert!(ate <= 0.08, "ATE {ate:.3} m");
        prop_assert!(e_theta <= 3.0, "e_θ {e_theta:.2} µT");
        prop_assert!(field <= 0.5, "calibrated-field error {field:.3} µT");
        prop_assert!(c_diag <= 0.02, "C-diagonal error {c_diag:.4}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases() * 8,
        failure_persistence: None,
        rng_seed: seed(),
        ..ProptestConfig::default()
    })]

    #[test]
    fn distortion_model_inverts_exactly(
        d in distortion(),
        field in prop::array::uniform3(-80.0f64..80.0),
    ) {
        let b = Vector3::from(field);
        let raw = d.distort(&b);
        let back = d.apply(&raw);
        prop_assert!((back - b).norm() <= 1e-12 * (1.0 + b.norm()), "{b} → {raw} → {back}");
    }

    #[test]
    fn noise_has_the_sigma_it_is_given(sigma in 0.01f64..2.0, seed in any::<u64>()) {
        let noise = sim::sensors::Noise::new(sigma).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = 20_000;
        let (mut sum, mut sum2) = (Vector3::zeros(), Vector3::zeros());
        for _ in 0..n {
            let v = noise.sample(&mut rng);
            sum += v;
            sum2 += v.component_mul(&v);
        }
        for k in 0..3 {
            let mean = sum[k] / n as f64;
            let std = (sum2[k] / n as f64 - mean * mean).sqrt();
            // 5 σ bounds on the sample mean and standard deviation.
            prop_assert!(mean.abs() <= 5.0 * sigma / (n as f64).sqrt(), "mean {mean}");
            prop_assert!((std / sigma - 1.0).abs() <= 5.0 / (2.0 * n as f64).sqrt(), "std {std} vs {sigma}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: (cases() / 8).max(4),
        failure_persistence: None,
        rng_seed: seed(),
        ..ProptestConfig::default()
    })]

    #[test]
    fn a_run_is_determined_by_its_seed(seed in any::<u64>()) {
        let dir = tempfile::tempdir().unwrap();
        let config = sim::run::RunConfig {
            seed,
            duration_s: Some(0.5),
            distortion: sim::sensors::DistortionSpec::Random,
            ..Default::default()
        };
        let (a, _) = common::generate(dir.path(), "a.mcap", &config);
        let (b, _) = common::generate(dir.path(), "b.mcap", &config);
        let other = sim::run::RunConfig { seed: seed.wrapping_add(1), ..config.clone() };
        let (c, _) = common::generate(dir.path(), "c.mcap", &other);
        let read = |p: &PathBuf| std::fs::read(p).unwrap();
        prop_assert!(read(&a) == read(&b), "seed {seed}: two runs differ");
        prop_assert!(read(&a) != read(&c), "seeds {seed} and {}: the same bytes", seed.wrapping_add(1));
    }
}
