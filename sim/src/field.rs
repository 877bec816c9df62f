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
//! Dipoles are stored as a structure of arrays padded to [`LANES`], and the sum runs
//! over fixed lanes of eight so that the compiler vectorises it. The same kernel is
//! compiled for AVX-512, AVX2 and the baseline target and chosen at run time; since
//! Rust never contracts `a * b + c` into an FMA and every lane is summed in the same
//! order, all three give bitwise the same result, so logs do not depend on the CPU.

use serde::{Deserialize, Serialize};

/// μ0 / 4π in T·m/A.
pub const MU0_OVER_4PI: f64 = 1e-7;
/// μ0 in T·m/A (the SI value to the precision anyone measures steel with).
pub const MU0: f64 = 4.0 * std::f64::consts::PI * 1e-7;

/// Width of the summation lanes.
pub const LANES: usize = 8;

/// Sources closer than this to an evaluation point (m) are skipped: a point dipole's
/// field is singular at its own position, and no sensor sits inside steel.
const MIN_DISTANCE_M: f64 = 1e-4;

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
        let mut set = Self { len: dipoles.len(), ..Default::default() };
        for v in [&mut set.x, &mut set.y, &mut set.z, &mut set.mx, &mut set.my, &mut set.mz] {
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
            set.x.push(1e6);
            set.y.push(1e6);
            set.z.push(1e6);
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
        (kernels().field)(self, p)
    }

    /// The dipoles' flux density at `p` (T) and its gradient (T/m).
    pub fn field_and_gradient(&self, p: [f64; 3]) -> FieldSample {
        (kernels().field_grad)(self, p)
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
        Self { earth, dipoles: DipoleSet::new(dipoles) }
    }

    /// Flux density at `p_in_map` (T, map frame).
    pub fn field(&self, p_in_map: [f64; 3]) -> [f64; 3] {
        let b = self.dipoles.field(p_in_map);
        [b[0] + self.earth[0], b[1] + self.earth[1], b[2] + self.earth[2]]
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
    let r = [p[0] - d.position[0], p[1] - d.position[1], p[2] - d.position[2]];
    let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    let rn = r2.sqrt();
    let m_dot_r = d.moment[0] * r[0] + d.moment[1] * r[1] + d.moment[2] * r[2];
    let mut b = [0.0; 3];
    for i in 0..3 {
        b[i] = MU0_OVER_4PI * (3.0 * r[i] * m_dot_r / rn.powi(5) - d.moment[i] / rn.powi(3));
    }
    b
}

struct Kernels {
    field: fn(&DipoleSet, [f64; 3]) -> [f64; 3],
    field_grad: fn(&DipoleSet, [f64; 3]) -> FieldSample,
}

fn kernels() -> &'static Kernels {
    static KERNELS: std::sync::OnceLock<Kernels> = std::sync::OnceLock::new();
    KERNELS.get_or_init(select_kernels)
}

/// The name of the kernel family chosen for this CPU (for benchmarks and notes).
pub fn kernel_name() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return "avx512";
        }
        if std::is_x86_feature_detected!("avx2") {
            return "avx2";
        }
    }
    "baseline"
}

fn select_kernels() -> Kernels {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return Kernels { field: x86::field_avx512, field_grad: x86::field_grad_avx512 };
        }
        if std::is_x86_feature_detected!("avx2") {
            return Kernels { field: x86::field_avx2, field_grad: x86::field_grad_avx2 };
        }
    }
    Kernels { field: field_kernel, field_grad: field_grad_kernel }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;

    // SAFETY of the wrappers: each is only selected after `is_x86_feature_detected!`
    // confirmed its target feature.
    pub fn field_avx512(s: &DipoleSet, p: [f64; 3]) -> [f64; 3] {
        #[target_feature(enable = "avx512f")]
        unsafe fn inner(s: &DipoleSet, p: [f64; 3]) -> [f64; 3] {
            field_kernel(s, p)
        }
        unsafe { inner(s, p) }
    }
    pub fn field_grad_avx512(s: &DipoleSet, p: [f64; 3]) -> FieldSample {
        #[target_feature(enable = "avx512f")]
        unsafe fn inner(s: &DipoleSet, p: [f64; 3]) -> FieldSample {
            field_grad_kernel(s, p)
        }
        unsafe { inner(s, p) }
    }
    pub fn field_avx2(s: &DipoleSet, p: [f64; 3]) -> [f64; 3] {
        #[target_feature(enable = "avx2")]
        unsafe fn inner(s: &DipoleSet, p: [f64; 3]) -> [f64; 3] {
            field_kernel(s, p)
        }
        unsafe { inner(s, p) }
    }
    pub fn field_grad_avx2(s: &DipoleSet, p: [f64; 3]) -> FieldSample {
        #[target_feature(enable = "avx2")]
        unsafe fn inner(s: &DipoleSet, p: [f64; 3]) -> FieldSample {
            field_grad_kernel(s, p)
        }
        unsafe { inner(s, p) }
    }
}

type Lanes = [f64; LANES];

#[inline(always)]
fn lanes(v: &[f64]) -> impl Iterator<Item = &Lanes> {
    v.chunks_exact(LANES).map(|c| <&Lanes>::try_from(c).unwrap_or(&[0.0; LANES]))
}

#[inline(always)]
fn chunks(s: &DipoleSet) -> impl Iterator<Item = (&Lanes, &Lanes, &Lanes, &Lanes, &Lanes, &Lanes)> {
    lanes(&s.x)
        .zip(lanes(&s.y))
        .zip(lanes(&s.z))
        .zip(lanes(&s.mx))
        .zip(lanes(&s.my))
        .zip(lanes(&s.mz))
        .map(|(((((x, y), z), mx), my), mz)| (x, y, z, mx, my, mz))
}

