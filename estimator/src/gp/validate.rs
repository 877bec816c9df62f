//! Validation of a map against readings it was not made from: survey lines held
//! out, or a second log; and the survey lines themselves (found from the route).
//!
//! A *line* is a straight run of the survey at least [`MIN_LINE_M`] long: the
//! track is cut wherever the heading leaves the run's starting heading by more
//! than [`TURN_RAD`]. Shorter runs (turns, connectors between lines) are not
//! lines: they always train the map.

use nalgebra::Vector3;

use crate::map::GridMap;

/// Least length of a line, m: shorter straight runs are connectors or turns.
pub const MIN_LINE_M: f64 = 2.0;
/// A heading change that ends a line, rad (30°).
pub const TURN_RAD: f64 = std::f64::consts::PI / 6.0;
/// Lines whose mean offsets differ by less than this are one track (the same
/// line driven twice), m: well above a path follower's cross-track error, well
/// below any survey pitch that would be thinned.
const SAME_TRACK_M: f64 = 0.1;
/// Lines within this of each other's direction are parallel (10°).
const PARALLEL_RAD: f64 = std::f64::consts::PI / 18.0;

/// The survey's lines: the line of each kept frame (None: a turn or connector).
pub struct Lines {
    pub of_frame: Vec<Option<usize>>,
    pub count: usize,
    /// Median gap between neighbouring parallel tracks, m (0 if none).
    pub pitch_m: f64,
    /// Each line's direction (rad in [0, π)) and mean offset along its normal, m.
    direction: Vec<f64>,
    centroid: Vec<[f64; 2]>,
}

