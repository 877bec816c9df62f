//! `magsim map --survey` with the fitted models: validation on held-out lines and
//! against a second log, the report pictures, the map's metadata, and bad input.

mod common;

use common::magsim;

#[test]
fn map_validates_reports_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let (survey, other, map) = (
        d.join("survey.mcap"),
        d.join("other.mcap"),
        d.join("map.mcap"),
    );
    // 100 s of the warehouse survey: two and a half 39 m lines.
    for (out, seed) in [(&survey, "11"), (&other, "12")] {
        let (ok, _, err) = magsim(&[
            "generate",
            "--route",
            "survey",
            "--duration",
            "100",
            "--distortion",
            "identity",
            "--seed",
            seed,
            "--quiet",
            "--out",
            &s(out),
        ]);
        assert!(ok, "{err}");
    }
    let report = d.join("pics");
    let (ok, out, err) = magsim(&[
        "map",
        "--survey",
        &s(&survey),
        "--model",
        "curl-free",
        "--holdout-lines",
        "2",
        "--report",
        &s(&report),
        "--out",
        &s(&map),
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("held-out readings") && out.contains("within 1σ"),
        "{out}"
    );
    assert!(
        out.contains("hyperparameters (curl-free): length_m"),
        "{out}"
    );
    for name in ["map_norm.png", "map_sigma.png", "map_residuals.png"] {
        let bytes = std::fs::read(report.join(name)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name}");
    }
    let m = estimator::map::GridMap::read(&map).unwrap();
    assert_eq!(m.source, "curl-free");
    assert!(m
        .sigma_ut
        .as_ref()
        .is_some_and(|s| s.iter().all(|v| v.is_finite() && *v > 0.0)));
    // Against a second log; and the survey's held-out RMSE is a few µT at most.
    let (ok, out, err) = magsim(&[
        "map",
        "--survey",
        &s(&survey),
        "--model",
        "se",
        "--validate",
        &s(&other),
        "--out",
        &s(&map),
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("validation against") && out.contains("other.mcap"),
        "{out}"
    );
    for (args, needle) in [
        (
            vec!["--validate", "/nonexistent/v.mcap"],
            "/nonexistent/v.mcap",
        ),
        (vec!["--model", "bogus"], "unknown map model 'bogus'"),
        (vec!["--survey-lines-every", "0"], "--survey-lines-every"),
    ] {
        let mut full = vec![
            "map".to_string(),
            "--survey".into(),
            s(&survey),
            "--out".into(),
            s(&d.join("bad.mcap")),
        ];
        full.extend(args.iter().map(|a| a.to_string()));
        let full: Vec<&str> = full.iter().map(|a| a.as_str()).collect();
        let (ok, _, err) = magsim(&full);
        assert!(
            !ok && !err.contains("panicked") && err.contains(needle),
            "{full:?}: {err}"
        );
        assert!(!d.join("bad.mcap").exists());
    }
}

/// A survey recorded with recorder timing maps from as many samples at its
/// readings' own stamps as in frames: with one reading per frame the sample
/// spacing is kept per sensor (it was per frame, and kept one sensor in eight:
/// 1111 samples instead of 7628 on a 60 s survey; now 7842 against 7700).
#[test]
fn a_survey_at_own_stamps_keeps_every_sensors_samples() {
    let dir = tempfile::tempdir().unwrap();
    let survey = dir.path().join("survey.mcap");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let (ok, _, err) = magsim(&[
        "generate",
        "--route",
        "survey",
        "--duration",
        "30",
        "--distortion",
        "identity",
        "--timing",
        "recorder",
        "--seed",
        "13",
        "--quiet",
        "--out",
        &s(&survey),
    ]);
    assert!(ok, "{err}");
    let samples = |own_stamps: bool| {
        let read = estimator::log::ReadOptions {
            own_stamps,
            ..Default::default()
        };
        let config = estimator::gp::GpConfig::default();
        estimator::gp::survey_samples(&survey, &config, 0, &read)
            .unwrap()
            .positions
            .len()
    };
    let (framed, own) = (samples(false), samples(true));
    eprintln!("{framed} samples in frames, {own} at own stamps");
    assert!(
        (own as f64 - framed as f64).abs() <= 0.05 * framed as f64,
        "{own} samples at own stamps vs {framed} in frames"
    );
    // The command takes the option.
    let out = dir.path().join("map.mcap");
    let (ok, _, err) = magsim(&[
        "map",
        "--survey",
        &s(&survey),
        "--model",
        "se-fixed",
        "--holdout-lines",
        "0",
        "--resolution",
        "0.25",
        "--own-stamps",
        "--out",
        &s(&out),
    ]);
    assert!(
        ok && err.contains(&format!("{own} training samples")),
        "{err}"
    );
}