#[inline(always)]
fn field_kernel(s: &DipoleSet, p: [f64; 3]) -> [f64; 3] {
    let (mut bx, mut by, mut bz) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
    for (x, y, z, mx, my, mz) in chunks(s) {
        for l in 0..LANES {
            let (rx, ry, rz) = (p[0] - x[l], p[1] - y[l], p[2] - z[l]);
            let r2 = rx * rx + ry * ry + rz * rz;
            let inv_r = if r2 > MIN_DISTANCE_M * MIN_DISTANCE_M { 1.0 / r2.sqrt() } else { 0.0 };
            let inv_r2 = inv_r * inv_r;
            let inv_r3 = inv_r2 * inv_r;
            let k = 3.0 * (mx[l] * rx + my[l] * ry + mz[l] * rz) * inv_r2;
            bx[l] += (k * rx - mx[l]) * inv_r3;
            by[l] += (k * ry - my[l]) * inv_r3;
            bz[l] += (k * rz - mz[l]) * inv_r3;
        }
    }
    [reduce(&bx) * MU0_OVER_4PI, reduce(&by) * MU0_OVER_4PI, reduce(&bz) * MU0_OVER_4PI]
}

#[inline(always)]
fn field_grad_kernel(s: &DipoleSet, p: [f64; 3]) -> FieldSample {
    // Accumulators: b (3) and the six distinct entries of the symmetric gradient.
    let mut acc = [[0.0; LANES]; 9];
    for (x, y, z, mx, my, mz) in chunks(s) {
        for l in 0..LANES {
            let (rx, ry, rz) = (p[0] - x[l], p[1] - y[l], p[2] - z[l]);
            let r2 = rx * rx + ry * ry + rz * rz;
            let inv_r = if r2 > MIN_DISTANCE_M * MIN_DISTANCE_M { 1.0 / r2.sqrt() } else { 0.0 };
            let inv_r2 = inv_r * inv_r;
            let inv_r3 = inv_r2 * inv_r;
            let inv_r5 = inv_r3 * inv_r2;
            let (m0, m1, m2) = (mx[l], my[l], mz[l]);
            let mr = m0 * rx + m1 * ry + m2 * rz;
            let k = 3.0 * mr * inv_r2;
            acc[0][l] += (k * rx - m0) * inv_r3;
            acc[1][l] += (k * ry - m1) * inv_r3;
            acc[2][l] += (k * rz - m2) * inv_r3;
            // 3 (m_i r_j + m_j r_i + mr δ_ij) / r⁵ − 15 mr r_i r_j / r⁷
            let a = 3.0 * inv_r5;
            let c = 15.0 * mr * inv_r5 * inv_r2;
            acc[3][l] += a * (2.0 * m0 * rx + mr) - c * rx * rx;
            acc[4][l] += a * (2.0 * m1 * ry + mr) - c * ry * ry;
            acc[5][l] += a * (2.0 * m2 * rz + mr) - c * rz * rz;
            acc[6][l] += a * (m0 * ry + m1 * rx) - c * rx * ry;
            acc[7][l] += a * (m0 * rz + m2 * rx) - c * rx * rz;
            acc[8][l] += a * (m1 * rz + m2 * ry) - c * ry * rz;
        }
    }
    let v: [f64; 9] = std::array::from_fn(|i| reduce(&acc[i]) * MU0_OVER_4PI);
    FieldSample {
        b: [v[0], v[1], v[2]],
        grad: [[v[3], v[6], v[7]], [v[6], v[4], v[8]], [v[7], v[8], v[5]]],
    }
}

/// Pairwise lane sum in a fixed order.
#[inline(always)]
fn reduce(v: &Lanes) -> f64 {
    ((v[0] + v[4]) + (v[2] + v[6])) + ((v[1] + v[5]) + (v[3] + v[7]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_dipoles(n: usize, seed: u64) -> Vec<Dipole> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        (0..n)
            .map(|_| Dipole {
                position: std::array::from_fn(|_| rng.random_range(-3.0..3.0)),
                moment: std::array::from_fn(|_| rng.random_range(-5.0..5.0)),
            })
            .collect()
    }

    #[test]
    fn single_dipole_matches_closed_form_on_axis_and_equator() {
        // On the axis: B = μ0/4π · 2m / r³; on the equator: −μ0/4π · m / r³.
        let d = Dipole { position: [1.0, 2.0, 0.5], moment: [0.0, 0.0, 3.0] };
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
                assert!((got[i] - want[i]).abs() <= 1e-12 * scale, "{got:?} vs {want:?}");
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
                    assert!((s.grad[i][j] - fd).abs() < 1e-6 * scale, "∂B{i}/∂p{j}: {} vs {fd}", s.grad[i][j]);
                }
            }
            let trace = s.grad[0][0] + s.grad[1][1] + s.grad[2][2];
            assert!(trace.abs() < 1e-12 * s.grad[0][0].abs().max(1e-12), "divergence-free");
        }
    }

    #[test]
    fn every_kernel_gives_the_same_bits() {
        let dipoles = random_dipoles(101, 3);
        let set = DipoleSet::new(&dipoles);
        let p = [0.25, 0.5, 3.3];
        let reference = field_kernel(&set, p);
        assert_eq!(set.field(p), reference, "dispatched kernel ({})", kernel_name());
        assert_eq!(set.field_and_gradient(p), field_grad_kernel(&set, p));
    }

    #[test]
    fn a_point_on_a_dipole_is_finite() {
        let set = DipoleSet::new(&random_dipoles(3, 4));
        let on = set.get(1).unwrap().position;
        assert!(set.field(on).iter().all(|v| v.is_finite()));
    }
}
