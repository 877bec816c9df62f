//! Field synthesis: Earth's field plus a sum of point dipoles, with the analytic
//! gradient.
//!
//! For a dipole of moment m (A·m²) at q, the flux density at p, with r = p − q, is
//!
//! ```text
//! B(p) = μ0/4π · (3 r (m·r) / |r|⁵ − m / |r|³)                       (magpylib `Dipole`)
//! ∂B_i/∂p_j = μ0/4π · (3 (m_i r_j + m_j r_i + (m·r) δ_ij) / |r|⁵ − 15 (m·r) r_i r_j / |r|⁷)
//! ```
//!
//! The gradient is symmetric and traceless, as a curl- and divergence-free field's is.
//!
//! Dipoles are stored as a structure of arrays padded to [`LANES`]; the sum runs in
//! the kernels of `simd`, which give bitwise the same result on every CPU, so logs
//! do not depend on it. `tiles` accelerates the sum for many dipoles ([`TiledField`]).

use serde::{Deserialize, Serialize};

mod simd;
mod tiles;

pub use simd::kernel_name;
pub use tiles::{TileConfig, TiledField};

/// μ0 / 4π in T·m/A.
pub const MU0_OVER_4PI: f64 = 1e-7;
/// μ0 in T·m/A (the SI value to the precision anyone measures steel with).
pub const MU0: f64 = 4.0 * std::f64::consts::PI * 1e-7;

/// Width of the summation lanes.
pub const LANES: usize = 8;

/// Where the padding of a [`DipoleSet`] sits, m (each coordinate): far from any
/// world, with zero moment, so it contributes exactly zero.
const PADDING_POSITION_M: f64 = 1e6;
/// Fewest points one rayon task evaluates in [`DipoleSet::field_many`], so that
/// small jobs are not split into per-point tasks.
const FIELD_MANY_MIN_POINTS: usize = 16;

/// One point dipole, in the `map` frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dipole {
    /// Position, m.
    pub position: [f64; 3],
    /// Moment, A·m².
    pub moment: [f64; 3],
}

/// Flux density (T) and its gradient `grad[i][j] = ∂B_i/∂p_j` (T/m).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FieldSample {
    pub b: [f64; 3],
    pub grad: [[f64; 3]; 3],
}

/// Dipoles as a structure of arrays, padded with zero moments to a multiple of
/// [`LANES`].
#[derive(Clone, Debug, Default)]
pub struct DipoleSet {
    len: usize,
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    mx: Vec<f64>,
    my: Vec<f64>,
    mz: Vec<f64>,
}

impl DipoleSet {
    pub fn new(dipoles: &[Dipole]) -> Self {
        let padded = dipoles.len().div_ceil(LANES) * LANES;
        let mut set = Self {
            len: dipoles.len(),
            ..Default::default()
        };
        for v in [
            &mut set.x,
            &mut set.y,
            &mut set.z,
            &mut set.mx,
            &mut set.my,
            &mut set.mz,
        ] {
            v.reserve_exact(padded);
        }
        for d in dipoles {
            set.x.push(d.position[0]);
            set.y.push(d.position[1]);
            set.z.push(d.position[2]);
            set.mx.push(d.moment[0]);
            set.my.push(d.moment[1]);
            set.mz.push(d.moment[2]);
        }
        // Padding: zero moments far away contribute exactly zero.
        for _ in dipoles.len()..padded {
            set.x.push(PADDING_POSITION_M);
            set.y.push(PADDING_POSITION_M);
            set.z.push(PADDING_POSITION_M);
            set.mx.push(0.0);
            set.my.push(0.0);
            set.mz.push(0.0);
        }
        set
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn get(&self, i: usize) -> Option<Dipole> {
        (i < self.len).then(|| Dipole {
            position: [self.x[i], self.y[i], self.z[i]],
            moment: [self.mx[i], self.my[i], self.mz[i]],
        })
    }

    pub fn iter(&self) -> impl Iterator<Item = Dipole> + '_ {
        (0..self.len).filter_map(|i| self.get(i))
    }

    /// The dipoles' flux density at `p` (T).
    pub fn field(&self, p: [f64; 3]) -> [f64; 3] {
        (simd::kernels().field)(self, p)
    }

    /// The dipoles' flux density at `p` (T) and its gradient (T/m).
    pub fn field_and_gradient(&self, p: [f64; 3]) -> FieldSample {
        (simd::kernels().field_grad)(self, p)
    }

    /// The flux density at many points, spread over rayon's threads.
    pub fn field_many(&self, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
        use rayon::prelude::*;
        points
            .par_iter()
            .with_min_len(FIELD_MANY_MIN_POINTS)
            .map(|&p| self.field(p))
            .collect()
    }
}

/// Earth's field plus dipoles: the whole magnetic model of a world.
#[derive(Clone, Debug, Default)]
pub struct FieldModel {
    /// Earth's field in `map`, T.
    pub earth: [f64; 3],
    pub dipoles: DipoleSet,
}

