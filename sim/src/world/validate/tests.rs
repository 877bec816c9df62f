use super::*;

const HALL: &str = r#"
    name = "hall"
    size_m = [10.0, 10.0]
    [earth]
    field_ut = [0.0, 20.0, -40.0]
    [materials.steel]
    susceptibility = 100.0
    remanence_a_per_m = 1000.0
"#;

fn message(extra: &str) -> String {
    match World::from_str(&format!("{HALL}{extra}")) {
        Err(Error::Invalid { what }) => what,
        other => panic!("expected Error::Invalid, got {other:?}"),
    }
}

const ROUTE: &str = "[[routes]]\nname = \"r\"\nkind = \"survey\"\n";

/// A `nan` waypoint passed validation (NaN fails no `<` test) and panicked in
/// `sim::drive::Follower::point_at` ("min > max, or either was NaN").
#[test]
fn a_nan_waypoint_is_refused() {
    let e = message(&format!(
        "{ROUTE}waypoints_m = [[1.0, 1.0], [nan, 2.0], [3.0, 3.0]]\n"
    ));
    assert_eq!(
        e,
        "route 'r' waypoint 1[0] must be in [-10000, 10000], got NaN"
    );
    let e = message(&format!("{ROUTE}waypoints_m = [[2.0, 2.0], [2.0, 2.0]]\n"));
    assert!(e.contains("has no length"), "{e}");
}

/// Numbers that are finite but absurd overflowed the steel expansion to ±inf
/// moments (fuzz `world`: `remanence_log_sigma = 1e300`); NaN covers and
/// sections went through the `>=` checks.
#[test]
fn absurd_or_nan_numbers_are_refused_with_their_field() {
    let hall = HALL.replace(
        "remanence_a_per_m = 1000.0",
        "remanence_a_per_m = 1000.0\nremanence_log_sigma = 1e300",
    );
    let e = match World::from_str(&hall) {
        Err(Error::Invalid { what }) => what,
        other => panic!("{other:?}"),
    };
    assert!(e.contains("remanence_log_sigma must be in [0, 10]"), "{e}");
    let pillars = "[[pillars]]\nname = \"p\"\npositions_m = [[5.0, 5.0]]\nsize_m = 0.4\n\
                   height_m = 3.0\nrebar_base_z_m = -0.5\nbars = 4\nbar_diameter_mm = 16.0\n\
                   cover_m = nan\nmaterial = \"steel\"\n";
    assert!(message(pillars).contains("cover_m must be in"));
    let e = message(
        &pillars
            .replace("cover_m = nan", "cover_m = 0.05")
            .replace("16.0", "inf"),
    );
    assert!(
        e.contains("bar_diameter_mm must be a positive number up to 1000"),
        "{e}"
    );
}

/// Counts that multiply into more dipoles than [`MAX_DIPOLES`] are refused from
/// the counts alone: `rows = 10¹⁵` once sent the route check's obstacle list
/// (one box per row) into an allocation without end (fuzz `world`, out of memory).
#[test]
fn counts_past_the_dipole_limit_are_refused_before_anything_is_built() {
    let racks = "[[racks]]\nname = \"r\"\norigin_m = [2.0, 2.0]\nrows = 1000000000000000\n\
                 row_pitch_m = 1e-12\nbays = 2\nbay_length_m = 1.0\ndepth_m = 1.0\nheight_m = 2.0\n\
                 beam_levels_m = [1.0]\nupright_section_cm2 = 5.0\nupright_width_m = 0.09\n\
                 beam_section_cm2 = 4.0\nbeam_width_m = 0.1\nmaterial = \"steel\"\n";
    let e = message(racks);
    assert!(e.contains("more than the 5000000 a world may hold"), "{e}");
}

