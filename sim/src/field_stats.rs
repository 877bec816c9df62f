//! Field statistics at the sensor height: what makes a world comparable with a real
//! floor survey (|B| spread, how fast |B| changes under a moving sensor).
//!
//! Two samplings of a world's true field ([`floor_points`], [`route_points`]) and
//! the numbers drawn from any sequence of |B| values ([`Spread`], [`along_path`]), so
//! a log's readings (lab::field_stats) are summarised by the same code.
//!
//! The floor is sampled on a square grid restricted to where a sensor can be:
//! inside the walls and at least [`SENSOR_MARGIN_M`] outside every obstacle's
//! footprint. The gradient there is ‖∇|B|‖ = ‖Jᵀ B‖ / |B| from the field's analytic
//! Jacobian J, which is what a sensor moving in any direction at most sees.

use rayon::prelude::*;
use serde::Serialize;

use crate::field::FieldModel;
use crate::world::{Route, World};

/// Mean, standard deviation, extremes and quantiles of a set of values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Spread {
    pub count: usize,
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub median: f64,
    pub p90: f64,
}

impl Spread {
    /// `None` without a finite value (non-finite ones are skipped).
    pub fn of(values: &[f64]) -> Option<Self> {
        let mut v: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        Some(Self {
            count: v.len(),
            mean,
            std: var.sqrt(),
            min: v[0],
            max: v[v.len() - 1],
            median: quantile(&v, 0.5),
            p90: quantile(&v, 0.9),
        })
    }
}

/// Linear interpolation between the order statistics of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos - pos.floor());
    match sorted.get(i + 1) {
        Some(next) => sorted[i] * (1.0 - f) + next * f,
        None => sorted[i],
    }
}

/// How near an obstacle's footprint a sensor can come, m: a robot keeps the
/// 0.6 m route clearance with its centre, and a magnetometer sits at most 0.4 m
/// from it (the Scout Mini's are 0.2–0.35 m out). Without it a grid point a
/// centimetre from an upright's dipole would rule a floor's std (a 1/r³ spike).
pub const SENSOR_MARGIN_M: f64 = crate::world::ROUTE_CLEARANCE_M - 0.4;

/// Grid points over the drivable floor at `height_m`, `step_m` apart, in row order.
pub fn floor_points(world: &World, height_m: f64, step_m: f64) -> Vec<[f64; 3]> {
    let footprints: Vec<_> = world
        .obstacles()
        .into_iter()
        .filter(|o| o.kind != crate::world::ObstacleKind::Wall)
        .collect();
    let [sx, sy] = world.size_m;
    let (nx, ny) = (
        (sx / step_m).floor() as usize,
        (sy / step_m).floor() as usize,
    );
    let mut out = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let p = [
                (i as f64 + 0.5) * step_m,
                (j as f64 + 0.5) * step_m,
                height_m,
            ];
            let inside = |o: &crate::world::Obstacle| {
                (0..2).all(|k| (p[k] - o.center_m[k]).abs() < o.half_extents_m[k] + SENSOR_MARGIN_M)
            };
            if !footprints.iter().any(inside) {
                out.push(p);
            }
        }
    }
    out
}

/// Points `step_m` apart (of arc length) along one pass of a route, at `height_m`.
pub fn route_points(route: &Route, height_m: f64, step_m: f64) -> Vec<[f64; 3]> {
    let mut pts = route.waypoints_m.clone();
    if route.closed {
        pts.extend(route.waypoints_m.first().copied());
    }
    let mut out = Vec::new();
    let mut carry = 0.0;
    for w in pts.windows(2) {
        let (d, len) = (
            [w[1][0] - w[0][0], w[1][1] - w[0][1]],
            (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]),
        );
        let mut s = carry;
        while s < len {
            let t = s / len;
            out.push([w[0][0] + t * d[0], w[0][1] + t * d[1], height_m]);
            s += step_m;
        }
        carry = s - len;
    }
    out
}

/// |B| (µT) at every point.
pub fn magnitudes_ut(model: &FieldModel, points: &[[f64; 3]]) -> Vec<f64> {
    points
        .par_iter()
        .map(|&p| norm(model.field(p)) * 1e6)
        .collect()
}

/// ‖∇|B|‖ (µT/m) at every point.
pub fn magnitude_gradients_ut_per_m(model: &FieldModel, points: &[[f64; 3]]) -> Vec<f64> {
    points
        .par_iter()
        .map(|&p| {
            let s = model.field_and_gradient(p);
            let b = norm(s.b);
            let g: [f64; 3] =
                std::array::from_fn(|j| (0..3).map(|i| s.grad[i][j] * s.b[i]).sum::<f64>() / b);
            norm(g) * 1e6
        })
        .collect()
}

/// |Δ|B|| / Δs between successive samples of a path (µT/m), for samples at least
/// `min_step_m` apart (closer ones are skipped: a standing robot's readings say
/// nothing about a gradient, and their noise over a tiny Δs would dominate).
pub fn along_path(positions_m: &[[f64; 2]], b_ut: &[f64], min_step_m: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let mut last: Option<([f64; 2], f64)> = None;
    for (p, b) in positions_m.iter().zip(b_ut) {
        match last {
            None => last = Some((*p, *b)),
            Some((q, c)) => {
                let ds = (p[0] - q[0]).hypot(p[1] - q[1]);
                if ds >= min_step_m {
                    out.push((b - c).abs() / ds);
                    last = Some((*p, *b));
                }
            }
        }
    }
    out
}

