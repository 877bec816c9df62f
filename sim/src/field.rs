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

    /// The flux density at many points, spread over rayon's threads.
    pub fn field_many(&self, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
        use rayon::prelude::*;
        points
            .par_iter()
            .with_min_len(16)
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

/// Settings of the far-field acceleration ([`TiledField`]).
#[derive(Clone, Copy, Debug)]
pub struct TileConfig {
    /// Side of a square tile, m. Default 2.5.
    pub tile_m: f64,
    /// Dipoles within this horizontal distance of a tile are summed exactly, m. Default 2.5.
    pub near_m: f64,
    /// Height band the tiles cover, m; points outside it are summed exactly.
    /// Default [0, 0.6] (sensors on ground robots, maps at sensor height).
    pub z_range_m: [f64; 2],
    /// Chebyshev nodes per axis (x, y, z). Default (7, 7, 4).
    pub nodes: [usize; 3],
}

impl Default for TileConfig {
    fn default() -> Self {
        Self {
            tile_m: 2.5,
            near_m: 2.5,
            z_range_m: [0.0, 0.6],
            nodes: [7, 7, 4],
        }
    }
}

/// The field of many dipoles, fast: per floor tile, dipoles near the tile are summed
/// exactly and the rest, which are at least `near_m` away and so vary smoothly over
/// the tile, are replaced by a tensor Chebyshev interpolant of their summed field.
///
/// Its error is that of interpolating a function analytic well beyond the tile: for
/// the defaults (2.5 m tiles, 2.5 m near zone, 7 × 7 × 4 nodes) the documented bound
/// is 1e-10 T and 2e-6 of the field (on the warehouse 4.3e-11 T, 9e-7, was the worst
/// found over random points), 2000 times below the 0.2 µT noise. The unit test
/// `tiled_field_matches_the_exact_sum` and magpylib (tests/interop.rs) check it.
/// Tiles are built when first visited.
pub struct TiledField {
    exact: FieldModel,
    config: TileConfig,
    origin: [f64; 2],
    counts: [usize; 2],
    tiles: Vec<std::sync::OnceLock<Tile>>,
    /// Coarser tiles (4× the side, 3× the near zone) that give this level's tiles the
    /// field of their most distant sources, so building a tile sums only the sources
    /// within the coarse near zone.
    coarse: Option<Box<TiledField>>,
}

struct Tile {
    near: DipoleSet,
    /// Chebyshev coefficients of the far field, [component][i][j][k] flattened.
    coefficients: Vec<f64>,
    lo: [f64; 3],
    hi: [f64; 3],
}

impl TiledField {
    /// Cover the rectangle [x0, x1] × [y0, y1] (m) with tiles.
    pub fn new(exact: FieldModel, extent: [[f64; 2]; 2], config: TileConfig) -> Self {
        Self::with_levels(
            exact,
            extent,
            &[
                config,
                TileConfig {
                    tile_m: config.tile_m * 4.0,
                    near_m: config.near_m * 3.0,
                    nodes: [8, 8, 4],
                    ..config
                },
            ],
        )
    }

    /// A hierarchy, finest level first; each level's tile side must divide the next's.
    pub fn with_levels(exact: FieldModel, extent: [[f64; 2]; 2], levels: &[TileConfig]) -> Self {
        let mut coarse = None;
        for config in levels.iter().rev() {
            coarse = Some(Box::new(Self::level(
                exact.clone(),
                extent,
                *config,
                coarse,
            )));
        }
        *coarse.expect("at least one level")
    }

    fn level(
        exact: FieldModel,
        extent: [[f64; 2]; 2],
        config: TileConfig,
        coarse: Option<Box<TiledField>>,
    ) -> Self {
        let origin = [extent[0][0], extent[1][0]];
        let counts = [0, 1]
            .map(|a| (((extent[a][1] - extent[a][0]) / config.tile_m).ceil() as usize).max(1));
        let tiles = (0..counts[0] * counts[1])
            .map(|_| std::sync::OnceLock::new())
            .collect();
        Self {
            exact,
            config,
            origin,
            counts,
            tiles,
            coarse,
        }
    }

    pub fn exact(&self) -> &FieldModel {
        &self.exact
    }

    /// Flux density at `p_in_map`, T.
    pub fn field(&self, p: [f64; 3]) -> [f64; 3] {
        let Some(tile) = self.tile_of(p) else {
            return self.exact.field(p);
        };
        let tile = self.tiles[tile].get_or_init(|| self.build(tile));
        let near = tile.near.field(p);
        let far = tile.far_field(p, self.config.nodes);
        std::array::from_fn(|i| self.exact.earth[i] + near[i] + far[i])
    }

    /// Build, in the given order, the tiles that hold `points` (a generator passes
    /// its route so that tiles are ready before the robot gets there). Results do
    /// not depend on who builds a tile or when.
    pub fn prefetch(&self, points: &[[f64; 3]]) {
        use rayon::prelude::*;
        let mut seen = std::collections::BTreeSet::new();
        let order: Vec<usize> = points
            .iter()
            .filter_map(|&p| self.tile_of(p))
            .filter(|&i| seen.insert(i))
            .collect();
        // The first few tiles at once (the run starts there), then in small batches
        // along the route, each batch spread over rayon's threads.
        for batch in order.chunks(4) {
            batch.par_iter().for_each(|&i| {
                self.tiles[i].get_or_init(|| self.build(i));
            });
        }
    }

    fn tile_of(&self, p: [f64; 3]) -> Option<usize> {
        let [z0, z1] = self.config.z_range_m;
        if !(p[2] >= z0 && p[2] <= z1) {
            return None;
        }
        let ix = ((p[0] - self.origin[0]) / self.config.tile_m).floor();
        let iy = ((p[1] - self.origin[1]) / self.config.tile_m).floor();
        if !(ix >= 0.0
            && iy >= 0.0
            && (ix as usize) < self.counts[0]
            && (iy as usize) < self.counts[1])
        {
            return None;
        }
        Some(iy as usize * self.counts[0] + ix as usize)
    }

    fn build(&self, index: usize) -> Tile {
        let (ix, iy) = (index % self.counts[0], index / self.counts[0]);
        let t = self.config.tile_m;
        let lo = [
            self.origin[0] + ix as f64 * t,
            self.origin[1] + iy as f64 * t,
            self.config.z_range_m[0],
        ];
        let hi = [lo[0] + t, lo[1] + t, self.config.z_range_m[1]];
        // The sources to sum at the nodes: all of them, or on a fine level only those in
        // the coarse tile's near zone (the coarse interpolant covers the rest).
        let centre = [
            (lo[0] + hi[0]) / 2.0,
            (lo[1] + hi[1]) / 2.0,
            (lo[2] + hi[2]) / 2.0,
        ];
        let coarse_tile = self.coarse.as_ref().and_then(|c| {
            c.tile_of(centre)
                .map(|i| (c, c.tiles[i].get_or_init(|| c.build(i))))
        });
        let sources: Box<dyn Iterator<Item = Dipole>> = match coarse_tile {
            Some((_, tile)) => Box::new(tile.near.iter()),
            None => Box::new(self.exact.dipoles.iter()),
        };
        let (mut near, mut far) = (Vec::new(), Vec::new());
        for d in sources {
            let dx = (lo[0] - d.position[0]).max(d.position[0] - hi[0]).max(0.0);
            let dy = (lo[1] - d.position[1]).max(d.position[1] - hi[1]).max(0.0);
            if (dx * dx + dy * dy).sqrt() < self.config.near_m {
                near.push(d);
            } else {
                far.push(d);
            }
        }
        let far = DipoleSet::new(&far);
        let [nx, ny, nz] = self.config.nodes;
        let node = |n: usize, m: usize| (std::f64::consts::PI * (m as f64 + 0.5) / n as f64).cos();
        // Far field at the nodes, then the separable discrete cosine transform.
        let mut values = vec![0.0; 3 * nx * ny * nz];
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let u = [node(nx, i), node(ny, j), node(nz, k)];
                    let p: [f64; 3] =
                        std::array::from_fn(|a| lo[a] + (u[a] + 1.0) / 2.0 * (hi[a] - lo[a]));
                    let mut b = far.field(p);
                    if let Some((coarse, tile)) = coarse_tile {
                        let f = tile.far_field(p, coarse.config.nodes);
                        for c in 0..3 {
                            b[c] += f[c];
                        }
                    }
                    for c in 0..3 {
                        values[((c * nx + i) * ny + j) * nz + k] = b[c];
                    }
                }
            }
        }
        let coefficients = chebyshev_transform(&values, [nx, ny, nz]);
        Tile {
            near: DipoleSet::new(&near),
            coefficients,
            lo,
            hi,
        }
    }
}

