//! `[[changes]]` in a run: from a change's step on, the sensors read the world as
//! changed, `/truth/disturbance/<i>` carrying the difference, which equals the
//! field of the world with the part removed (or added) minus the surveyed world's,
//! each the plain steel expansion summed exactly.

mod common;

use magsim_msgs as msgs;
use sim::changes::Change;
use sim::field::FieldModel;
use sim::world::{SteelMember, World};

/// The warehouse without remanence or motors (the expansion is then the induced part alone,
/// so a world without a part expands to the other parts' dipoles exactly).
fn induced_warehouse() -> World {
    let mut world = World::warehouse();
    for m in world.materials.values_mut() {
        m.remanence_a_per_m = 0.0;
    }
    // The conveyors' motor directions are random draws too.
    for c in &mut world.conveyors {
        c.motors.clear();
    }
    world
}

fn pallet() -> SteelMember {
    SteelMember {
        name: "pallet of rebar".into(),
        a_m: [6.5, 9.0, 0.1],
        b_m: [7.7, 9.0, 0.1],
        section_cm2: 40.0,
        width_m: 0.8,
        material: "rebar".into(),
    }
}

#[test]
fn from_a_change_on_the_sensors_read_the_world_as_changed() {
    let surveyed = induced_warehouse();
    let mut world = surveyed.clone();
    let change = |at_s| Change {
        at_s,
        remove: None,
        move_part: None,
        by_m: None,
        add_rack: None,
        add_steel: None,
    };
    const REMOVED_AT_S: f64 = 1.0;
    world.changes = vec![
        Change {
            add_steel: Some(pallet()),
            ..change(0.0)
        },
        Change {
            remove: Some("east block".into()),
            ..change(REMOVED_AT_S)
        },
    ];
    let world = World::from_parsed(world).unwrap();
    let mut with_pallet = surveyed.clone();
    with_pallet.steel.push(pallet());
    let mut without_east = with_pallet.clone();
    without_east.racks.retain(|r| r.name != "east block");
    let exact = |w: &World| FieldModel::new([0.0; 3], &sim::steel::world_dipoles(w));
    let (before, pallet_only, both) = (exact(&surveyed), exact(&with_pallet), exact(&without_east));

    let robot = sim::robot::Robot::scout_mini();
    let config = sim::run::RunConfig {
        seed: 3,
        duration_s: Some(2.0),
        noise_ut: 0.0,
        distortion: sim::sensors::DistortionSpec::Identity,
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("changed.mcap");
    sim::run::generate(&world, "", &robot, &config, &out, &mut |_, _| {}).unwrap();
    let log = common::read_log(&out);
    let poses = common::decode_all::<msgs::PoseStamped>(&log, msgs::topics::GROUND_TRUTH_POSE);
    let (mut worst, mut largest_after) = (0.0f64, 0.0f64);
    for (i, sensor) in robot.sensors.iter().enumerate() {
        let raw = common::decode_all::<msgs::MagneticField>(&log, &msgs::mag_topic(i));
        let truth = common::decode_all::<msgs::MagneticField>(&log, &msgs::truth_mag_topic(i));
        let changed =
            common::decode_all::<msgs::MagneticField>(&log, &sim::disturbance::truth_topic(i));
        assert_eq!(changed.len(), poses.len());
        for (((pose, r), t), d) in poses.iter().zip(&raw).zip(&truth).zip(&changed) {
            assert_eq!((pose.0, r.0, t.0), (d.0, d.0, d.0), "stamps pair");
            let map_from_sensor = pose.1.pose.to_isometry() * sensor.base_from_sensor;
            let p = map_from_sensor.translation.vector;
            let p = [p.x, p.y, p.z];
            let removed = pose.0 as f64 * 1e-9 + 1e-9 >= REMOVED_AT_S;
            let after = if removed { &both } else { &pallet_only };
            let (a, b) = (after.field(p), before.field(p));
            let want = map_from_sensor.rotation.inverse()
                * nalgebra::Vector3::new(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
            let got = common::vec3(&d.1.magnetic_field);
            worst = worst.max((got - want).norm());
            if removed {
                largest_after = largest_after.max(want.norm());
            }
            // C = I, b = 0, σ = 0: the reading is the surveyed field plus the change's.
            let (r, t) = (
                common::vec3(&r.1.magnetic_field),
                common::vec3(&t.1.magnetic_field),
            );
            assert!((r - (t + got)).norm() < 1e-15, "sensor {i}");
        }
    }
    eprintln!("worst error {worst:.3e} T; removed block's field up to {largest_after:.3e} T");
    // The east block's change is read through its tiles: their error is a few
    // millionths of the change's own field (≤ 1.1e-8 T here), so well under 1e-12 T.
    assert!(worst < 1e-12, "{worst:e} T");
    assert!(
        largest_after > 1e-9,
        "the east block's removal is felt: {largest_after:e} T"
    );
}

#[test]
fn a_bad_change_is_one_line_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "{}\n[[changes]]\nat_s = 5.0\nremove = \"south block\"\n",
        sim::world::WAREHOUSE_TOML
    );
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, &text).unwrap();
    let line = text.lines().position(|l| l == "[[changes]]").unwrap() + 1;
    let err = common::refused_world(&path, &dir.path().join("run.mcap"));
    assert!(
        err.contains(&format!("bad.toml:{line}: change 0: no rack block, conveyor or steel member named 'south block'")),
        "{err}"
    );
}