/// The statistics of a world (or a log) at the sensor height.
#[derive(Clone, Debug, Serialize)]
pub struct FieldStats {
    /// Where the numbers come from (the world's name, or the log and its sensor).
    pub source: String,
    pub height_m: f64,
    /// The floor grid's step, m (`None` for a log).
    pub grid_step_m: Option<f64>,
    /// |B| over the floor grid (world) or along the route (log), µT.
    pub b_ut: Spread,
    /// ‖∇|B|‖ over the floor grid, µT/m (`None` for a log: readings have no gradient).
    pub gradient_ut_per_m: Option<Spread>,
    /// Fraction of the floor grid where ‖∇|B|‖ < 1 µT/m (`None` for a log).
    pub flat_fraction: Option<f64>,
    /// |B| along the route, µT: what a robot's sensor sees, and what a real
    /// survey's statistics are of (the floor's include the feet of the steel).
    pub route_b_ut: Option<Spread>,
    /// |Δ|B|| / Δs along the route, µT/m.
    pub along_route_ut_per_m: Option<Spread>,
}

/// Grid step of the floor statistics, m: a quarter of the 1 m lattice the slab
/// meshes' remanence varies on in the shipped worlds, and finer than the
/// 0.5–1.5 m survey pitch, so the grid resolves what a survey sees.
pub const FLOOR_STEP_M: f64 = 0.25;
/// Most floor points the statistics use: the grid coarsens past 0.25 m on floors
/// over 2500 m² so an 80 m hall takes seconds, not minutes.
pub const MAX_FLOOR_POINTS: f64 = 40_000.0;

/// The floor grid's step for a world, m.
pub fn floor_step_m(world: &World) -> f64 {
    FLOOR_STEP_M.max((world.size_m[0] * world.size_m[1] / MAX_FLOOR_POINTS).sqrt())
}

/// Path sampling of the along-route gradient, m: 5 cm, fine against the ~0.25 m
/// over which the field of steel 0.1–0.3 m below the sensor changes; a finer Δs
/// adds nothing but rounding.
pub const ROUTE_STEP_M: f64 = 0.05;

/// A world's statistics at `height_m`: the floor grid and its first localization
/// route (or its first route of any kind).
pub fn world_stats(world: &World, model: &FieldModel, height_m: f64) -> FieldStats {
    let floor = floor_points(world, height_m, floor_step_m(world));
    let b = magnitudes_ut(model, &floor);
    let g = magnitude_gradients_ut_per_m(model, &floor);
    let flat = g.iter().filter(|&&g| g < 1.0).count() as f64 / g.len().max(1) as f64;
    let route = world.default_route().ok().or(world.routes.first());
    let (route_b, along) = route.map_or((None, None), |r| {
        let pts = route_points(r, height_m, ROUTE_STEP_M);
        let b = magnitudes_ut(model, &pts);
        let xy: Vec<[f64; 2]> = pts.iter().map(|p| [p[0], p[1]]).collect();
        (
            Spread::of(&b),
            Spread::of(&along_path(&xy, &b, ROUTE_STEP_M * 0.5)),
        )
    });
    FieldStats {
        source: world.name.clone(),
        height_m,
        grid_step_m: Some(floor_step_m(world)),
        b_ut: Spread::of(&b).unwrap_or(EMPTY),
        gradient_ut_per_m: Spread::of(&g),
        flat_fraction: (!g.is_empty()).then_some(flat),
        route_b_ut: route_b,
        along_route_ut_per_m: along,
    }
}

/// The spread of no values (a world whose floor is all obstacle).
pub const EMPTY: Spread = Spread {
    count: 0,
    mean: f64::NAN,
    std: f64::NAN,
    min: f64::NAN,
    max: f64::NAN,
    median: f64::NAN,
    p90: f64::NAN,
};

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_and_quantiles_of_known_values() {
        let s = Spread::of(&[4.0, 1.0, 3.0, 2.0, f64::NAN, 5.0]).unwrap();
        assert_eq!((s.count, s.min, s.max, s.median), (5, 1.0, 5.0, 3.0));
        assert!((s.mean - 3.0).abs() < 1e-12 && (s.std - 2f64.sqrt()).abs() < 1e-12);
        assert!((s.p90 - 4.6).abs() < 1e-12);
        assert!(Spread::of(&[f64::NAN]).is_none());
    }

    #[test]
    fn along_path_gradient_of_a_linear_field_is_its_slope() {
        let xy: Vec<[f64; 2]> = (0..100).map(|i| [i as f64 * 0.01, 0.0]).collect();
        let b: Vec<f64> = xy.iter().map(|p| 50.0 + 3.0 * p[0]).collect();
        let g = along_path(&xy, &b, 0.049);
        assert_eq!(g.len(), 19);
        assert!(g.iter().all(|g| (g - 3.0).abs() < 1e-9), "{g:?}");
    }

    #[test]
    fn the_gradient_of_the_magnitude_matches_finite_differences() {
        let world = World::warehouse();
        let dipoles = crate::steel::world_dipoles(&world);
        let model = FieldModel::new(world.earth_field_t(), &dipoles);
        let p = [4.3, 9.7, 0.2];
        let g = magnitude_gradients_ut_per_m(&model, &[p])[0];
        let h = 1e-4;
        let fd: Vec<f64> = (0..3)
            .map(|k| {
                let (mut a, mut b) = (p, p);
                a[k] += h;
                b[k] -= h;
                (magnitudes_ut(&model, &[a])[0] - magnitudes_ut(&model, &[b])[0]) / (2.0 * h)
            })
            .collect();
        let fd = (fd[0] * fd[0] + fd[1] * fd[1] + fd[2] * fd[2]).sqrt();
        assert!((g - fd).abs() < 1e-3 * fd.max(1.0), "{g} vs {fd}");
    }
}
