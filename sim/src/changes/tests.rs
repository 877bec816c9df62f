use super::*;
use crate::field::FieldModel;

/// The warehouse without remanence or motors: its expansion is then the induced part alone,
/// so a world without a part (or with one moved or added) expands to exactly the
/// other parts' dipoles plus that part's, which the tests compare against.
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

fn field_of_world(world: &World, p: [f64; 3]) -> [f64; 3] {
    FieldModel::new([0.0; 3], &crate::steel::world_dipoles(world)).field(p)
}

fn pallet() -> SteelMember {
    SteelMember {
        name: "pallet of rebar".into(),
        a_m: [20.0, 12.2, 0.1],
        b_m: [21.2, 12.2, 0.1],
        section_cm2: 40.0,
        width_m: 0.8,
        material: "rebar".into(),
    }
}

fn change(at_s: f64) -> Change {
    Change {
        at_s,
        remove: None,
        move_part: None,
        by_m: None,
        add_rack: None,
        add_steel: None,
    }
}

/// The change's field at points near the route equals the field of the world after
/// the change minus the world's before, each the plain steel expansion.
#[test]
fn a_change_reads_as_the_world_without_with_or_with_the_part_moved() {
    let world = induced_warehouse();
    let mut removed = world.clone();
    removed.racks.retain(|r| r.name != "east block");
    let mut moved = world.clone();
    let west = moved
        .racks
        .iter_mut()
        .find(|r| r.name == "west block")
        .unwrap();
    west.origin_m[0] += 0.5;
    let mut added = world.clone();
    added.steel.push(pallet());
    let cases = [
        (
            Change {
                remove: Some("east block".into()),
                ..change(0.0)
            },
            removed,
        ),
        (
            Change {
                move_part: Some("west block".into()),
                by_m: Some([0.5, 0.0]),
                ..change(0.0)
            },
            moved,
        ),
        (
            Change {
                add_steel: Some(pallet()),
                ..change(0.0)
            },
            added,
        ),
    ];
    for (case, (c, after)) in cases.into_iter().enumerate() {
        let mut changed = world.clone();
        changed.changes = vec![c];
        let effects = effects(&changed);
        assert_eq!(effects.len(), 1);
        for p in [[10.0, 9.6, 0.2], [30.0, 14.8, 0.1], [20.5, 12.0, 0.3]] {
            let got = effects[0].dipoles().field(p);
            let (a, b) = (field_of_world(&after, p), field_of_world(&world, p));
            let want: [f64; 3] = std::array::from_fn(|k| a[k] - b[k]);
            let scale = a.iter().map(|v| v.abs()).fold(1e-9, f64::max);
            for k in 0..3 {
                assert!(
                    (got[k] - want[k]).abs() < 1e-9 * scale,
                    "case {case} {p:?}: {got:?} vs {want:?}"
                );
            }
        }
    }
}

