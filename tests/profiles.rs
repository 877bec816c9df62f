//! Realism profiles beyond `generate` (README "Realism profiles"): a dataset spec's
//! `profile` gives its runs the bytes `magsim generate --profile` gives, recorded in
//! the manifest; `compare --profile` runs the recipe with the profile's readout and
//! robot field and surveys the building as surveyed; bad profiles are one line.

mod common;

use std::path::Path;

use common::magsim;

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// `magsim generate --profile PROFILE --seed SEED --duration 1`'s bytes.
fn generated_with(profile: &str, seed: u64, dir: &Path) -> Vec<u8> {
    let single = dir.join("single.mcap");
    let seed = seed.to_string();
    let (ok, _, err) = magsim(&[
        "generate",
        "--profile",
        profile,
        "--seed",
        &seed,
        "--duration",
        "1",
        "--quiet",
        "--out",
        s(&single),
    ]);
    assert!(ok, "{err}");
    std::fs::read(&single).unwrap()
}

const LAB_GRADE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/worlds/profiles/lab-grade.toml"
);

#[test]
fn a_dataset_run_with_a_profile_has_the_bytes_of_generate_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("spec.toml");
    std::fs::write(
        &spec,
        format!(
            "name = \"lab\"\nworlds = [\"warehouse\"]\nseeds = [3]\nduration_s = [1.0]\nprofile = \"{LAB_GRADE}\"\n"
        ),
    )
    .unwrap();
    let out = dir.path().join("d");
    let (ok, _, err) = magsim(&["dataset", "--spec", s(&spec), "--out", s(&out)]);
    assert!(ok, "{err}");
    let run = out.join("warehouse-aisles-s3-default-n0.2-d1.mcap");
    assert_eq!(
        std::fs::read(&run).unwrap(),
        generated_with(LAB_GRADE, 3, dir.path())
    );
    // The profile's readout and robot field are in the run.
    let log = common::read_log(&run);
    assert_eq!(log.metadata["magsim"]["sensor_model"], "rm3100");
    assert!(log.topics.contains_key(&sim::robot_field::truth_topic(0)));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["runs"][0]["profile"], LAB_GRADE);
    assert_eq!(
        m["runs"][0]["profile_sha256"],
        lab::dataset::spec::sha256_hex(&std::fs::read(LAB_GRADE).unwrap())
    );
}

#[test]
fn compare_runs_the_recipe_with_the_profile_and_surveys_the_building_as_surveyed() {
    let robot = sim::robot::Robot::scout_mini();
    let profile = sim::profile::Profile::from_file(Path::new(LAB_GRADE)).unwrap();
    let recipe = lab::recipe::Recipe::default()
        .with_profile(&profile, &robot)
        .unwrap();
    let config = recipe.run_config(1, Some(1.0));
    let rm3100 = sim::sensor_model::SensorModel::resolve("rm3100").unwrap();
    assert_eq!(config.sensor_model, rm3100);
    assert!(config.robot_field.is_some());
    // A flag-less recipe is today's (the ideal readout, a non-magnetic robot).
    let plain = lab::recipe::Recipe::default().run_config(1, Some(1.0));
    assert!(plain.sensor_model.is_none() && plain.robot_field.is_none());
    let busy = sim::world::World::from_file(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/worlds/warehouse-busy-changed.toml"
    )))
    .unwrap();
    let surveyed = sim::changes::as_surveyed(&busy);
    assert!(surveyed.movers.is_empty() && surveyed.mains.is_none() && surveyed.changes.is_empty());
    assert!(!sim::disturbance::any(&surveyed) && sim::disturbance::any(&busy));
}

#[test]
fn a_bad_profile_is_one_line_for_dataset_and_compare() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\nsensor_model = \"hmc5883\"\n").unwrap();
    let (ok, _, err) = magsim(&["compare", "--profile", s(&bad), "--seeds", "1"]);
    assert!(!ok);
    assert!(
        err.contains("bad.toml:2: unknown sensor model 'hmc5883'"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let spec = dir.path().join("spec.toml");
    std::fs::write(
        &spec,
        "name = \"d\"\nworlds = [\"warehouse\"]\nseeds = [0]\nprofile = \"bad.toml\"\n",
    )
    .unwrap();
    let out = dir.path().join("d");
    let (ok, _, err) = magsim(&["dataset", "--spec", s(&spec), "--out", s(&out)]);
    assert!(!ok);
    assert!(
        err.contains("spec.toml:4:") && err.contains("unknown sensor model 'hmc5883'"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

/// A spec without `worlds` runs in its profile's world (the busy warehouse for
/// `busy-floor`), with `generate --profile`'s bytes, the world recorded in the
/// manifest; without `worlds` and without a profile world it is one line naming
/// the spec.
#[test]
fn a_spec_without_worlds_runs_in_its_profiles_world() {
    let dir = tempfile::tempdir().unwrap();
    let profiles = concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/profiles");
    let busy = format!("{profiles}/busy-floor.toml");
    let spec = dir.path().join("spec.toml");
    std::fs::write(
        &spec,
        format!("name = \"busy\"\nseeds = [2]\nduration_s = [1.0]\nprofile = \"{busy}\"\n"),
    )
    .unwrap();
    let out = dir.path().join("d");
    let (ok, _, err) = magsim(&["dataset", "--spec", s(&spec), "--out", s(&out)]);
    assert!(ok, "{err}");
    let run = out.join("warehouse-busy-aisles-s2-default-n0.2-d1.mcap");
    assert_eq!(
        std::fs::read(&run).unwrap(),
        generated_with(&busy, 2, dir.path())
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    let world = m["runs"][0]["world"].to_string();
    assert!(world.contains("warehouse-busy.toml"), "{world}");

    for (profile, message) in [
        (None, "spec.toml: worlds: missing"),
        (Some(LAB_GRADE), "spec.toml:3: worlds: missing, and profile"),
    ] {
        let text = match profile {
            None => "name = \"x\"\nseeds = [0]\n".to_string(),
            Some(p) => format!("name = \"x\"\nseeds = [0]\nprofile = \"{p}\"\n"),
        };
        std::fs::write(&spec, text).unwrap();
        let (ok, _, err) = magsim(&["dataset", "--spec", s(&spec), "--out", s(&out)]);
        assert!(!ok);
        assert!(err.contains(message), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}
