//! Route following: pure pursuit along the route's polyline, turning in place
//! where the path bends sharply (a skid steer can), and the skid-steer mixing of
//! (v, ω) into left and right wheel speeds.
//!
//! The follower steers by the true pose, as a robot's navigation stack with a
//! LiDAR would; the estimator never sees it.

use crate::world::Route;

/// Follower settings.
#[derive(Clone, Copy, Debug)]
pub struct FollowerConfig {
    /// Look-ahead distance along the path, m. Default 0.6.
    pub lookahead_m: f64,
    /// Heading error above which the robot stops and turns in place, rad. Default 0.6.
    pub turn_in_place_rad: f64,
    /// Yaw rate of a turn in place, rad/s. Default 1.0.
    pub turn_rate_rad_s: f64,
    /// Acceleration limit, m/s². Default 0.8.
    pub accel_mps2: f64,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        Self {
            lookahead_m: 0.6,
            turn_in_place_rad: 0.6,
            turn_rate_rad_s: 1.0,
            accel_mps2: 0.8,
        }
    }
}

/// A pure-pursuit follower over one route (looping if the route is closed).
#[derive(Clone, Debug)]
pub struct Follower {
    path: Polyline,
    closed: bool,
    /// Keep lapping a closed route (a run with a duration); otherwise stop after one lap.
    keep_lapping: bool,
    speed: f64,
    config: FollowerConfig,
    /// Arc length driven so far along the path (grows past one lap on closed routes).
    progress_m: f64,
    v_cmd: f64,
}

/// What the follower asks of the drive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// Forward speed, m/s.
    pub v: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
}

impl Follower {
    pub fn new(route: &Route, config: FollowerConfig, keep_lapping: bool) -> Self {
        let mut points = route.waypoints_m.clone();
        if route.closed {
            points.push(route.waypoints_m[0]);
        }
        Self {
            path: Polyline::new(points),
            closed: route.closed,
            keep_lapping,
            speed: route.speed_mps,
            config,
            progress_m: 0.0,
            v_cmd: 0.0,
        }
    }

    /// The start pose (x, y, yaw): the first waypoint, facing the second.
    pub fn start_pose(&self) -> [f64; 3] {
        let (a, b) = (self.path.points[0], self.path.points[1]);
        [a[0], a[1], (b[1] - a[1]).atan2(b[0] - a[0])]
    }

    /// One lap's length, m.
    pub fn lap_length_m(&self) -> f64 {
        self.path.length_m()
    }

    pub fn progress_m(&self) -> f64 {
        self.progress_m
    }

    /// True once the route's end is reached (one lap of a closed route, unless lapping).
    pub fn finished(&self) -> bool {
        !(self.closed && self.keep_lapping) && self.progress_m >= self.lap_length_m() - 0.05
    }

    /// The command for the robot at (x, y, yaw), `dt` s after the last one.
    pub fn command(&mut self, x: f64, y: f64, yaw: f64, dt: f64) -> Command {
        self.progress_m = self.project([x, y]);
        if self.finished() {
            self.v_cmd = 0.0;
            return Command { v: 0.0, omega: 0.0 };
        }
        let target = self.point_at(self.progress_m + self.config.lookahead_m);
        let (dx, dy) = (target[0] - x, target[1] - y);
        let alpha = wrap(dy.atan2(dx) - yaw);
        let remaining = if self.closed && self.keep_lapping {
            f64::INFINITY
        } else {
            self.lap_length_m() - self.progress_m
        };
        // Slow for the end of the route and before sharp corners.
        let corner = self.distance_to_sharp_corner();
        let v_target = if alpha.abs() > self.config.turn_in_place_rad {
            0.0
        } else {
            let brake = |d: f64| (2.0 * self.config.accel_mps2 * d.max(0.0)).sqrt();
            (self.speed * alpha.cos())
                .min(brake(remaining))
                .min(brake(corner) + 0.15)
                .max(0.0)
        };
        let dv = self.config.accel_mps2 * dt;
        self.v_cmd = v_target.clamp(self.v_cmd - dv, self.v_cmd + dv);
        let omega = if alpha.abs() > self.config.turn_in_place_rad || self.v_cmd < 0.05 {
            (2.0 * alpha).clamp(-self.config.turn_rate_rad_s, self.config.turn_rate_rad_s)
        } else {
            // Pure pursuit: curvature 2 sin α / L.
            2.0 * self.v_cmd * alpha.sin() / self.config.lookahead_m
        };
        Command {
            v: self.v_cmd,
            omega,
        }
    }