impl Tile {
    fn far_field(&self, p: [f64; 3], [nx, ny, nz]: [usize; 3]) -> [f64; 3] {
        let u: [f64; 3] =
            std::array::from_fn(|a| 2.0 * (p[a] - self.lo[a]) / (self.hi[a] - self.lo[a]) - 1.0);
        let (tx, ty, tz) = (
            chebyshev_values(u[0], nx),
            chebyshev_values(u[1], ny),
            chebyshev_values(u[2], nz),
        );
        let mut b = [0.0; 3];
        for (c, bc) in b.iter_mut().enumerate() {
            let mut acc = 0.0;
            for i in 0..nx {
                for j in 0..ny {
                    let base = ((c * nx + i) * ny + j) * nz;
                    let w = tx[i] * ty[j];
                    let mut s = 0.0;
                    for k in 0..nz {
                        s += self.coefficients[base + k] * tz[k];
                    }
                    acc += w * s;
                }
            }
            *bc = acc;
        }
        b
    }
}

/// T_0(u) … T_{n−1}(u).
fn chebyshev_values(u: f64, n: usize) -> [f64; 16] {
    let mut t = [0.0; 16];
    t[0] = 1.0;
    if n > 1 {
        t[1] = u;
    }
    for k in 2..n.min(16) {
        t[k] = 2.0 * u * t[k - 1] - t[k - 2];
    }
    t
}