impl FieldModel {
    pub fn new(earth: [f64; 3], dipoles: &[Dipole]) -> Self {
        Self {
            earth,
            dipoles: DipoleSet::new(dipoles),
        }
    }

    /// Flux density at `p_in_map` (T, map frame).
    pub fn field(&self, p_in_map: [f64; 3]) -> [f64; 3] {
        let b = self.dipoles.field(p_in_map);
        [
            b[0] + self.earth[0],
            b[1] + self.earth[1],
            b[2] + self.earth[2],
        ]
    }

    /// Flux density (T) and gradient (T/m) at `p_in_map`.
    pub fn field_and_gradient(&self, p_in_map: [f64; 3]) -> FieldSample {
        let mut s = self.dipoles.field_and_gradient(p_in_map);
        for (b, e) in s.b.iter_mut().zip(self.earth) {
            *b += e;
        }
        s
    }
}

/// The field of one dipole, written the plain way; the reference the kernels are
/// tested against.
pub fn dipole_field(d: &Dipole, p: [f64; 3]) -> [f64; 3] {
    let r = [
        p[0] - d.position[0],
        p[1] - d.position[1],
        p[2] - d.position[2],
    ];
    let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    let rn = r2.sqrt();
    let m_dot_r = d.moment[0] * r[0] + d.moment[1] * r[1] + d.moment[2] * r[2];
    let mut b = [0.0; 3];
    for i in 0..3 {
        b[i] = MU0_OVER_4PI * (3.0 * r[i] * m_dot_r / rn.powi(5) - d.moment[i] / rn.powi(3));
    }
    b
}

/// Random dipoles in a 6 m cube around the origin, for the kernels' tests.
#[cfg(test)]
fn random_dipoles(n: usize, seed: u64) -> Vec<Dipole> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| Dipole {
            position: std::array::from_fn(|_| rng.random_range(-3.0..3.0)),
            moment: std::array::from_fn(|_| rng.random_range(-5.0..5.0)),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_dipole_matches_closed_form_on_axis_and_equator() {
        // On the axis: B = μ0/4π · 2m / r³; on the equator: −μ0/4π · m / r³.
        let d = Dipole {
            position: [1.0, 2.0, 0.5],
            moment: [0.0, 0.0, 3.0],
        };
        let set = DipoleSet::new(&[d]);
        let r = 0.7;
        let axial = set.field([1.0, 2.0, 0.5 + r]);
        let expected = MU0_OVER_4PI * 2.0 * 3.0 / (r * r * r);
        assert!((axial[2] - expected).abs() < 1e-15 * expected.abs().max(1e-30) + 1e-22);
        assert!(axial[0].abs() < 1e-22 && axial[1].abs() < 1e-22);
        let equatorial = set.field([1.0 + r, 2.0, 0.5]);
        let expected = -MU0_OVER_4PI * 3.0 / (r * r * r);
        assert!((equatorial[2] - expected).abs() < 1e-12 * expected.abs());
    }

    #[test]
    fn kernel_sum_matches_plain_sum() {
        let dipoles = random_dipoles(37, 1);
        let set = DipoleSet::new(&dipoles);
        for p in [[0.3, -0.2, 4.0], [5.0, 5.0, 5.0], [-4.0, 0.1, 0.2]] {
            let got = set.field(p);
            let mut want = [0.0; 3];
            for d in &dipoles {
                let b = dipole_field(d, p);
                for i in 0..3 {
                    want[i] += b[i];
                }
            }
            let scale = want.iter().map(|v| v.abs()).fold(0.0, f64::max);
            for i in 0..3 {
                assert!(
                    (got[i] - want[i]).abs() <= 1e-12 * scale,
                    "{got:?} vs {want:?}"
                );
            }
            let with_grad = set.field_and_gradient(p);
            assert_eq!(with_grad.b, got, "both kernels sum b the same way");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let dipoles = random_dipoles(20, 2);
        let model = FieldModel::new([20e-6, 0.0, -45e-6], &dipoles);
        let h = 1e-5;
        for p in [[0.1, 0.2, 3.5], [4.0, -1.0, 0.3], [-3.5, 3.5, -3.6]] {
            let s = model.field_and_gradient(p);
            for j in 0..3 {
                let (mut pp, mut pm) = (p, p);
                pp[j] += h;
                pm[j] -= h;
                let (bp, bm) = (model.field(pp), model.field(pm));
                for i in 0..3 {
                    let fd = (bp[i] - bm[i]) / (2.0 * h);
                    let scale = s.grad.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
                    assert!(
                        (s.grad[i][j] - fd).abs() < 1e-6 * scale,
                        "∂B{i}/∂p{j}: {} vs {fd}",
                        s.grad[i][j]
                    );
                }
            }
            let trace = s.grad[0][0] + s.grad[1][1] + s.grad[2][2];
            assert!(
                trace.abs() < 1e-12 * s.grad[0][0].abs().max(1e-12),
                "divergence-free"
            );
        }
    }
}