    /// Arc length to the next vertex where the path turns by more than 30°.
    fn distance_to_sharp_corner(&self) -> f64 {
        let lap = self.lap_length_m();
        let s = if self.closed {
            self.progress_m % lap
        } else {
            self.progress_m
        };
        let n = self.path.points.len();
        for k in 1..n.saturating_sub(1) + usize::from(self.closed) {
            let i = k % (n - 1);
            let at = self.path.cumulative[k.min(n - 1)];
            if at < s {
                continue;
            }
            let prev = self.path.points[(i + n - 2) % (n - 1)];
            let (here, next) = (self.path.points[i], self.path.points[i + 1]);
            let turn = wrap(
                (next[1] - here[1]).atan2(next[0] - here[0])
                    - (here[1] - prev[1]).atan2(here[0] - prev[0]),
            );
            if turn.abs() > 0.5 {
                return at - s;
            }
        }
        f64::INFINITY
    }

    /// Nearest arc length to `p`, searched only a little behind and ahead of the
    /// current progress so that crossings of the route do not make it jump.
    fn project(&self, p: [f64; 2]) -> f64 {
        let lap = self.lap_length_m();
        let (lo, hi) = (self.progress_m - 0.5, self.progress_m + 1.5);
        let mut best = (f64::INFINITY, self.progress_m);
        let laps = if self.closed {
            (self.progress_m / lap).floor()
        } else {
            0.0
        };
        for lap_index in [laps, laps + 1.0] {
            let offset = lap_index * lap;
            for i in 0..self.path.points.len() - 1 {
                let (s0, s1) = (
                    self.path.cumulative[i] + offset,
                    self.path.cumulative[i + 1] + offset,
                );
                if s1 < lo || s0 > hi {
                    continue;
                }
                let (a, b) = (self.path.points[i], self.path.points[i + 1]);
                let len = s1 - s0;
                let t = if len > 0.0 {
                    (((p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1])) / (len * len))
                        .clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let s = (s0 + t * len).clamp(lo, hi);
                let q = self.point_at(s);
                let d = dist(p, q);
                if d < best.0 {
                    best = (d, s);
                }
            }
            if !self.closed {
                break;
            }
        }
        best.1
            .max(self.progress_m)
            .min(if self.closed && self.keep_lapping {
                f64::INFINITY
            } else {
                lap
            })
    }

    /// The path point at arc length `s` (wrapping on closed routes, clamped on open).
    pub fn point_at(&self, s: f64) -> [f64; 2] {
        let s = if self.closed {
            s.rem_euclid(self.lap_length_m())
        } else {
            s
        };
        self.path.point_at(s)
    }
}

/// A polyline of two or more points with its arc lengths: the path of a
/// [`Follower`] and of a mover ([`crate::disturbance`]).
#[derive(Clone, Debug)]
pub struct Polyline {
    points: Vec<[f64; 2]>,
    /// Arc length at each point, m.
    cumulative: Vec<f64>,
}

impl Polyline {
    pub fn new(points: Vec<[f64; 2]>) -> Self {
        let mut cumulative = vec![0.0];
        for w in points.windows(2) {
            let last = *cumulative.last().unwrap_or(&0.0);
            cumulative.push(last + dist(w[0], w[1]));
        }
        Self { points, cumulative }
    }

    /// Its length, m.
    pub fn length_m(&self) -> f64 {
        *self.cumulative.last().unwrap_or(&0.0)
    }