/// Coefficients of the interpolant through Chebyshev-node values, per component,
/// by a separable DCT along each axis.
fn chebyshev_transform(values: &[f64], n: [usize; 3]) -> Vec<f64> {
    let mut out = values.to_vec();
    let strides = [n[1] * n[2], n[2], 1];
    for axis in 0..3 {
        let len = n[axis];
        let mut next = out.clone();
        for c in 0..3 {
            let block = &out[c * n[0] * n[1] * n[2]..(c + 1) * n[0] * n[1] * n[2]];
            for flat in 0..n[0] * n[1] * n[2] {
                let idx = [flat / strides[0], (flat / strides[1]) % n[1], flat % n[2]];
                if idx[axis] != 0 {
                    continue;
                }
                for k in 0..len {
                    let mut s = 0.0;
                    for m in 0..len {
                        let mut at = idx;
                        at[axis] = m;
                        let v = block[at[0] * strides[0] + at[1] * strides[1] + at[2]];
                        s += v
                            * (std::f64::consts::PI * k as f64 * (m as f64 + 0.5) / len as f64)
                                .cos();
                    }
                    let scale = if k == 0 { 1.0 } else { 2.0 } / len as f64;
                    let mut at = idx;
                    at[axis] = k;
                    next[c * n[0] * n[1] * n[2]
                        + at[0] * strides[0]
                        + at[1] * strides[1]
                        + at[2]] = s * scale;
                }
            }
        }
        out = next;
    }
    out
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

struct Kernels {
    field: fn(&DipoleSet, [f64; 3]) -> [f64; 3],
    field_grad: fn(&DipoleSet, [f64; 3]) -> FieldSample,
}

fn kernels() -> &'static Kernels {
    static KERNELS: std::sync::OnceLock<Kernels> = std::sync::OnceLock::new();
    KERNELS.get_or_init(select_kernels)
}

/// `MAGSIM_FIELD_KERNEL=baseline|avx2|avx512` sets the widest kernel tried (for
/// benchmarks); results are bitwise the same whichever runs. The default is AVX2:
/// on the Xeons measured here AVX-512 was no faster on one core (529 vs 552 M
/// evaluations/s) and scaled worse on two (643 M/s against AVX2's 1.06 G/s), as
/// wide vectors lower the clock.
fn kernel_cap() -> u8 {
    match std::env::var("MAGSIM_FIELD_KERNEL").as_deref() {
        Ok("baseline") => 0,
        Ok("avx512") => 2,
        _ => 1,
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

    #[test]
    fn tiled_field_matches_the_exact_sum() {
        let world = crate::world::World::warehouse();
        let exact = FieldModel::new(world.earth_field_t(), &crate::steel::world_dipoles(&world));
        let tiled = TiledField::new(
            exact.clone(),
            [[0.0, 45.0], [0.0, 40.0]],
            TileConfig::default(),
        );
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let (mut worst_abs, mut worst_rel): (f64, f64) = (0.0, 0.0);
        for _ in 0..400 {
            let p = [
                rng.random_range(0.5..44.5),
                rng.random_range(0.5..39.5),
                rng.random_range(0.0..0.6),
            ];
            let (a, b) = (tiled.field(p), exact.field(p));
            let err =
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            let norm = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
            worst_abs = worst_abs.max(err);
            worst_rel = worst_rel.max(err / norm);
        }
        eprintln!("tiled field: worst error {worst_abs:.3e} T, {worst_rel:.3e} relative");
        assert!(
            worst_abs < 1e-10 && worst_rel < 2e-6,
            "{worst_abs:e} T, {worst_rel:e}"
        );
    }
}
