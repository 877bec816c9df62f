//! Closed-loop tests of `--sensor-model` on the warehouse: real readouts publish
//! whole counts at their own rate, and a drifting sensor's `/truth/calibration`,
//! written at 1 Hz, calibrates its readings exactly at each instant.

mod common;

use magsim_msgs as msgs;
use msgs::topics;
use sim::run::RunConfig;
use sim::sensor_model::SensorModel;

fn with_model(model: SensorModel, duration_s: f64) -> RunConfig {
    RunConfig {
        seed: 4,
        duration_s: Some(duration_s),
        sensor_model: Some(model),
        ..Default::default()
    }
}

#[test]
fn an_rm3100_publishes_whole_counts_every_step() {
    let dir = tempfile::tempdir().unwrap();
    let model = SensorModel::resolve("rm3100").unwrap().unwrap();
    let lsb_t = model.lsb_ut * 1e-6;
    let (path, summary) = common::generate(dir.path(), "rm.mcap", &with_model(model, 2.0));
    let log = common::read_log(&path);
    assert_eq!(log.metadata["magsim"]["sensor_model"], "rm3100");
    for i in 0..8 {
        let raw = common::decode_all::<msgs::MagneticField>(&log, &msgs::mag_topic(i));
        assert_eq!(
            raw.len() as u64,
            summary.frames,
            "147 Hz: a sample every 100 Hz step"
        );
        for (_, r) in &raw {
            let v = common::vec3(&r.magnetic_field);
            for k in 0..3 {
                let counts = v[k] / lsb_t;
                assert!((counts - counts.round()).abs() < 1e-6, "{counts}");
            }
        }
    }
    // No drift: θ is written once, at the start.
    assert_eq!(log.topics[topics::TRUTH_CALIBRATION].len(), 8);
}

#[test]
fn a_drifting_sensor_has_its_true_calibration_at_each_second() {
    let dir = tempfile::tempdir().unwrap();
    // An 80 Hz sensor without noise or quantisation, its offset ramping with
    // temperature: readings calibrated with the time's θ give the truth exactly.
    let model = sim::sensor_model::from_str(
        "base = \"lis3mdl\"\nnoise_rms_ut = 0\nlsb_ut = 0\n[drift]\nrandom_walk_ut_per_sqrt_s = 0\ntempco_ut_per_c = [0.5, -0.3, 0.2]\n[temperature]\nramp_c_per_h = 3600\n",
        "drifting",
    )
    .unwrap();
    let (path, summary) = common::generate(dir.path(), "drift.mcap", &with_model(model, 4.0));
    let log = common::read_log(&path);
    let thetas =
        common::decode_all::<msgs::MagnetometerCalibration>(&log, topics::TRUTH_CALIBRATION);
    assert_eq!(thetas.len(), 8 * 5, "t = 0, 1, 2, 3, 4 s");
    for i in 0..8 {
        let frame = msgs::mag_frame(i);
        let raw = common::decode_all::<msgs::MagneticField>(&log, &msgs::mag_topic(i));
        let truth = common::decode_all::<msgs::MagneticField>(&log, &msgs::truth_mag_topic(i));
        // 80 Hz of 100 Hz steps.
        assert_eq!(raw.len() as u64, (summary.frames - 1) * 8 / 10 + 1);
        let mut checked = 0;
        for (t_ns, theta) in thetas.iter().filter(|(_, c)| c.frame_id == frame) {
            let theta = msgs::Calibration::from_msg(theta);
            let Some(k) = raw.iter().position(|(t, _)| t == t_ns) else {
                continue;
            };
            let b_raw_ut = common::vec3(&raw[k].1.magnetic_field) * 1e6;
            let b_true_ut = common::vec3(&truth[k].1.magnetic_field) * 1e6;
            let e = (theta.apply(&b_raw_ut) - b_true_ut).norm();
            assert!(e < 1e-6, "sensor {i} at {t_ns} ns: {e} µT");
            // And the first θ does not: the offset moved by µT.
            if *t_ns > 0 {
                let first = msgs::Calibration::from_msg(&thetas[i].1);
                assert!((first.apply(&b_raw_ut) - b_true_ut).norm() > 0.1);
            }
            checked += 1;
        }
        assert!(
            checked >= 4,
            "sensor {i}: {checked} instants with a reading"
        );
    }
}

#[test]
fn a_bad_sensor_model_is_one_line_naming_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.mcap");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "base = \"rm3100\"\nnoise_rms_ut = [0.1, -0.2, 0.1]\n").unwrap();
    for (model, want) in [
        (
            bad.to_str().unwrap(),
            "bad.toml:2: noise_rms_ut must be finite and ≥ 0",
        ),
        ("rm3101", "unknown sensor model 'rm3101'"),
    ] {
        let (ok, _, err) = common::magsim(&[
            "generate",
            "--duration",
            "1",
            "--sensor-model",
            model,
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!ok, "{model} refused");
        assert!(err.contains(want), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(!err.contains("panicked"));
        assert!(!out.exists(), "no log for a refused run");
    }
    // The example file in the repository loads.
    let example = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/worlds/sensors/lis3mdl-warming.toml"
    );
    let m = SensorModel::resolve(example).unwrap().unwrap();
    assert_eq!(m.name, "lis3mdl-warming");
    assert!(m.drift.is_active(&m.temperature));
}

