//! What the readings can tell: the information a magnetometer array carries about
//! its planar pose (Σ JᵀJ, paper Eq. 20–21) and about each sensor's calibration
//! (Σ HᵀH, Eq. 7 and 22–25), for one pose, along a route, and over a map.
//!
//! Pose information. For a sensor at pose x the predicted reading is
//! g(x) = R_sᵀ M(p_s(x)) and J = ∂g/∂(x, y, ψ) (3 × 3). Summed over the array
//! and divided by the reading variance, Σ JᵀJ / σ² is the Fisher information of
//! one frame about (x, y, ψ). Its xy block, divided by the number of readings,
//! has eigenvalues that are squared field gradients: the square root of the
//! smallest, the **weakest gradient** (µT/m), is the RMS change of the readings per
//! metre of displacement in the least informative floor direction. Where it is
//! small the field is flat in that direction and the readings cannot say where
//! along it the robot is; a map's own interpolation error and the calibration's
//! residual bias (tenths of a µT) then move the pose estimate by metres.
//!
//! Calibration information. The model `C B_raw + b = H(B_raw) θ` is linear in θ,
//! so Σ HᵀH over the readings a sensor saw is its information about θ. With C's
//! columns scaled by a nominal field (`FIELD_SCALE_UT`), the twelve eigenvalues
//! are comparable: 1 is "excited as much as a full-field rotation", 0 is
//! unobservable. A robot turning only about the vertical axis in a uniform field
//! leaves three directions at 0: each row's third C entry times the constant
//! vertical field is indistinguishable from that row's offset (C_r3 B_z ≈ b_r).
//! Field anomalies vary B_z and |B| from place to place and make all twelve
//! observable.

use nalgebra::{Matrix2, Matrix3, SMatrix, SymmetricEigen, Vector3};

use magsim_msgs::calibration::{regressor, M12, V12};

use crate::localizer::{rot_z, Planar};
use crate::map::GridMap;
use crate::sensor_model::{predict, Mounting};

/// Nominal field that scales C's entries in the calibration information, µT.
pub const FIELD_SCALE_UT: f64 = 50.0;

/// Accumulated pose information Σ JᵀJ (unweighted: divide by σ² for Fisher
/// information), over `readings` sensor readings.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseInformation {
    pub sum_jtj: Matrix3<f64>,
    pub readings: usize,
}

/// The eigen-structure of the floor-plane part of [`PoseInformation`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct XyConditioning {
    /// RMS gradient along the weakest and the strongest floor direction, µT/m.
    pub gradients_ut_per_m: [f64; 2],
    /// Unit floor directions of those two gradients (columns of a rotation).
    pub directions: Matrix2<f64>,
    /// RMS change of the readings per radian of heading, µT/rad.
    pub yaw_gradient_ut_per_rad: f64,
}

impl XyConditioning {
    pub fn weakest_ut_per_m(&self) -> f64 {
        self.gradients_ut_per_m[0]
    }
}

impl PoseInformation {
    pub fn add(&mut self, jacobian: &Matrix3<f64>) {
        self.add_product(&(jacobian.transpose() * jacobian));
    }

    /// Add one reading's JᵀJ, when the caller has it already.
    pub fn add_product(&mut self, jtj: &Matrix3<f64>) {
        self.sum_jtj += jtj;
        self.readings += 1;
    }

    /// Eigen-structure of the xy block, per reading (RMS gradients).
    pub fn conditioning(&self) -> XyConditioning {
        let n = self.readings.max(1) as f64;
        let xy = self.sum_jtj.fixed_view::<2, 2>(0, 0).into_owned() / n;
        let eig = SymmetricEigen::new(xy);
        let (lo, hi) = if eig.eigenvalues[0] <= eig.eigenvalues[1] {
            (0, 1)
        } else {
            (1, 0)
        };
        XyConditioning {
            gradients_ut_per_m: [
                eig.eigenvalues[lo].max(0.0).sqrt(),
                eig.eigenvalues[hi].max(0.0).sqrt(),
            ],
            directions: Matrix2::from_columns(&[
                eig.eigenvectors.column(lo).into_owned(),
                eig.eigenvectors.column(hi).into_owned(),
            ]),
            yaw_gradient_ut_per_rad: (self.sum_jtj[(2, 2)] / n).max(0.0).sqrt(),
        }
    }
}

/// One frame's pose information for the whole array at `pose`.
pub fn array_pose_information(
    map: &GridMap,
    extrinsics: &[Mounting],
    z0: f64,
    pose: &Planar,
) -> PoseInformation {
    let mut info = PoseInformation::default();
    for m in extrinsics {
        info.add(&predict(map, pose, z0, m).jacobian);
    }
    info
}

