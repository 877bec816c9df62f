//! Test scenarios shared by the estimators' unit tests: an informative synthetic
//! floor, and the kidnapping run on it (the robustness issue's criterion).

use nalgebra::{Matrix3, Vector3};

use crate::localizer::{rot_z, wrap, Estimate, Planar};
use crate::map::GridMap;
use crate::roslac::TrackState;
use magsim_msgs::Calibration;

/// A floor with anomalies of several µT over tens of centimetres: Earth's field
/// plus seeded dipoles half a metre below the floor, sampled on a grid map.
pub fn informative_floor() -> (GridMap, impl Fn([f64; 3]) -> Vector3<f64> + Clone) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let dipoles: Vec<(Vector3<f64>, Vector3<f64>)> = (0..120)
        .map(|_| {
            let p = Vector3::new(
                rng.random_range(0.0..20.0),
                rng.random_range(0.0..20.0),
                -0.3,
            );
            let m = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ) * 20.0;
            (p, m)
        })
        .collect();
    let field = move |p: [f64; 3]| {
        let mut b = Vector3::new(18.0, 4.0, -42.0);
        for (q, m) in &dipoles {
            b += dipole_ut(Vector3::from(p) - q, *m);
        }
        b
    };
    let f = field.clone();
    let map = GridMap::sample(
        [0.0, 0.0],
        0.1,
        201,
        201,
        vec![0.05, 0.15, 0.25],
        "dipoles",
        move |p| f(p).into(),
    );
    (map, field)
}

/// The field of a point dipole of moment `m` (A·m²) at offset `r` (m) from it, µT.
fn dipole_ut(r: Vector3<f64>, m: Vector3<f64>) -> Vector3<f64> {
    let d = r.norm();
    let u = r / d;
    // µ0/4π = 1e-7 T·m/A; ×1e6 for µT.
    (u * (3.0 * m.dot(&u)) - m) * (0.1 / d.powi(3))
}

/// A four-sensor array driving a 5 m circle at 1 m/s on [`informative_floor`],
/// started 2 m and 30° off, then teleported 2 m after a minute without odometry
/// knowing (readings with 0.2 µT noise, 100 Hz, two minutes).
pub struct Kidnap<F> {
    pub map: GridMap,
    field: F,
    pub extrinsics: Vec<(Matrix3<f64>, Vector3<f64>)>,
    pub z0: f64,
    /// Each sensor's θ (identity: ideal sensors).
    pub distortion: Vec<Calibration>,
}

/// Per frame: time (s), position error (m), state.
pub type KidnapLog = Vec<(f64, f64, Option<TrackState>)>;

const CENTRE: [f64; 2] = [10.0, 10.0];
const RADIUS_M: f64 = 5.0;
const SPEED_MPS: f64 = 1.0;
const RATE_HZ: f64 = 100.0;
const KIDNAP_S: f64 = 60.0;
const RUN_S: f64 = 120.0;

impl Kidnap<()> {
    #[allow(clippy::new_ret_no_self)]
    pub fn new() -> Kidnap<impl Fn([f64; 3]) -> Vector3<f64> + Clone> {
        let (map, field) = informative_floor();
        Kidnap {
            map,
            field,
            extrinsics: [(0.2, 0.15), (0.2, -0.15), (-0.2, 0.15), (-0.2, -0.15)]
                .iter()
                .map(|&(x, y)| (Matrix3::identity(), Vector3::new(x, y, 0.1)))
                .collect(),
            z0: 0.05,
            distortion: vec![Calibration::identity(); 4],
        }
    }
}

impl<F: Fn([f64; 3]) -> Vector3<f64>> Kidnap<F> {
    /// The same run read by sensors of hard iron 5–9 µT and soft iron a few
    /// per cent off the identity, each its own.
    pub fn distorted(self) -> Self {
        let theta = |b: [f64; 3], scale: [f64; 3], cross: f64| Calibration {
            c: Matrix3::from_diagonal(&Vector3::from(scale))
                + Matrix3::new(0.0, cross, 0.0, -cross, 0.0, 0.5 * cross, 0.0, 0.0, 0.0),
            b_ut: Vector3::from(b),
        };
        Self {
            distortion: vec![
                theta([6.0, -4.0, 3.0], [1.04, 0.97, 1.01], 0.02),
                theta([-8.0, 2.0, 5.0], [0.96, 1.03, 0.98], -0.03),
                theta([3.0, 7.0, -6.0], [1.02, 1.05, 0.95], 0.01),
                theta([-5.0, -6.0, -4.0], [0.98, 1.01, 1.03], -0.02),
            ],
            ..self
        }
    }

