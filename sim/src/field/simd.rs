//! The dipole-sum kernels: fixed lanes of [`LANES`] that the compiler vectorises,
//! compiled for AVX-512, AVX2 and the baseline target and chosen at run time. Rust
//! never contracts `a * b + c` into an FMA and every lane is summed in the same
//! order, so all three give bitwise the same result.

use super::{DipoleSet, FieldSample, LANES, MU0_OVER_4PI};

/// Sources closer than this to an evaluation point (m) are skipped: a point dipole's
/// field is singular at its own position, and no sensor sits inside steel.
const MIN_DISTANCE_M: f64 = 1e-4;

/// The kernels [`DipoleSet::field`] and [`DipoleSet::field_and_gradient`] call.
pub(super) struct Kernels {
    pub(super) field: fn(&DipoleSet, [f64; 3]) -> [f64; 3],
    pub(super) field_grad: fn(&DipoleSet, [f64; 3]) -> FieldSample,
}

pub(super) fn kernels() -> &'static Kernels {
    static KERNELS: std::sync::OnceLock<Kernels> = std::sync::OnceLock::new();
    KERNELS.get_or_init(select_kernels)
}

/// `MAGSIM_FIELD_KERNEL=baseline|avx2|avx512` sets the widest kernel tried (for
/// benchmarks); results are bitwise the same whichever runs. Unset, the widest is
/// chosen by vendor, from `cargo bench --bench field` on both:
/// - Intel: AVX2. On the Xeons measured here AVX-512 was no faster on one core (529
///   vs 552 M evaluations/s) and scaled worse on two (643 M/s against AVX2's
///   1.06 G/s), as wide vectors lower the clock.
/// - AMD: AVX-512. Zen 4 and later run it without lowering the clock, and on an
///   EPYC here it gave 861 against 393 M/s on one core and 1.58 against 0.57 G/s on
///   two.
fn kernel_cap() -> u8 {
    match std::env::var("MAGSIM_FIELD_KERNEL").as_deref() {
        Ok("baseline") => 0,
        Ok("avx2") => 1,
        Ok("avx512") => 2,
        _ if is_amd() => 2,
        _ => 1,
    }
}

/// Whether the CPU's vendor string (CPUID leaf 0) is AMD's.
fn is_amd() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: CPUID leaf 0 exists on every x86-64 CPU.
        #[allow(unused_unsafe)]
        let leaf = unsafe { std::arch::x86_64::__cpuid(0) };
        // The vendor string is EBX, EDX, ECX: "Auth" "enti" "cAMD".
        [leaf.ebx, leaf.edx, leaf.ecx] == [*b"Auth", *b"enti", *b"cAMD"].map(u32::from_le_bytes)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The name of the kernel family chosen for this CPU (for benchmarks and notes).
pub fn kernel_name() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if kernel_cap() >= 2 && std::is_x86_feature_detected!("avx512f") {
            return "avx512";
        }
        if kernel_cap() >= 1 && std::is_x86_feature_detected!("avx2") {
            return "avx2";
        }
    }
    "baseline"
}

fn select_kernels() -> Kernels {
    #[cfg(target_arch = "x86_64")]
    {
        if kernel_cap() >= 2 && std::is_x86_feature_detected!("avx512f") {
            return Kernels {
                field: x86::field_avx512,
                field_grad: x86::field_grad_avx512,
            };
        }
        if kernel_cap() >= 1 && std::is_x86_feature_detected!("avx2") {
            return Kernels {
                field: x86::field_avx2,
                field_grad: x86::field_grad_avx2,
            };
        }
    }
    Kernels {
        field: field_kernel,
        field_grad: field_grad_kernel,
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;

    /// A kernel compiled with a target feature. SAFETY: each wrapper is selected
    /// only after `is_x86_feature_detected!` confirmed its feature.
    macro_rules! with_feature {
        ($name:ident, $feature:literal, $kernel:ident, $out:ty) => {
            pub fn $name(s: &DipoleSet, p: [f64; 3]) -> $out {
                #[target_feature(enable = $feature)]
                unsafe fn inner(s: &DipoleSet, p: [f64; 3]) -> $out {
                    $kernel(s, p)
                }
                unsafe { inner(s, p) }
            }
        };
    }

    with_feature!(field_avx512, "avx512f", field_kernel, [f64; 3]);
    with_feature!(field_grad_avx512, "avx512f", field_grad_kernel, FieldSample);
    with_feature!(field_avx2, "avx2", field_kernel, [f64; 3]);
    with_feature!(field_grad_avx2, "avx2", field_grad_kernel, FieldSample);
}

type Lanes = [f64; LANES];

#[inline(always)]
fn lanes(v: &[f64]) -> impl Iterator<Item = &Lanes> {
    v.chunks_exact(LANES)
        .map(|c| <&Lanes>::try_from(c).unwrap_or(&[0.0; LANES]))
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
            let inv_r = if r2 > MIN_DISTANCE_M * MIN_DISTANCE_M {
                1.0 / r2.sqrt()
            } else {
                0.0
            };
            let inv_r2 = inv_r * inv_r;
            let inv_r3 = inv_r2 * inv_r;
            let k = 3.0 * (mx[l] * rx + my[l] * ry + mz[l] * rz) * inv_r2;
            bx[l] += (k * rx - mx[l]) * inv_r3;
            by[l] += (k * ry - my[l]) * inv_r3;
            bz[l] += (k * rz - mz[l]) * inv_r3;
        }
    }
    [
        reduce(&bx) * MU0_OVER_4PI,
        reduce(&by) * MU0_OVER_4PI,
        reduce(&bz) * MU0_OVER_4PI,
    ]
}

#[inline(always)]
fn field_grad_kernel(s: &DipoleSet, p: [f64; 3]) -> FieldSample {
    // Accumulators: b (3) and the six distinct entries of the symmetric gradient.
    let mut acc = [[0.0; LANES]; 9];
    for (x, y, z, mx, my, mz) in chunks(s) {
        for l in 0..LANES {
            let (rx, ry, rz) = (p[0] - x[l], p[1] - y[l], p[2] - z[l]);
            let r2 = rx * rx + ry * ry + rz * rz;
            let inv_r = if r2 > MIN_DISTANCE_M * MIN_DISTANCE_M {
                1.0 / r2.sqrt()
            } else {
                0.0
            };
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
    use super::super::random_dipoles;
    use super::*;

    #[test]
    fn every_kernel_gives_the_same_bits() {
        let dipoles = random_dipoles(101, 3);
        let set = DipoleSet::new(&dipoles);
        let p = [0.25, 0.5, 3.3];
        let reference = field_kernel(&set, p);
        assert_eq!(
            set.field(p),
            reference,
            "dispatched kernel ({})",
            kernel_name()
        );
        assert_eq!(set.field_and_gradient(p), field_grad_kernel(&set, p));
    }

    #[test]
    fn a_point_on_a_dipole_is_finite() {
        let set = DipoleSet::new(&random_dipoles(3, 4));
        let on = set.get(1).unwrap().position;
        assert!(set.field(on).iter().all(|v| v.is_finite()));
    }
}
