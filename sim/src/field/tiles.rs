//! Far-field acceleration of the dipole sum: per floor tile, the near sources are
//! summed exactly and the far ones replaced by a tensor Chebyshev interpolant,
//! on a two-level hierarchy of tiles built lazily.

use super::{Dipole, DipoleSet, FieldModel};

/// The coarser level [`TiledField::new`] adds to the given one: its tile side and
/// near zone as multiples of the fine level's, and its nodes per axis (10 m tiles,
/// 7.5 m near zones, 8 × 8 × 4 for the defaults). The error bound in
/// [`TiledField`]'s doc was measured with these.
const COARSE_TILE_SCALE: f64 = 4.0;
const COARSE_NEAR_SCALE: f64 = 3.0;
const COARSE_NODES: [usize; 3] = [8, 8, 4];
/// Tiles built at once by [`TiledField::prefetch`] before it moves along the route.
const PREFETCH_BATCH_TILES: usize = 4;
/// Most Chebyshev nodes per axis a tile may have (the length of the basis buffer).
const MAX_NODES: usize = 16;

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
                    tile_m: config.tile_m * COARSE_TILE_SCALE,
                    near_m: config.near_m * COARSE_NEAR_SCALE,
                    nodes: COARSE_NODES,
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
        for batch in order.chunks(PREFETCH_BATCH_TILES) {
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
            for (i, tx_i) in tx[..nx].iter().enumerate() {
                for (j, ty_j) in ty[..ny].iter().enumerate() {
                    let base = ((c * nx + i) * ny + j) * nz;
                    let w = tx_i * ty_j;
                    let mut s = 0.0;
                    for (coefficient, tz_k) in
                        self.coefficients[base..base + nz].iter().zip(&tz[..nz])
                    {
                        s += coefficient * tz_k;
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
fn chebyshev_values(u: f64, n: usize) -> [f64; MAX_NODES] {
    let mut t = [0.0; MAX_NODES];
    t[0] = 1.0;
    if n > 1 {
        t[1] = u;
    }
    for k in 2..n.min(MAX_NODES) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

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