    /// The point at arc length `s`, clamped to the ends.
    pub fn point_at(&self, s: f64) -> [f64; 2] {
        let s = s.clamp(0.0, self.length_m());
        let i = self.segment_at(s);
        let (a, b) = (self.points[i], self.points[i + 1]);
        let len = self.cumulative[i + 1] - self.cumulative[i];
        let t = if len > 0.0 {
            (s - self.cumulative[i]) / len
        } else {
            0.0
        };
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    }

    /// The heading (rad, from +x) of the segment that holds arc length `s`, clamped
    /// to the ends; 0 for a segment of no length.
    pub fn heading_at(&self, s: f64) -> f64 {
        let i = self.segment_at(s.clamp(0.0, self.length_m()));
        let (a, b) = (self.points[i], self.points[i + 1]);
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// The index of the segment that holds arc length `s` (already clamped).
    fn segment_at(&self, s: f64) -> usize {
        self.cumulative
            .partition_point(|&c| c <= s)
            .saturating_sub(1)
            .min(self.points.len() - 2)
    }
}

/// Skid-steer mixing: wheel speeds (rad/s) for (v, ω), with an effective track.
pub fn wheel_speeds(
    cmd: Command,
    wheel_radius_m: f64,
    effective_track_m: f64,
    max_rad_s: f64,
) -> (f64, f64) {
    let left = (cmd.v - cmd.omega * effective_track_m / 2.0) / wheel_radius_m;
    let right = (cmd.v + cmd.omega * effective_track_m / 2.0) / wheel_radius_m;
    let scale = (left.abs().max(right.abs()) / max_rad_s).max(1.0);
    (left / scale, right / scale)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
}

pub fn wrap(a: f64) -> f64 {
    let mut a = a.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::RouteKind;

    fn square(closed: bool) -> Route {
        Route {
            name: "sq".into(),
            kind: RouteKind::Localization,
            speed_mps: 1.0,
            closed,
            waypoints_m: vec![[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]],
        }
    }

    #[test]
    fn a_unicycle_follows_a_square_and_stops_at_the_end() {
        let mut f = Follower::new(&square(false), FollowerConfig::default(), false);
        let [mut x, mut y, mut yaw] = f.start_pose();
        let dt = 0.01;
        let mut worst: f64 = 0.0;
        for _ in 0..6000 {
            let c = f.command(x, y, yaw, dt);
            x += c.v * yaw.cos() * dt;
            y += c.v * yaw.sin() * dt;
            yaw += c.omega * dt;
            // Distance to the polyline (three sides).
            let d = [
                (y.abs(), (0.0..=4.0).contains(&x)),
                ((x - 4.0).abs(), (0.0..=4.0).contains(&y)),
                ((y - 4.0).abs(), (0.0..=4.0).contains(&x)),
            ]
            .iter()
            .filter(|(_, inside)| *inside)
            .map(|(d, _)| *d)
            .fold(f64::INFINITY, f64::min);
            if d.is_finite() {
                worst = worst.max(d);
            }
            if f.finished() {
                break;
            }
        }
        assert!(f.finished(), "reached the end");
        assert!(
            ((x - 0.0).powi(2) + (y - 4.0).powi(2)).sqrt() < 0.1,
            "ended at the last waypoint: {x} {y}"
        );
        assert!(worst < 0.2, "stayed within 0.2 m of the path: {worst}");
    }

    #[test]
    fn a_closed_route_loops() {
        let mut f = Follower::new(&square(true), FollowerConfig::default(), true);
        let [mut x, mut y, mut yaw] = f.start_pose();
        for _ in 0..8000 {
            let c = f.command(x, y, yaw, 0.01);
            x += c.v * yaw.cos() * 0.01;
            y += c.v * yaw.sin() * 0.01;
            yaw += c.omega * 0.01;
        }
        assert!(
            f.progress_m() > f.lap_length_m(),
            "more than a lap: {}",
            f.progress_m()
        );
        assert!(!f.finished());
    }

    #[test]
    fn mixing_respects_the_speed_limit() {
        let (l, r) = wheel_speeds(Command { v: 3.0, omega: 2.0 }, 0.12, 0.8, 25.0);
        assert!(l.abs() <= 25.0 + 1e-12 && r.abs() <= 25.0 + 1e-12);
        assert!(r > l);
    }
}