    /// The circle, as odometry sees it (in its own frame, without the kidnap).
    fn circle(t: f64) -> Planar {
        let a = SPEED_MPS * t / RADIUS_M;
        Planar::new(
            CENTRE[0] + RADIUS_M * a.cos(),
            CENTRE[1] + RADIUS_M * a.sin(),
            wrap(a + std::f64::consts::FRAC_PI_2),
        )
    }

    fn true_pose(t: f64, kidnapped: bool) -> Planar {
        let p = Self::circle(t);
        match kidnapped && t >= KIDNAP_S {
            true => Planar::new(p.x + 1.6, p.y - 1.2, p.yaw), // 2 m, in map
            false => p,
        }
    }

    /// Where the run starts.
    pub fn true_start(&self) -> Planar {
        Self::circle(0.0)
    }

    /// The estimator's start: 2 m and 30° off.
    pub fn start(&self) -> Planar {
        Self::circle(0.0).compose(&Planar::new(1.2, 1.6, 30f64.to_radians()))
    }

    /// Drive the run through `step(odometry, readings)`.
    pub fn run(&self, step: impl FnMut(Planar, &[Option<Vector3<f64>>]) -> Estimate) -> KidnapLog {
        self.drive(true, step)
    }

    /// The same circle without the kidnap.
    pub fn run_without_kidnap(
        &self,
        step: impl FnMut(Planar, &[Option<Vector3<f64>>]) -> Estimate,
    ) -> KidnapLog {
        self.drive(false, step)
    }

    fn drive(
        &self,
        kidnapped: bool,
        mut step: impl FnMut(Planar, &[Option<Vector3<f64>>]) -> Estimate,
    ) -> KidnapLog {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.2).unwrap();
        let mut log = Vec::new();
        for k in 0..(RUN_S * RATE_HZ) as usize {
            let t = k as f64 / RATE_HZ;
            let x = Self::true_pose(t, kidnapped);
            let readings: Vec<Option<Vector3<f64>>> = self
                .extrinsics
                .iter()
                .zip(&self.distortion)
                .map(|((r, p), theta)| {
                    let at = rot_z(x.yaw) * p + Vector3::new(x.x, x.y, self.z0);
                    let b = (self.field)([at.x, at.y, at.z]);
                    let b_sensor = (rot_z(x.yaw) * r).transpose() * b;
                    let raw = theta.distort(&b_sensor);
                    Some(raw + Vector3::from_fn(|_, _| noise.sample(&mut rng)))
                })
                .collect();
            let e = step(Self::circle(t), &readings);
            let err = ((e.pose.x - x.x).powi(2) + (e.pose.y - x.y).powi(2)).sqrt();
            log.push((t, err, e.health.map(|h| h.state)));
        }
        log
    }

    /// The wrong start and the kidnap: each is declared `lost` within 5 s and
    /// tracking regained within 30 s ([`Self::assert_recovered_from`]).
    pub fn assert_detected_and_recovered(&self, log: &KidnapLog) {
        self.assert_recovered_from(log, &[(0.0, "wrong start"), (KIDNAP_S, "kidnap")]);
    }

    /// The kidnap alone (for an estimator started where the robot is), and no
    /// loss declared before it.
    pub fn assert_kidnap_detected_and_recovered(&self, log: &KidnapLog) {
        let before = log.iter().filter(|(t, ..)| *t < KIDNAP_S);
        assert!(
            before
                .clone()
                .all(|(_, err, s)| *err < 0.2 && *s != Some(TrackState::Lost)),
            "before the kidnap: {:?}",
            before
                .filter(|(_, err, s)| *err >= 0.2 || *s == Some(TrackState::Lost))
                .take(5)
                .collect::<Vec<_>>()
        );
        self.assert_recovered_from(log, &[(KIDNAP_S, "kidnap")]);
    }

    /// Each event (its time, its name) is declared `lost` within 5 s and
    /// tracking regained within 30 s: from some instant on, the error stays under
    /// 0.2 m and the state is never `lost` again until the next event (or the end),
    /// and it is `tracking` at that instant (a `degraded` frame later, where one
    /// window's residuals were large, is not a loss).
    fn assert_recovered_from(&self, log: &KidnapLog, events: &[(f64, &str)]) {
        for &(from, what) in events {
            let lost_at = log
                .iter()
                .find(|(t, _, s)| *t >= from && *s == Some(TrackState::Lost))
                .map(|(t, ..)| t - from);
            assert!(
                lost_at.is_some_and(|t| t <= 5.0),
                "{what}: lost declared after {lost_at:?} s"
            );
            let until = if from == 0.0 { KIDNAP_S } else { f64::INFINITY };
            let regained = log
                .iter()
                .filter(|(t, ..)| *t >= from && *t < until)
                .rev()
                .take_while(|(_, err, s)| *err < 0.2 && *s != Some(TrackState::Lost))
                .filter(|(.., s)| *s == Some(TrackState::Tracking))
                .last()
                .map(|(t, ..)| t - from);
            assert!(
                regained.is_some_and(|t| t <= 30.0),
                "{what}: tracking regained after {regained:?} s; errors {:?}",
                log.iter()
                    .filter(|(t, ..)| *t >= from && *t < until)
                    .step_by(200)
                    .map(|(t, e, s)| format!("{t:.0}s {e:.2}m {s:?}"))
                    .collect::<Vec<_>>()
            );
        }
    }
}

