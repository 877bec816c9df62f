//! The two routes of a generated world, built inside the plan's free rectangles so
//! they keep the clearance by construction (layout.rs): every segment stays within
//! one aisle's full-length rectangle (its v between the aisle's route limits) or
//! within one cross path (its u between the cross path's limits).

use rand::Rng;

use super::layout::{cm, Plan};
use crate::world::{Route, RouteKind};

/// The survey: every free interval covered by lines along u at most `pitch_m`
/// apart, boustrophedon, running through both cross paths; then lines along v
/// through each cross path at the same pitch.
pub fn survey(plan: &Plan, pitch_m: f64, speed_mps: f64) -> Route {
    let [lo_path, hi_path] = plan.cross_paths();
    let (u_a, u_b) = (lo_path[0], hi_path[1]);
    let mut uv = Vec::new();
    let mut forward = true;
    for v in plan
        .free_intervals()
        .iter()
        .flat_map(|&i| lines(i, pitch_m))
    {
        let (s, e) = if forward { (u_a, u_b) } else { (u_b, u_a) };
        uv.push([s, v]);
        uv.push([e, v]);
        forward = !forward;
    }
    // The robot is now at one cross path: sweep it, drive along the floor's edge
    // to the other and sweep that.
    let (v_a, v_b) = (
        plan.free_intervals()[0][0],
        plan.free_intervals().last().map_or(0.0, |i| i[1]),
    );
    let order = if forward {
        [lo_path, hi_path]
    } else {
        [hi_path, lo_path]
    };
    for path in order {
        // Start with the line nearest the robot.
        let mut us = lines(path, pitch_m);
        let at_u = uv.last().map_or(u_a, |p: &[f64; 2]| p[0]);
        if (us[us.len() - 1] - at_u).abs() < (us[0] - at_u).abs() {
            us.reverse();
        }
        for u in us {
            let last_v = uv.last().map_or(v_a, |p: &[f64; 2]| p[1]);
            let (s, e) = if (last_v - v_a).abs() < (last_v - v_b).abs() {
                (v_a, v_b)
            } else {
                (v_b, v_a)
            };
            uv.push([u, s]);
            uv.push([u, e]);
        }
    }
    Route {
        name: "survey".into(),
        kind: RouteKind::Survey,
        speed_mps,
        closed: false,
        waypoints_m: dedup(uv.iter().map(|p| plan.to_map(p[0], p[1])).collect()),
    }
}

/// A closed localization loop that does not follow the survey lines: through an
/// even number of aisles, each at an offset halfway between two survey lines, with
/// diagonals across the cross paths between them, and a zigzag through any aisle
/// or bay wide enough (3 m of route width or more).
pub fn localization(plan: &Plan, pitch_m: f64, speed_mps: f64, rng: &mut impl Rng) -> Route {
    let free = plan.free_intervals();
    let [lo_path, hi_path] = plan.cross_paths();
    let pairs = (free.len() / 2).max(1);
    let count = 2 * rng.random_range(1..=pairs);
    // Which aisles, in order of v (the first `count` of a shuffled list, sorted).
    let mut chosen: Vec<usize> = (0..free.len()).collect();
    for i in (1..chosen.len()).rev() {
        chosen.swap(i, rng.random_range(0..=i));
    }
    chosen.truncate(count.min(free.len()));
    chosen.sort_unstable();
    let mut uv = Vec::new();
    let span = [lo_path[1], hi_path[0]];
    for (k, &i) in chosen.iter().enumerate() {
        let interval = free[i];
        let ls = lines(interval, pitch_m);
        let j = rng.random_range(0..ls.len() - 1);
        let v = (ls[j] + ls[j + 1]) / 2.0;
        let u_lo = rng.random_range(lo_path[0]..=lo_path[1]);
        let u_hi = rng.random_range(hi_path[0]..=hi_path[1]);
        let mut leg = vec![[u_lo, v]];
        if interval[1] - interval[0] >= 3.0 {
            // Zigzag between the aisle's route limits every ~6 m.
            let n = ((span[1] - span[0]) / 6.0).floor().max(1.0) as usize;
            for z in 1..=n {
                let u = span[0] + (span[1] - span[0]) * z as f64 / (n + 1) as f64;
                let side = if z % 2 == 1 {
                    interval[0] + 0.3
                } else {
                    interval[1] - 0.3
                };
                leg.push([u, side]);
            }
        }
        leg.push([u_hi, v]);
        if k % 2 == 1 {
            leg.reverse();
        }
        uv.extend(leg);
    }
    Route {
        name: "loop".into(),
        kind: RouteKind::Localization,
        speed_mps,
        closed: true,
        waypoints_m: dedup(uv.iter().map(|p| plan.to_map(p[0], p[1])).collect()),
    }
}

/// Lines across an interval [lo, hi] at most `pitch_m` apart, both ends included
/// (at least two lines, so a loop always has a halfway offset between them).
fn lines(interval: [f64; 2], pitch_m: f64) -> Vec<f64> {
    let [lo, hi] = interval;
    let n = (((hi - lo) / pitch_m).ceil() as usize).max(1) + 1;
    (0..n)
        .map(|k| cm(lo + (hi - lo) * k as f64 / (n - 1) as f64))
        .collect()
}

/// Without repeated successive waypoints (a zero-length segment says nothing).
fn dedup(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.dedup();
    pts
}
