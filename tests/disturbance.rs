//! The world's disturbances (`[[movers]]`, `[mains]`): a bad mover is refused with
//! its file and line, a mover with a body is solid. Their field against magpylib is
//! tests/interop.rs's.

mod common;

/// `worlds/warehouse-busy.toml` with the forklift on `route` instead of its own.
fn busy_with_forklift_route(route: &str) -> String {
    let busy = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/worlds/warehouse-busy.toml"
    ))
    .unwrap();
    let moved = busy.replace("[[6.0, 20.9], [41.4, 20.9]]", route);
    assert_ne!(
        moved, busy,
        "the forklift's route in warehouse-busy.toml changed"
    );
    moved
}

/// Write `text` as `dir/name` and have `generate` refuse it: the forklift's line
/// and the one-line message.
fn refused_forklift(dir: &std::path::Path, name: &str, text: &str) -> (usize, String) {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    let line = text
        .lines()
        .position(|l| l == "name = \"forklift\"")
        .unwrap()
        + 1;
    (line, common::refused_world(&path, &dir.join("run.mcap")))
}

#[test]
fn a_mover_route_through_a_rack_is_one_line_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    // The forklift's aisle moved onto the west block's first row (y 5.9–8.1): with
    // its body, and as a point (magnetic only, no size_m).
    let bad = busy_with_forklift_route("[[4.0, 7.0], [43.2, 7.0]]");
    let point = bad.replace("size_m = [2.2, 1.05, 2.1]\n", "");
    assert_ne!(
        point, bad,
        "the forklift's size in warehouse-busy.toml changed"
    );
    for (text, says) in [(&bad, "body meets a Rack"), (&point, "crosses a Rack")] {
        let (line, err) = refused_forklift(dir.path(), "bad.toml", text);
        assert!(
            err.contains(&format!("bad.toml:{line}: mover 'forklift'")) && err.contains(says),
            "{err}"
        );
    }
}

/// A mover's body is checked with its width: a forklift 1.05 m wide whose centre
/// line keeps 0.4 m from a rack's face is refused, one line naming file and line.
#[test]
fn a_mover_body_too_wide_for_its_aisle_is_one_line_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    // The aisle at y = 20 spans 18.5–21.5 m: at y = 21.1 the body's side is at 21.625.
    let bad = busy_with_forklift_route("[[6.0, 21.1], [41.4, 21.1]]");
    let (line, err) = refused_forklift(dir.path(), "wide.toml", &bad);
    assert!(
        err.contains(&format!("wide.toml:{line}: mover 'forklift'"))
            && err.contains("1.05 m wide body meets a Rack"),
        "{err}"
    );
}

/// A mover with a body is solid: parked on the aisle ahead of the robot, a 1 m box
/// (its near face at x = 7.5 m) stops the robot, and the run reports the contact.
/// Driving into it at 1 m/s, the robot slews and rides up its face, as it would
/// into a rack, so `base_link` gets within 0.35 m of the face, the wheels' reach
/// ahead, but never to it. Without `size_m` the same mover is magnetic only and the
/// robot drives on through it, past x = 9.
#[test]
fn a_mover_with_a_body_blocks_the_robot() {
    use magsim_msgs as msgs;
    let robot = sim::robot::Robot::scout_mini();
    let dir = tempfile::tempdir().unwrap();
    let run = |size: &str| {
        let text = format!(
            "{}\n[[movers]]\nname = \"pallet\"\nroute_m = [[8.0, 9.6], [10.0, 9.6]]\n\
             speed_mps = 1.0\nstart_s = 1000.0\nheight_m = 0.3\n\
             moment_per_field_am2_per_ut = 0.1\n{size}",
            sim::world::WAREHOUSE_TOML
        );
        let world = sim::world::World::from_str(&text).unwrap();
        let config = sim::run::RunConfig {
            duration_s: Some(8.0),
            ..Default::default()
        };
        let out = dir.path().join("run.mcap");
        let summary =
            sim::run::generate(&world, &text, &robot, &config, &out, &mut |_, _| {}).unwrap();
        let poses = common::decode_all::<msgs::PoseStamped>(
            &common::read_log(&out),
            msgs::topics::GROUND_TRUTH_POSE,
        );
        let furthest_x = poses
            .iter()
            .map(|(_, p)| p.pose.position.x)
            .fold(f64::NEG_INFINITY, f64::max);
        (summary, furthest_x)
    };
    let (blocked, furthest_x) = run("size_m = [1.0, 1.0, 1.0]\n");
    assert!(
        furthest_x < 7.5 && blocked.mover_contact_steps > 0,
        "furthest x {furthest_x}: {blocked:?}"
    );
    assert_eq!(blocked.contact_steps, 0, "{blocked:?}");
    let (through, furthest_x) = run("");
    assert!(
        furthest_x > 9.0 && through.mover_contact_steps == 0,
        "furthest x {furthest_x}: {through:?}"
    );
}