/// The weakest gradient of the array over the floor, at one heading: a grid of
/// `nx × ny` cells of side `step_m` from the map's origin (row-major, x fastest);
/// NaN where the array would reach off the map.
pub struct LocalizabilityGrid {
    pub origin_m: [f64; 2],
    pub step_m: f64,
    pub nx: usize,
    pub ny: usize,
    pub yaw: f64,
    pub weakest_ut_per_m: Vec<f64>,
}

pub fn localizability_grid(
    map: &GridMap,
    extrinsics: &[Mounting],
    z0: f64,
    yaw: f64,
    step_m: f64,
) -> LocalizabilityGrid {
    use rayon::prelude::*;
    let [[x0, x1], [y0, y1]] = map.extent();
    let nx = ((x1 - x0) / step_m).floor() as usize + 1;
    let ny = ((y1 - y0) / step_m).floor() as usize + 1;
    let reach = extrinsics
        .iter()
        .map(|(_, p)| p.xy().norm())
        .fold(0.0, f64::max);
    let weakest_ut_per_m = (0..nx * ny)
        .into_par_iter()
        .with_min_len(256)
        .map(|k| {
            let (x, y) = (x0 + (k % nx) as f64 * step_m, y0 + (k / nx) as f64 * step_m);
            if x - reach < x0 || x + reach > x1 || y - reach < y0 || y + reach > y1 {
                return f64::NAN;
            }
            array_pose_information(map, extrinsics, z0, &Planar::new(x, y, yaw))
                .conditioning()
                .weakest_ut_per_m()
        })
        .collect();
    LocalizabilityGrid {
        origin_m: [x0, y0],
        step_m,
        nx,
        ny,
        yaw,
        weakest_ut_per_m,
    }
}

/// Pose information along a route: the conditioning at each pose that lies on the
/// map, with the distance travelled to it (m).
pub fn along_route(
    map: &GridMap,
    extrinsics: &[Mounting],
    z0: f64,
    poses: &[Planar],
) -> Vec<(f64, XyConditioning)> {
    let mut out = Vec::new();
    let mut travelled = 0.0;
    let mut last: Option<&Planar> = None;
    for p in poses {
        if let Some(l) = last {
            travelled += ((p.x - l.x).powi(2) + (p.y - l.y).powi(2)).sqrt();
        }
        last = Some(p);
        if map.contains(p.x, p.y) {
            out.push((
                travelled,
                array_pose_information(map, extrinsics, z0, p).conditioning(),
            ));
        }
    }
    out
}

/// One sensor's calibration information along a route, for an ideal sensor (its
/// raw reading is the field in its frame; the information barely depends on a
/// real sensor's distortion): in the map's field, or, with `uniform`, in that
/// constant field (µT, map frame) under the same rotations.
pub fn calibration_along_route(
    map: &GridMap,
    extrinsic: &Mounting,
    z0: f64,
    poses: &[Planar],
    uniform: Option<Vector3<f64>>,
) -> CalibrationInformation {
    let (r_m, _) = extrinsic;
    let mut info = CalibrationInformation::default();
    for p in poses.iter().filter(|p| map.contains(p.x, p.y)) {
        let field = match uniform {
            Some(b) => (rot_z(p.yaw) * r_m).transpose() * b,
            None => predict(map, p, z0, extrinsic).field_ut,
        };
        info.add(&field);
    }
    info
}

/// Accumulated calibration information of one sensor, Σ H̃ᵀH̃ with H̃ the
/// regressor of Eq. 7 in units of [`FIELD_SCALE_UT`] (see `add`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationInformation {
    pub sum_hth: M12,
    pub readings: usize,
}

impl Default for CalibrationInformation {
    fn default() -> Self {
        Self {
            sum_hth: M12::zeros(),
            readings: 0,
        }
    }
}

/// Names of θ's twelve entries, in [`magsim_msgs::Calibration::theta`] order.
pub const THETA_NAMES: [&str; 12] = [
    "c11", "c12", "c13", "c21", "c22", "c23", "c31", "c32", "c33", "b1", "b2", "b3",
];

impl CalibrationInformation {
    /// Add one raw reading (µT).
    pub fn add(&mut self, raw_ut: &Vector3<f64>) {
        // In units of the nominal field: θ' = (C, b / FIELD_SCALE_UT) and outputs
        // over FIELD_SCALE_UT, so a C entry and an offset of the nominal field's
        // size weigh the same and eigenvalue 1 is a full-field excitation.
        let h = regressor(&(raw_ut / FIELD_SCALE_UT));
        self.sum_hth += h.transpose() * h;
        self.readings += 1;
    }

    /// Eigenvalues (ascending) and eigenvectors of the per-reading information.
    pub fn spectrum(&self) -> ([f64; 12], SMatrix<f64, 12, 12>) {
        let n = self.readings.max(1) as f64;
        let eig = SymmetricEigen::new(self.sum_hth / n);
        let mut order: Vec<usize> = (0..12).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let values = std::array::from_fn(|k| eig.eigenvalues[order[k]].max(0.0));
        let mut vectors = SMatrix::<f64, 12, 12>::zeros();
        for (k, &o) in order.iter().enumerate() {
            vectors.set_column(k, &eig.eigenvectors.column(o));
        }
        (values, vectors)
    }