#[test]
fn profiles_name_the_effects_and_flags_override_them() {
    let dir = tempfile::tempdir().unwrap();
    let profiles = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/profiles");
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(format!("{name}-{}.mcap", extra.len()));
        let profile = format!("{profiles}/{name}.toml");
        let mut args = vec![
            "generate",
            "--duration",
            "2",
            "--quiet",
            "--profile",
            &profile,
        ];
        args.extend_from_slice(extra);
        let out_s = out.to_str().unwrap().to_string();
        args.extend(["--out", &out_s]);
        let (ok, _, err) = common::magsim(&args);
        assert!(ok, "{name}: {err}");
        out
    };
    // The ideal profile is no profile: the same bytes.
    let plain = dir.path().join("plain.mcap");
    let (ok, _, err) = common::magsim(&[
        "generate",
        "--duration",
        "2",
        "--quiet",
        "--out",
        plain.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let ideal = run("ideal", &[]);
    assert_eq!(
        std::fs::read(&plain).unwrap(),
        std::fs::read(&ideal).unwrap()
    );

    // busy-floor: its sensor model, the robot's field and the world's disturbances.
    let busy = common::read_log(&run("busy-floor", &[]));
    assert_eq!(busy.metadata["magsim"]["sensor_model"], "lis3mdl-warming");
    assert_eq!(busy.metadata["magsim"]["world"], "warehouse-busy");
    assert!(busy.topics.contains_key("/truth/robot_field/0"));
    assert!(busy.topics.contains_key("/truth/disturbance/0"));
    // A flag overrides the profile's value, and only that one.
    let over = common::read_log(&run("busy-floor", &["--sensor-model", "ideal"]));
    assert!(!over.metadata["magsim"].contains_key("sensor_model"));
    assert!(over.topics.contains_key("/truth/disturbance/0"));
}

/// The |B| RMSE of the default recipe's map of `survey` against `validate`'s
/// calibrated readings at its true poses (`map --survey --validate`), µT.
fn validated_rmse_ut(survey: &std::path::Path, validate: &std::path::Path) -> f64 {
    let job = estimator::gp::pipeline::MapJob {
        validate: Some(validate.to_path_buf()),
        ..lab::recipe::Recipe::default().map.survey_job().unwrap()
    };
    let outcome = estimator::gp::pipeline::build(survey, &job).unwrap();
    outcome.validation.expect("validated").metrics.rmse_norm_ut
}

/// A survey whose offsets drift maps as well as the same sensor's without drift:
/// `map --survey` corrects each reading with the θ of its instant. The drift is a
/// temperature ramp of 15 °C over the 150 s survey with a tempco of 0.5 µT/°C, so
/// the last θ is 7.5 µT from the first. Measured (release build, `map --survey
/// --validate`): 0.241 µT |B| RMSE for both surveys against a drift-free survey of
/// the same lines; with every reading corrected by the last θ (as `map --survey`
/// did before) 1.245 µT. The bound, 0.02 µT, is a tenth of the steady map's own
/// error.
#[test]
fn a_drifting_survey_maps_as_well_as_a_steady_one() {
    let dir = tempfile::tempdir().unwrap();
    let world = std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/worlds/flat_hall.toml"
    ));
    let scene = lab::recipe::Scene::load(Some(world), None).unwrap();
    let ramp = sim::sensor_model::from_str(
        "base = \"lis3mdl\"\n[drift]\nrandom_walk_ut_per_sqrt_s = 0\ntempco_ut_per_c = [0.5, -0.3, 0.2]\n[temperature]\nramp_c_per_h = 360\n",
        "ramp",
    )
    .unwrap();
    let lis3mdl = SensorModel::resolve("lis3mdl").unwrap();
    let survey = |name: &str, sensor_model: Option<SensorModel>, seed: u64| {
        let out = dir.path().join(name);
        let config = RunConfig {
            route: Some("survey".into()),
            seed,
            duration_s: Some(150.0),
            distortion: sim::sensors::DistortionSpec::Identity,
            sensor_model,
            ..Default::default()
        };
        scene.generate(&config, &out).unwrap();
        out
    };
    let drifting = survey("drifting.mcap", Some(ramp), 11);
    let steady = survey("steady.mcap", lis3mdl, 11);
    let check = survey("check.mcap", None, 12);
    // The drift is real: mag_0's true offset moved by several µT.
    let truth = estimator::log::read_truth(&drifting).unwrap();
    let history = &truth.calibration_history["mag_0"];
    let (first, last) = (
        history.values().next().unwrap(),
        history.values().last().unwrap(),
    );
    assert!(
        (last.b_ut - first.b_ut).norm() > 5.0,
        "{first:?} → {last:?}"
    );
    let (d, s) = (
        validated_rmse_ut(&drifting, &check),
        validated_rmse_ut(&steady, &check),
    );
    eprintln!("drifting {d} µT, steady {s} µT");
    assert!((d - s).abs() < 0.02, "drifting {d} µT, steady {s} µT");
}