/// A 20 m floor whose horizontal field varies by several µT (the pose is well
/// told) and whose vertical field is −45 µT plus `vertical` (µT, of the point).
pub fn floor_with_vertical(name: &str, vertical: impl Fn([f64; 3]) -> f64 + Sync) -> GridMap {
    GridMap::sample([0.0, 0.0], 0.1, 201, 201, vec![0.0, 0.1, 0.2], name, |p| {
        [
            20.0 + 3.0 * (0.9 * p[0]).sin(),
            5.0 + 3.0 * (0.8 * p[1]).cos(),
            -45.0 + vertical(p),
        ]
    })
}

/// [`floor_with_vertical`] whose vertical field varies by 0.5 µT (amplitude):
/// for a level array the vertical column of C is excited by that alone, about
/// three times the variance of 0.2 µT of noise, so plain least squares
/// shrinks C_zz by about a quarter ([`crate::reading_noise`]).
pub fn weak_vertical_floor() -> GridMap {
    floor_with_vertical("weak vertical", |p| 0.5 * (0.7 * p[0] + 0.5 * p[1]).sin())
}

/// Pose at `t` s of a Lissajous drive over the middle of a 20 m floor at about
/// 1 m/s, heading along the path.
pub fn lissajous(t: f64) -> Planar {
    let (x, y) = (10.0 + 8.0 * (0.09 * t).sin(), 10.0 + 8.0 * (0.13 * t).sin());
    let (dx, dy) = (0.72 * (0.09 * t).cos(), 1.04 * (0.13 * t).cos());
    Planar::new(x, y, dy.atan2(dx))
}

/// Drive `step` (a localizer's) over [`weak_vertical_floor`] along
/// [`lissajous`] for `seconds`, with exact odometry and readings of the map at
/// the true pose plus 0.2 µT of noise, 100 Hz; the last estimate.
pub fn drive_weak_vertical(
    map: &GridMap,
    extrinsics: &[crate::sensor_model::Mounting],
    z0: f64,
    seconds: f64,
    mut step: impl FnMut(Planar, &[Option<Vector3<f64>>]) -> Estimate,
) -> Estimate {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let noise = Normal::new(0.0, 0.2).expect("σ > 0");
    let mut last = None;
    for k in 0..(seconds * RATE_HZ) as usize {
        let pose = lissajous(k as f64 / RATE_HZ);
        let readings: Vec<_> = extrinsics
            .iter()
            .map(|m| {
                let (b, _) = crate::sensor_model::field_only(map, &pose, z0, m);
                Some(b + Vector3::from_fn(|_, _| noise.sample(&mut rng)))
            })
            .collect();
        last = Some(step(pose, &readings));
    }
    last.expect("a drive of at least one frame")
}

/// What a filter's run over [`drive_weak_vertical`] for 120 s must show: it
/// ends within 6 cm of the truth, i.e. it tracked (RoSLAC 0.053 m with its
/// odometry prior per travel, 0.049 m with the per-frame one before it); its
/// own θ (`own`, what it tracks with) has C_zz shrunk by the readings' noise,
/// about 0.04 / (0.125 + 0.04) ≈ a quarter, with b_z taking the rest of the
/// vertical field; the θ it reports keeps both near the truth (θ = I, 0).
pub fn assert_weak_vertical_reported(
    last: &Estimate,
    own: &[magsim_msgs::calibration::Calibration],
) {
    let truth = lissajous(119.99);
    assert!(
        (last.pose.x - truth.x).hypot(last.pose.y - truth.y) < 0.06,
        "lost: {:?} against {:?}",
        last.pose,
        truth
    );
    assert_eq!(own.len(), last.calibration.len());
    for (own, reported) in own.iter().zip(&last.calibration) {
        assert!(own.c[(2, 2)] < 0.85, "its own: {}", own.c);
        assert!(own.b_ut.z < -5.0, "its own: {}", own.b_ut);
        assert!(
            (reported.c[(2, 2)] - 1.0).abs() < 0.05,
            "reported: {}",
            reported.c
        );
        assert!(reported.b_ut.z.abs() < 2.0, "reported: {}", reported.b_ut);
    }
}