    /// Directions with per-reading information below `threshold`: unobservable.
    pub fn unobservable(&self, threshold: f64) -> Vec<V12> {
        let (values, vectors) = self.spectrum();
        (0..12)
            .filter(|&k| values[k] < threshold)
            .map(|k| vectors.column(k).into_owned())
            .collect()
    }
}

/// Describe a θ direction by its largest entries, e.g. "0.71 c33 − 0.70 b3".
pub fn describe_direction(v: &V12) -> String {
    let mut idx: Vec<usize> = (0..12).collect();
    idx.sort_by(|&a, &b| v[b].abs().total_cmp(&v[a].abs()));
    let sign = if v[idx[0]] < 0.0 { -1.0 } else { 1.0 };
    let mut out = String::new();
    for &k in idx.iter().take(3) {
        let c = v[k] * sign;
        if c.abs() < 0.1 {
            break;
        }
        if out.is_empty() {
            out.push_str(&format!("{c:.2} {}", THETA_NAMES[k]));
        } else {
            let op = if c < 0.0 { '−' } else { '+' };
            out.push_str(&format!(" {op} {:.2} {}", c.abs(), THETA_NAMES[k]));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat_map(b: [f64; 3]) -> GridMap {
        GridMap::sample(
            [0.0, 0.0],
            0.1,
            60,
            60,
            vec![0.1, 0.2, 0.3],
            "flat",
            move |_| b,
        )
    }

    fn ring() -> Vec<Mounting> {
        (0..8)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 8.0;
                (
                    rot_z(0.3 * k as f64),
                    Vector3::new(0.25 * a.cos(), 0.25 * a.sin(), 0.08),
                )
            })
            .collect()
    }

    #[test]
    fn uniform_field_has_no_floor_information() {
        let map = flat_map([1.5, 20.3, -43.9]);
        let info = array_pose_information(&map, &ring(), 0.12, &Planar::new(3.0, 3.0, 0.4));
        let c = info.conditioning();
        assert!(c.gradients_ut_per_m[1] < 1e-9, "{c:?}");
        // Heading stays observable from the horizontal field's rotation.
        let horizontal = (1.5f64.powi(2) + 20.3f64.powi(2)).sqrt();
        assert!(
            (c.yaw_gradient_ut_per_rad - horizontal).abs() < 1e-6,
            "{c:?}"
        );
    }

    #[test]
    fn a_one_dimensional_field_is_degenerate_across_its_gradient() {
        // B varies along x only, at 5 µT/m in its x component.
        let map = GridMap::sample([0.0, 0.0], 0.1, 60, 60, vec![0.1, 0.2, 0.3], "ramp", |p| {
            [5.0 * p[0], 0.0, -44.0]
        });
        let info = array_pose_information(&map, &ring(), 0.12, &Planar::new(3.0, 3.0, 0.0));
        let c = info.conditioning();
        assert!(c.weakest_ut_per_m() < 1e-9, "{c:?}");
        assert!((c.gradients_ut_per_m[1] - 5.0).abs() < 1e-6, "{c:?}");
        // The weak direction is y, the strong one x.
        assert!(c.directions[(1, 0)].abs() > 0.999 && c.directions[(0, 1)].abs() > 0.999);
    }

    #[test]
    fn yaw_only_turning_in_a_uniform_field_leaves_three_directions_unobservable() {
        let earth = Vector3::new(1.5, 20.3, -43.9);
        let mut uniform = CalibrationInformation::default();
        let mut anomalous = CalibrationInformation::default();
        for k in 0..720 {
            let yaw = k as f64 * 0.05;
            let r = rot_z(yaw);
            uniform.add(&(r.transpose() * earth));
            // Driving over anomalies: the field changes with place, B_z too.
            let place = k as f64 * 0.02;
            let anomaly = Vector3::new(
                6.0 * (place * 1.7).sin(),
                4.0 * (place * 0.9).cos(),
                8.0 * (place * 1.3).sin(),
            );
            anomalous.add(&(r.transpose() * (earth + anomaly)));
        }
        let null = uniform.unobservable(1e-9);
        assert_eq!(null.len(), 3, "{:?}", uniform.spectrum().0);
        for v in &null {
            // Each null direction mixes a row's third C entry with its offset.
            let d = describe_direction(v);
            assert!(
                d.contains("c13") || d.contains("c23") || d.contains("c33"),
                "{d}"
            );
            assert!(d.contains('b'), "{d}");
        }
        assert!(
            anomalous.unobservable(1e-4).is_empty(),
            "{:?}",
            anomalous.spectrum().0
        );
    }
}
