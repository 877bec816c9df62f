//! Every method on one scenario, and `compare`'s and `calibrate`'s command
//! surface: its tables, rows and refusals.

use super::*;

/// Every localizer on the same scenario, raw and pre-calibrated, through the
/// harness `compare` and the demo use (lab::compare::Evaluation): RoSLAC's raw ATE
/// well below PF's, pre-calibration helping PF, RBPF localizing and calibrating.
#[test]
fn every_method_on_the_same_scenario() {
    let (dir, surveyed) = surveyed();
    let recipe = lab::recipe::Recipe::default();
    let files = recipe
        .seed_run(
            &lab::recipe::Scene::warehouse(),
            surveyed,
            31,
            Some(150.0),
            (dir.path(), "_harness"),
        )
        .unwrap();
    // p-cal reads the readings' noise from the calibration drive itself: the
    // simulated sensors' σ is 0.2 µT on every axis (the median of 12 000 squared
    // second differences has a standard error of about 2 % of σ).
    assert_eq!(files.pcal_noise_ut.len(), files.pcal.len());
    for (noise, (frame, _)) in files.pcal_noise_ut.iter().zip(&files.pcal) {
        assert!(
            noise.iter().all(|s| (s / 0.2 - 1.0).abs() < 0.06),
            "{frame}: noise σ {noise} µT"
        );
    }
    let input = estimator::log::read_robot_input(&files.log).unwrap();
    let truth = estimator::log::read_truth(&files.log).unwrap();
    let evaluation =
        lab::compare::Evaluation::new(&input, &files.log, &truth, &surveyed.map, &files.pcal, 31)
            .unwrap();
    let mut rows = std::collections::BTreeMap::new();
    for method in Method::ALL {
        for input in lab::compare::INPUTS {
            let (row, _) = evaluation.run(method, input).unwrap();
            eprintln!("{}", lab::compare::row_line(&row));
            assert_eq!(row.calib_error_ut.is_none(), method == Method::Pf);
            rows.insert((method, input), row);
        }
    }
    let ate = |m, i| rows[&(m, i)].ate_m;
    let e_theta = |m, i| rows[&(m, i)].calib_error_ut.unwrap();
    // Orderings the paper reports, which must hold with a clear factor.
    assert!(
        ate(Method::Roslac, "raw") * 3.0 < ate(Method::Pf, "raw"),
        "RoSLAC on raw readings well below PF"
    );
    assert!(
        ate(Method::Pf, "pcal") < ate(Method::Pf, "raw") / 3.0,
        "pre-calibration helps PF"
    );
    // Bounds near what this scenario measures (seed 31, 150 s), at 1.5× (the
    // seed-to-seed spread of `compare --seeds 3` on the warehouse is about ±15 %),
    // so a regression of half again fails.
    const MEASURED_ATE_M: [(Method, &str, f64); 4] = [
        (Method::Roslac, "raw", 0.036),
        (Method::Roslac, "pcal", 0.028),
        (Method::Rbpf, "raw", 0.020),
        (Method::Pf, "pcal", 0.016),
    ];
    // e_θ on the default map, curl-free since the maps issue: RoSLAC 1.47, RBPF
    // 1.50 µT. On se-fixed maps they were 1.12 and 0.95: the fitted maps' longer
    // ℓ (0.66 m here) smooths the field along the survey lines this route drives,
    // and θ absorbs it (README "Maps"; ATE is unchanged). A further rise of half
    // again still fails.
    const MEASURED_E_THETA_UT: [(Method, f64); 2] = [(Method::Roslac, 1.47), (Method::Rbpf, 1.50)];
    for (m, i, measured) in MEASURED_ATE_M {
        assert!(
            ate(m, i) <= 1.5 * measured,
            "{m} {i}: ATE {:.4} m, measured {measured}",
            ate(m, i)
        );
    }
    for (m, measured) in MEASURED_E_THETA_UT {
        let e = e_theta(m, "raw");
        assert!(
            e <= 1.5 * measured,
            "{m}: e_θ {e:.3} µT, measured {measured}"
        );
    }
}

#[test]
fn calibrate_and_compare_reject_bad_input() {
    let (dir, map) = gp_map();
    let out = dir.path().join("never.toml");
    let e = magsim(&[
        "calibrate",
        "--log",
        "/no/log.mcap",
        "--map",
        map.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap_err();
    assert!(e.contains("/no/log.mcap") && e.lines().count() == 1, "{e}");
    let e = magsim(&[
        "calibrate",
        "--log",
        map.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap_err();
    assert!(e.contains("map.mcap"), "{e}");
    let e = magsim(&["compare", "--seeds", "0"]).unwrap_err();
    assert!(e.contains("--seeds"), "{e}");
    let e = magsim(&["compare", "--duration", "-3"]).unwrap_err();
    assert!(e.contains("--duration"), "{e}");
    let e = magsim(&["compare", "--world", "/no/world.toml"]).unwrap_err();
    assert!(e.contains("/no/world.toml"), "{e}");
    let e = magsim(&["compare", "--json", "/no/folder/rows.json"]).unwrap_err();
    assert!(e.contains("/no/folder"), "{e}");
    let bad = dir.path().join("bad_pcal.toml");
    std::fs::write(
        &bad,
        "[[sensor]]\nframe_id = \"mag_0\"\nc = [0,0,0,0,0,0,0,0,0]\nb_ut = [0,0,0]\n",
    )
    .unwrap();
    let (log, _) = common::generate(
        dir.path(),
        "pcal_bad.mcap",
        &RunConfig {
            seed: 32,
            duration_s: Some(2.0),
            ..Default::default()
        },
    );
    let e = estimate(
        &log,
        map,
        &out,
        &["--precalibration", bad.to_str().unwrap()],
    )
    .unwrap_err();
    assert!(e.contains("bad_pcal.toml"), "{e}");
}

#[test]
fn compare_writes_the_tables_and_rows() {
    let dir = tempfile::tempdir().unwrap();
    let (json, csv) = (dir.path().join("rows.json"), dir.path().join("rows.csv"));
    let text = magsim(&[
        "compare",
        "--seeds",
        "1",
        "--duration",
        "40",
        "--json",
        json.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ])
    .unwrap();
    assert!(
        text.contains("Table I") && text.contains("Table II"),
        "{text}"
    );
    let rows: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Table I shows magsim's own rows: each method's raw and p-cal ATE as the JSON has it.
    let ate = |m: &str, i: &str| {
        rows.iter()
            .find(|r| r["method"] == m && r["input"] == i)
            .and_then(|r| r["ate_m"].as_f64())
            .unwrap()
    };
    for m in ["roslac", "pf", "rbpf"] {
        let line = format!("| {m} | {:.3} | {:.3} |", ate(m, "raw"), ate(m, "pcal"));
        assert!(text.contains(&line), "{line} in {text}");
    }
    // RoSLAC on 40 s of the warehouse from identity, bound as above.
    assert!(
        ate("roslac", "raw") <= 1.5 * COMPARE_ROSLAC_M,
        "{}",
        ate("roslac", "raw")
    );
    assert_eq!(rows.len(), 6, "3 methods × raw/pcal × 1 seed");
    for r in &rows {
        for key in [
            "method",
            "input",
            "seed",
            "ate_m",
            "calib_error_ut",
            "frame_ms_mean",
            "calib_field_error_ut",
        ] {
            assert!(r.get(key).is_some(), "{key} in {r}");
        }
        assert_eq!(r["calib_error_ut"].is_null(), r["method"] == "pf");
    }
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 7);
}