/// A sensor that converts x, y and z one after another reads a 50 Hz mains field at
/// each axis's own instant. Noise-free, 1 nT counts, identity distortion, at 100 Hz
/// (a third of 10 ms per axis) in the warehouse with a 20 µT uniform horizontal mains field (x and
/// y, the axes sampled before the stamp, see it):
/// each reading's axis k is the building's field interpolated to t − τ_k between
/// steps (as for any field) plus the mains field at t − τ_k. Interpolating the mains
/// too, as the readout did, misses it by up to 8.4 µT here (at 100 Hz steps a 50 Hz sine is the
/// same at every step up to sign, so its interpolant is a fraction of the wave).
#[test]
fn sequential_axes_read_the_mains_field_at_their_own_instants() {
    use magsim_msgs as msgs;
    let dir = tempfile::tempdir().unwrap();
    let (amplitude_ut, frequency_hz, phase_rad) = (20.0, 50.0, 1.2);
    let world_text = format!(
        "{}\n[mains]\namplitude_ut = {amplitude_ut}\nfrequency_hz = {frequency_hz}\n\
         phase_rad = {phase_rad}\ndirection = [1.0, 0.5, 0.0]\n",
        sim::world::WAREHOUSE_TOML
    );
    let world_path = dir.path().join("mains.toml");
    std::fs::write(&world_path, &world_text).unwrap();
    let scene = lab::recipe::Scene::load(Some(&world_path), None).unwrap();
    let model = sim::sensor_model::from_str(
        "noise_rms_ut = 0.0\nlsb_ut = 0.001\nrange_ut = 800\nrate_hz = 100\nsequential_axes = true\n",
        "sequential",
    )
    .unwrap();
    let lags: Vec<f64> = (0..3).map(|k| model.axis_lag_s(k)).collect();
    let config = sim::run::RunConfig {
        seed: 3,
        duration_s: Some(2.0),
        sensor_model: Some(model),
        distortion: sim::sensors::DistortionSpec::Identity,
        ..Default::default()
    };
    let out = dir.path().join("run.mcap");
    scene.generate(&config, &out).unwrap();
    let log = common::read_log(&out);
    let wave = |t: f64| amplitude_ut * (std::f64::consts::TAU * frequency_hz * t + phase_rad).sin();
    let stamp = |h: &msgs::Header| h.stamp.sec as f64 + h.stamp.nanosec as f64 * 1e-9;
    let (mut worst, mut compared) = (0.0f64, 0);
    for i in 0..8 {
        let raw = common::decode_all::<msgs::MagneticField>(&log, &msgs::mag_topic(i));
        let truth = common::decode_all::<msgs::MagneticField>(&log, &msgs::truth_mag_topic(i));
        let mains =
            common::decode_all::<msgs::MagneticField>(&log, &format!("/truth/disturbance/{i}"));
        assert_eq!(raw.len(), truth.len());
        for s in 1..raw.len() {
            let t = stamp(&raw[s].1.header);
            let dt = t - stamp(&raw[s - 1].1.header);
            // The mains field's direction in the sensor frame, from its truth at the
            // stamp (well away from the wave's zeros).
            if wave(t).abs() < 0.3 * amplitude_ut {
                continue;
            }
            let unit = common::vec3(&mains[s].1.magnetic_field) * 1e6 / wave(t);
            let (now, before) = (
                common::vec3(&truth[s].1.magnetic_field) * 1e6,
                common::vec3(&truth[s - 1].1.magnetic_field) * 1e6,
            );
            let read = common::vec3(&raw[s].1.magnetic_field) * 1e6;
            for k in 0..3 {
                let w = lags[k] / dt;
                let expected = now[k] * (1.0 - w) + before[k] * w + unit[k] * wave(t - lags[k]);
                worst = worst.max((read[k] - expected).abs());
                compared += 1;
            }
        }
    }
    assert!(compared > 1000, "{compared} axis readings compared");
    // Half a count plus the rounding of the sums.
    assert!(worst < 0.0006, "worst axis error {worst} µT");
}
