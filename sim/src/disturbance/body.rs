//! A mover's body against the building: the route check with its width, length
//! and turning disc.

/// Where a mover's body, driven along `route` (length along the route, width,
/// height: `size`), would meet an obstacle or leave the building, as a message;
/// `None` if it keeps clear. Along a segment it sweeps a rectangle as wide as the
/// body, reaching half its length past either end (it reverses there, or turns);
/// at an inner waypoint it turns in place and sweeps the disc of its half diagonal.
pub(super) fn body_collision<'o>(
    route: &[[f64; 2]],
    [length, width, _]: [f64; 3],
    obstacles: impl Iterator<Item = &'o crate::world::Obstacle> + Clone,
    building_m: [f64; 2],
) -> Option<String> {
    let (half_l, half_w) = (length / 2.0, width / 2.0);
    for (i, w) in route.windows(2).enumerate() {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let n = dx.hypot(dy);
        let u = if n > 0.0 {
            [dx / n, dy / n]
        } else {
            [1.0, 0.0]
        };
        let centre = [(w[0][0] + w[1][0]) / 2.0, (w[0][1] + w[1][1]) / 2.0];
        let swept = OrientedRect {
            centre,
            along: u,
            half: [n / 2.0 + half_l, half_w],
        };
        let segment = format!("route segment {i} ({:?} → {:?})", w[0], w[1]);
        if let Some(o) = obstacles.clone().find(|o| swept.overlaps(o)) {
            return Some(format!(
                "{segment}: its {width} m wide body meets a {:?} at ({:.2}, {:.2})",
                o.kind, o.center_m[0], o.center_m[1]
            ));
        }
        if !swept.inside(building_m) {
            return Some(format!("{segment}: its body leaves the building"));
        }
    }
    let radius = half_l.hypot(half_w);
    for (i, p) in route.iter().enumerate().take(route.len() - 1).skip(1) {
        let clear_of = |o: &crate::world::Obstacle| {
            let dx = ((p[0] - o.center_m[0]).abs() - o.half_extents_m[0]).max(0.0);
            let dy = ((p[1] - o.center_m[1]).abs() - o.half_extents_m[1]).max(0.0);
            dx.hypot(dy) >= radius
        };
        let inside = p[0] >= radius
            && p[1] >= radius
            && p[0] <= building_m[0] - radius
            && p[1] <= building_m[1] - radius;
        if let Some(o) = obstacles.clone().find(|o| !clear_of(o)) {
            return Some(format!(
                "turning at waypoint {i} ({p:?}) its body ({radius:.2} m half diagonal) meets a {:?} at ({:.2}, {:.2})",
                o.kind, o.center_m[0], o.center_m[1]
            ));
        }
        if !inside {
            return Some(format!(
                "turning at waypoint {i} ({p:?}) its body ({radius:.2} m half diagonal) leaves the building"
            ));
        }
    }
    None
}

/// A rectangle in the floor plane: its centre, the unit direction of its first
/// half-extent, and its half-extents along that direction and across it, m.
struct OrientedRect {
    centre: [f64; 2],
    along: [f64; 2],
    half: [f64; 2],
}

impl OrientedRect {
    /// Whether it meets an axis-aligned box's footprint (touching counts):
    /// separating-axis test on the four edge normals of the two.
    fn overlaps(&self, o: &crate::world::Obstacle) -> bool {
        let [ux, uy] = self.along;
        let axes = [[1.0, 0.0], [0.0, 1.0], [ux, uy], [-uy, ux]];
        axes.iter().all(|a| {
            let dot = |v: [f64; 2]| v[0] * a[0] + v[1] * a[1];
            let gap = (dot(self.centre) - dot([o.center_m[0], o.center_m[1]])).abs();
            let r_rect = self.half[0] * dot(self.along).abs() + self.half[1] * dot([-uy, ux]).abs();
            let r_box = o.half_extents_m[0] * a[0].abs() + o.half_extents_m[1] * a[1].abs();
            gap <= r_rect + r_box
        })
    }

    /// Whether all of it lies on the floor [0, x] × [0, y].
    fn inside(&self, [x, y]: [f64; 2]) -> bool {
        let [ux, uy] = self.along;
        let reach = [
            self.half[0] * ux.abs() + self.half[1] * uy.abs(),
            self.half[0] * uy.abs() + self.half[1] * ux.abs(),
        ];
        self.centre[0] - reach[0] >= 0.0
            && self.centre[1] - reach[1] >= 0.0
            && self.centre[0] + reach[0] <= x
            && self.centre[1] + reach[1] <= y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Obstacle, ObstacleKind};

    /// A 1 m square rack footprint centred at (5, 5).
    fn rack() -> Obstacle {
        Obstacle {
            center_m: [5.0, 5.0, 1.0],
            half_extents_m: [0.5, 0.5, 1.0],
            kind: ObstacleKind::Rack,
        }
    }

    fn check(route: &[[f64; 2]], size: [f64; 3]) -> Option<String> {
        body_collision(route, size, [rack()].iter(), [20.0, 20.0])
    }

    #[test]
    fn a_body_is_as_wide_as_its_size() {
        // The centre line passes 0.4 m from the rack's face: clear for a body 0.7 m
        // wide, not for one 0.9 m wide.
        let by = [[1.0, 4.1], [9.0, 4.1]];
        assert_eq!(check(&by, [2.0, 0.7, 2.0]), None);
        let refused = check(&by, [2.0, 0.9, 2.0]).unwrap();
        assert!(
            refused.contains("0.9 m wide body meets a Rack"),
            "{refused}"
        );
    }

    #[test]
    fn a_body_reaches_half_its_length_past_the_route_ends() {
        // A route ending 0.6 m before the rack's face: a 1 m long body stops short,
        // a 1.4 m long one reaches it.
        let towards = [[1.0, 5.0], [3.9, 5.0]];
        assert_eq!(check(&towards, [1.0, 0.5, 1.0]), None);
        assert!(check(&towards, [1.4, 0.5, 1.0]).is_some());
    }

    #[test]
    fn a_body_is_checked_along_a_diagonal_and_in_its_turns() {
        // A diagonal whose centre line misses the rack's corner by 0.2 m: the body's
        // side, 0.5 m out, does not.
        // The line y = x + c is 0.2 m from the corner (4.5, 5.5), above it.
        let c = 1.0 + 0.2 * std::f64::consts::SQRT_2;
        let diagonal = [[2.0, 2.0 + c], [6.0, 6.0 + c]];
        assert_eq!(check(&diagonal, [0.2, 0.2, 1.0]), None);
        assert!(check(&diagonal, [1.0, 1.0, 1.0]).is_some());
        // A right-angle turn 1.0 m from the rack's corner (diagonally): a straight
        // run past it is clear, but turning in place sweeps the half diagonal.
        let corner = [[2.0, 3.8], [3.8, 3.8], [3.8, 2.0]];
        let size = [2.2, 0.4, 1.0];
        let turn = check(&corner, size).unwrap();
        assert!(turn.contains("turning at waypoint 1"), "{turn}");
    }

    #[test]
    fn a_body_stays_inside_the_building() {
        let along_wall = [[2.0, 0.4], [10.0, 0.4]];
        let refused = check(&along_wall, [1.0, 1.0, 1.0]).unwrap();
        assert!(refused.contains("leaves the building"), "{refused}");
        assert_eq!(check(&along_wall, [1.0, 0.6, 1.0]), None);
    }
}