/// A rack block's change (thousands of dipoles) is read through its own tiles within
/// their documented 1e-10 T ([`crate::field::TiledField`]) of its exact sum; a
/// pallet's (a few dipoles) is the exact sum itself.
#[test]
fn a_large_change_is_read_through_tiles_and_a_small_one_exactly() {
    use rand::Rng;
    let mut world = induced_warehouse();
    world.changes = vec![
        Change {
            move_part: Some("west block".into()),
            by_m: Some([0.5, 0.0]),
            ..change(0.0)
        },
        Change {
            add_steel: Some(pallet()),
            ..change(0.0)
        },
    ];
    let effects = effects(&world);
    let (rack, pallet) = (&effects[0], &effects[1]);
    assert!(matches!(rack.field, ChangeField::Tiled(_)));
    assert!(rack.dipoles().len() >= TILED_CHANGE_MIN_DIPOLES);
    assert!(matches!(pallet.field, ChangeField::Exact(_)));
    assert!(pallet.dipoles().len() < TILED_CHANGE_MIN_DIPOLES);
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let mut worst: f64 = 0.0;
    for _ in 0..300 {
        let p = [
            rng.random_range(0.5..44.5),
            rng.random_range(0.5..39.5),
            rng.random_range(0.0..0.6),
        ];
        let (got, exact) = (rack.field_t(p), rack.dipoles().field(p));
        let err = (0..3)
            .map(|k| (got[k] - exact[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        worst = worst.max(err);
        assert_eq!(pallet.field_t(p), pallet.dipoles().field(p));
    }
    eprintln!("tiled change: worst {worst:.3e} T");
    assert!(worst < 1e-10, "{worst:e} T");
}

#[test]
fn a_removed_rack_leaves_the_physics_and_an_added_one_enters_it() {
    let mut world = World::warehouse();
    let east = world
        .racks
        .iter()
        .find(|r| r.name == "east block")
        .unwrap()
        .clone();
    world.changes = vec![Change {
        remove: Some("east block".into()),
        ..change(2.0)
    }];
    let effects = effects(&world);
    assert_eq!(effects[0].removed, crate::world::rack_obstacles(&east));
    assert!(effects[0].added.is_empty());
    // A box dropped onto the robot touches it; removed again, it does not.
    let robot = crate::robot::Robot::scout_mini();
    let mut physics =
        crate::physics::Physics::new(&world, &robot, [4.0, 9.6, 0.0], Default::default()).unwrap();
    for _ in 0..50 {
        physics.step();
    }
    assert!(!physics.touching_obstacle());
    let on_robot = Obstacle {
        center_m: [4.0, 9.6, 0.5],
        half_extents_m: [0.1, 0.1, 0.5],
        kind: crate::world::ObstacleKind::Rack,
    };
    physics.change_obstacles(&[], &[on_robot]);
    physics.step();
    assert!(physics.touching_obstacle());
    physics.change_obstacles(&[on_robot], &[]);
    physics.step();
    physics.step();
    assert!(!physics.touching_obstacle());
}

#[test]
fn bad_changes_name_their_line() {
    let base = crate::world::WAREHOUSE_TOML;
    for (entry, expected) in [
        (
            "at_s = 1.0\nremove = \"no such\"\n",
            "no rack block, conveyor or steel member named 'no such'",
        ),
        (
            "at_s = -1.0\nremove = \"east block\"\n",
            "at_s must be a finite time ≥ 0 s",
        ),
        (
            "remove = \"east block\"\nmove = \"west block\"\n",
            "needs exactly one of",
        ),
        ("move = \"west block\"\n", "a move needs a finite by_m"),
        // Moved onto the aisle the route drives.
        (
            "move = \"west block\"\nby_m = [0.0, 1.5]\n",
            "with the changes applied: route",
        ),
    ] {
        let text = format!("{base}\n[[changes]]\n{entry}");
        let line = text.lines().position(|l| l == "[[changes]]").unwrap() + 1;
        let err = World::from_str(&text).unwrap_err().to_string();
        assert!(
            err.contains(&format!(":{line}: ")) && err.contains(expected),
            "{entry:?}: {err}"
        );
    }
    let twice = format!(
        "{base}\n[[changes]]\nremove = \"east block\"\n[[changes]]\nat_s = 3.0\nremove = \"east block\"\n"
    );
    let err = World::from_str(&twice).unwrap_err().to_string();
    assert!(
        err.contains("change 1: 'east block' is changed twice"),
        "{err}"
    );
}

#[test]
fn more_changes_than_a_world_may_hold_are_refused_at_the_first_too_many() {
    let one = "\n[[changes]]\nat_s = 1.0\nremove = \"north line\"\n";
    let text = format!(
        "{}{}",
        crate::world::WAREHOUSE_TOML,
        one.repeat(MAX_CHANGES + 1)
    );
    let err = World::from_str(&text).unwrap_err().to_string();
    let line = text
        .lines()
        .enumerate()
        .filter(|(_, l)| *l == "[[changes]]")
        .nth(MAX_CHANGES)
        .unwrap()
        .0
        + 1;
    assert!(
        err.contains(&format!(":{line}: ")) && err.contains("1001 changes, more than the 1000"),
        "{err}"
    );
}
