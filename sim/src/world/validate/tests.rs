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