/// The exact clearance agrees with a fine sampling of the segment (the check it
/// replaced), which is never below it.
#[test]
fn segment_box_distance_is_exact() {
    let o = Obstacle {
        center_m: [5.0, 5.0, 1.0],
        half_extents_m: [2.0, 0.5, 1.0],
        kind: ObstacleKind::Rack,
    };
    let sampled = |a: [f64; 2], b: [f64; 2]| {
        (0..=20_000)
            .map(|k| {
                let t = k as f64 / 20_000.0;
                let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                let dx = ((p[0] - 5.0f64).abs() - 2.0).max(0.0);
                let dy = ((p[1] - 5.0f64).abs() - 0.5).max(0.0);
                dx.hypot(dy)
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut seed = 7u64;
    let mut next = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 12.0 - 1.0
    };
    for _ in 0..500 {
        let (a, b) = ([next(), next()], [next(), next()]);
        let exact = segment_box_distance(a, b, &o);
        let s = sampled(a, b);
        assert!(
            exact <= s + 1e-12 && s - exact < 1e-3,
            "{a:?} {b:?}: {exact} vs {s}"
        );
    }
    assert_eq!(segment_box_distance([0.0, 5.0], [10.0, 5.0], &o), 0.0);
    assert_eq!(segment_box_distance([5.0, 5.2], [5.0, 5.2], &o), 0.0);
}

#[test]
fn messages_built_from_limits_read_as_before() {
    assert_eq!(
        message(
            "[[routes]]\nname = \"r\"\nkind = \"survey\"\nspeed_mps = 4.0\n\
             waypoints_m = [[1.0, 1.0], [2.0, 1.0]]\n"
        ),
        "route 'r': speed_mps must be in (0, 3] (the Scout Mini's top speed)"
    );
    assert_eq!(
        message(
            "[[floor_mesh]]\nname = \"f\"\nregion_m = [[0.0, 10.0], [0.0, 10.0]]\n\
             depth_m = 0.05\ncell_m = 0.001\nbar_diameter_mm = 8.0\nbar_pitch_m = 0.15\n\
             material = \"steel\"\n"
        ),
        "floor_mesh 'f': region must be non-empty and hold at most 4 million cells"
    );
}

const RACK_X: &str = "[[racks]]\nname = \"r\"\norigin_m = [2.0, 3.0]\nrows = 2\n\
                      row_pitch_m = 3.0\nbays = 2\nbay_length_m = 2.5\ndepth_m = 1.0\nheight_m = 2.0\n\
                      beam_levels_m = [1.0]\nupright_section_cm2 = 5.0\nupright_width_m = 0.09\n\
                      beam_section_cm2 = 4.0\nbeam_width_m = 0.1\nmaterial = \"steel\"\n";

/// A block `along = "y"` is the x block mirrored in the diagonal through its origin:
/// the same boxes and members with x and y (relative to the origin) swapped.
#[test]
fn a_rack_block_along_y_is_the_x_block_turned() {
    let along_x = World::from_str(&format!("{HALL}{RACK_X}")).unwrap();
    let along_y = World::from_str(&format!("{HALL}{}along = \"y\"\n", RACK_X)).unwrap();
    let swap = |p: [f64; 3]| [p[1] - 3.0 + 2.0, p[0] - 2.0 + 3.0, p[2]];
    let racks = |w: &World| {
        let mut o = w.obstacles();
        o.retain(|o| o.kind == ObstacleKind::Rack);
        o
    };
    let (ox, oy) = (racks(&along_x), racks(&along_y));
    assert_eq!(ox.len(), 2);
    for (a, b) in ox.iter().zip(&oy) {
        assert_eq!(swap(a.center_m), b.center_m);
        let [hx, hy, hz] = a.half_extents_m;
        assert_eq!([hy, hx, hz], b.half_extents_m);
    }
    let (mx, my) = (
        crate::steel::rack_members(&along_x.racks[0]),
        crate::steel::rack_members(&along_y.racks[0]),
    );
    assert_eq!(mx.len(), my.len());
    for (a, b) in mx.iter().zip(&my) {
        assert_eq!((swap(a.a), swap(a.b)), (b.a, b.b));
    }
}

/// Generic steel members: each bad part is one message naming the member and field;
/// a good one adds dipoles after every other part's.
#[test]
fn generic_steel_members_are_checked_and_expanded_last() {
    let member = "[[steel]]\nname = \"rail\"\na_m = [1.0, 1.0, -0.1]\nb_m = [8.0, 6.0, -0.1]\n\
                  section_cm2 = 20.0\nwidth_m = 0.1\nmaterial = \"steel\"\n";
    let world = World::from_str(&format!("{HALL}{member}")).unwrap();
    let dipoles = crate::steel::world_dipoles(&world);
    // 0.3 m from the sensor plane the spacing is 0.1 + 0.3 × 0.3 = 0.19 m.
    assert!(dipoles.len() >= 45, "a 8.6 m member: {}", dipoles.len());
    assert!(dipoles.iter().all(|d| (d.position[2] + 0.1).abs() < 1e-12));
    for (from, to, expected) in [
        (
            "b_m = [8.0, 6.0, -0.1]",
            "b_m = [8.0, nan, -0.1]",
            "steel 'rail' b_m[1] must be in",
        ),
        (
            "section_cm2 = 20.0",
            "section_cm2 = -1.0",
            "steel 'rail' section_cm2 must be a positive",
        ),
        (
            "width_m = 0.1",
            "width_m = 0.0",
            "steel 'rail' width_m must be a positive",
        ),
        (
            "\"steel\"\n",
            "\"tin\"\n",
            "steel 'rail' uses unknown material 'tin'",
        ),
        (
            "b_m = [8.0, 6.0, -0.1]",
            "b_m = [1.0, 1.0, -0.1]",
            "steel 'rail': a_m and b_m coincide",
        ),
    ] {
        let e = message(&member.replace(from, to));
        assert!(e.contains(expected), "{e}");
    }
}