/// Find the lines of a track of (x, y, yaw).
pub fn detect_lines(track: &[[f64; 3]]) -> Lines {
    let wrap = |a: f64| {
        (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    };
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    for k in 1..=track.len() {
        if k == track.len() || wrap(track[k][2] - track[start][2]).abs() > TURN_RAD {
            runs.push((start, k));
            start = k;
        }
    }
    let mut of_frame = vec![None; track.len()];
    let (mut direction, mut centroid) = (Vec::new(), Vec::new());
    for (a, b) in runs {
        let (p, q) = (track[a], track[b - 1]);
        let len = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
        if len < MIN_LINE_M {
            continue;
        }
        let id = direction.len();
        direction.push(
            (q[1] - p[1])
                .atan2(q[0] - p[0])
                .rem_euclid(std::f64::consts::PI),
        );
        let n = (b - a) as f64;
        centroid.push([
            track[a..b].iter().map(|t| t[0]).sum::<f64>() / n,
            track[a..b].iter().map(|t| t[1]).sum::<f64>() / n,
        ]);
        for f in &mut of_frame[a..b] {
            *f = Some(id);
        }
    }
    let mut lines = Lines {
        of_frame,
        count: direction.len(),
        pitch_m: 0.0,
        direction,
        centroid,
    };
    let gaps: Vec<f64> = lines
        .tracks()
        .iter()
        .flat_map(|g| g.windows(2).map(|w| w[1].0 - w[0].0).collect::<Vec<_>>())
        .collect();
    let mut gaps = gaps;
    gaps.sort_by(f64::total_cmp);
    lines.pitch_m = gaps.get(gaps.len() / 2).copied().unwrap_or(0.0);
    lines
}

impl Lines {
    /// Groups of parallel lines, each a list of tracks (offset m, its lines) sorted by offset.
    fn tracks(&self) -> Vec<Vec<(f64, Vec<usize>)>> {
        let mut groups: Vec<(f64, Vec<usize>)> = Vec::new();
        for (l, &d) in self.direction.iter().enumerate() {
            let close = |g: f64| {
                let diff = (d - g).rem_euclid(std::f64::consts::PI);
                diff.min(std::f64::consts::PI - diff) < PARALLEL_RAD
            };
            match groups.iter_mut().find(|(g, _)| close(*g)) {
                Some((_, members)) => members.push(l),
                None => groups.push((d, vec![l])),
            }
        }
        groups
            .into_iter()
            .map(|(d, members)| {
                let normal = [-d.sin(), d.cos()];
                let mut off: Vec<(f64, usize)> = members
                    .iter()
                    .map(|&l| {
                        (
                            self.centroid[l][0] * normal[0] + self.centroid[l][1] * normal[1],
                            l,
                        )
                    })
                    .collect();
                off.sort_by(|a, b| a.0.total_cmp(&b.0));
                let mut tracks: Vec<(f64, Vec<usize>)> = Vec::new();
                for (o, l) in off {
                    match tracks.last_mut() {
                        Some((to, ls)) if o - *to < SAME_TRACK_M => ls.push(l),
                        _ => tracks.push((o, vec![l])),
                    }
                }
                tracks
            })
            .collect()
    }

    /// Which lines to keep to thin the survey to `every` × its pitch: among parallel
    /// tracks sorted by offset, a track is kept when it lies at least
    /// (`every` − ½) pitches past the last kept one. `every` = 1 keeps all.
    pub fn keep_every(&self, every: usize) -> Vec<bool> {
        let mut keep = vec![every <= 1; self.count];
        if every <= 1 {
            return keep;
        }
        let gap = (every as f64 - 0.5) * self.pitch_m;
        for group in self.tracks() {
            let mut last: Option<f64> = None;
            for (o, ls) in group {
                if last.is_none_or(|l| o - l >= gap) {
                    last = Some(o);
                    for l in ls {
                        keep[l] = true;
                    }
                }
            }
        }
        keep
    }
}

/// Held-out errors of a map.
#[derive(Clone, Debug, Default)]
pub struct Metrics {
    /// Points compared, and how many of them lay off the map.
    pub n: usize,
    pub off_map: usize,
    /// RMSE per component (x, y, z) and of |B|, µT.
    pub rmse_ut: [f64; 3],
    pub rmse_norm_ut: f64,
    /// Fraction of component errors within 1σ and 2σ of the map's predictive σ
    /// (its node σ interpolated, with the model's noise σ_n added): 0.683 and
    /// 0.954 if σ is right.
    pub within_1sigma: f64,
    pub within_2sigma: f64,
}

/// One held-out point's error, for pictures: position and B_map − B_reading (µT).
pub type Residual = (Vector3<f64>, Vector3<f64>);

/// Compare `map` with readings `fields` at `positions`; `sigma_n_ut` is the
/// model's noise σ of one reading.
pub fn evaluate(
    map: &GridMap,
    sigma_n_ut: f64,
    positions: &[Vector3<f64>],
    fields: &[Vector3<f64>],
) -> (Metrics, Vec<Residual>) {
    let mut m = Metrics {
        n: positions.len(),
        ..Default::default()
    };
    let (mut se, mut se_norm, mut in1, mut in2) = ([0.0; 3], 0.0, 0usize, 0usize);
    let mut residuals = Vec::with_capacity(positions.len());
    for (p, b) in positions.iter().zip(fields) {
        let s = map.sample_at([p.x, p.y, p.z]);
        if !map.contains(p.x, p.y) {
            m.off_map += 1;
        }
        let e = s.b_ut - b;
        residuals.push((*p, e));
        let sigma = (s.sigma_ut.powi(2) + sigma_n_ut.powi(2)).sqrt();
        for c in 0..3 {
            se[c] += e[c] * e[c];
            in1 += usize::from(e[c].abs() <= sigma);
            in2 += usize::from(e[c].abs() <= 2.0 * sigma);
        }
        se_norm += (s.b_ut.norm() - b.norm()).powi(2);
    }
    let n = positions.len().max(1) as f64;
    m.rmse_ut = se.map(|v| (v / n).sqrt());
    m.rmse_norm_ut = (se_norm / n).sqrt();
    m.within_1sigma = in1 as f64 / (3.0 * n);
    m.within_2sigma = in2 as f64 / (3.0 * n);
    (m, residuals)
}

impl std::fmt::Display for Metrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} held-out readings ({} off the map): RMSE x {:.3} y {:.3} z {:.3} |B| {:.3} µT; within 1σ {:.1} % (68.3 if calibrated), 2σ {:.1} % (95.4)",
            self.n,
            self.off_map,
            self.rmse_ut[0],
            self.rmse_ut[1],
            self.rmse_ut[2],
            self.rmse_norm_ut,
            100.0 * self.within_1sigma,
            100.0 * self.within_2sigma
        )
    }
}
