//! Reading a grid map at a point: the cell and layer a point falls in, and the
//! same bilinear-in-(x, y), linear-in-z blend for the values (each corner's
//! carried halfway along its gradient where the map holds the model's Jacobian),
//! their σ and that Jacobian.

use std::ops::{Add, Mul};

use nalgebra::{Matrix3, Matrix3x4, Vector3};

use super::{GridMap, OFF_MAP_SIGMA_UT};

/// B and its gradient at a point: `grad[(a, b)] = ∂B_a/∂p_b` (µT/m).
#[derive(Clone, Copy, Debug)]
pub struct MapSample {
    pub b_ut: Vector3<f64>,
    pub grad: Matrix3<f64>,
    /// The map's own uncertainty there, µT (0 for an exact map).
    pub sigma_ut: f64,
}

/// Where a point falls: the cell's lower corner, the fractions across it, the
/// lower layer and the fraction up to the next (the point clamped to the grid).
struct Cell {
    ix: usize,
    iy: usize,
    u: f64,
    v: f64,
    iz: usize,
    /// 0 with a single layer.
    w: f64,
    /// Distance to the next layer, m (`None` with a single layer).
    dz: Option<f64>,
}

impl Cell {
    fn of(map: &GridMap, p: [f64; 3]) -> Self {
        let r = map.resolution_m;
        let fx = ((p[0] - map.origin_m[0]) / r).clamp(0.0, (map.nx - 1) as f64);
        let fy = ((p[1] - map.origin_m[1]) / r).clamp(0.0, (map.ny - 1) as f64);
        let ix = (fx.floor() as usize).min(map.nx.saturating_sub(2));
        let iy = (fy.floor() as usize).min(map.ny.saturating_sub(2));
        let nz = map.heights_m.len();
        let (iz, w, dz) = if nz == 1 {
            (0, 0.0, None)
        } else {
            let iz = map
                .heights_m
                .partition_point(|&h| h <= p[2])
                .clamp(1, nz - 1)
                - 1;
            let (z0, z1) = (map.heights_m[iz], map.heights_m[iz + 1]);
            (iz, ((p[2] - z0) / (z1 - z0)).clamp(0.0, 1.0), Some(z1 - z0))
        };
        Self {
            ix,
            iy,
            u: fx - ix as f64,
            v: fy - iy as f64,
            iz,
            w,
            dz,
        }
    }

    /// Bilinear blend of `at(node index, the point's (x, y) offset from the node
    /// in m)` on layer `iz`.
    fn layer<T>(&self, map: &GridMap, iz: usize, at: &impl Fn(usize, [f64; 2]) -> T) -> T
    where
        T: Add<Output = T> + Mul<f64, Output = T>,
    {
        let (u, v, ix, iy, r) = (self.u, self.v, self.ix, self.iy, map.resolution_m);
        let k = |dx: usize, dy: usize| {
            let offset = [(u - dx as f64) * r, (v - dy as f64) * r];
            at((iz * map.ny + iy + dy) * map.nx + ix + dx, offset)
        };
        k(0, 0) * ((1.0 - u) * (1.0 - v))
            + k(1, 0) * (u * (1.0 - v))
            + k(0, 1) * ((1.0 - u) * v)
            + k(1, 1) * (u * v)
    }

    /// The blend over both layers (bilinear, then linear in z).
    fn blend<T>(&self, map: &GridMap, at: impl Fn(usize, [f64; 2]) -> T) -> T
    where
        T: Add<Output = T> + Mul<f64, Output = T>,
    {
        match self.dz {
            None => self.layer(map, self.iz, &at),
            Some(_) => {
                self.layer(map, self.iz, &at) * (1.0 - self.w)
                    + self.layer(map, self.iz + 1, &at) * self.w
            }
        }
    }

    /// The interpolant's own gradient of the values (columns ∂/∂x, ∂/∂y, ∂/∂z).
    fn interpolant_gradient(&self, map: &GridMap) -> Matrix3<f64> {
        let r = map.resolution_m;
        let node = |k: usize, _: [f64; 2]| Vector3::from(map.values_ut[k]);
        let on_layer = |iz: usize| {
            let n = |x: usize, y: usize| node((iz * map.ny + y) * map.nx + x, [0.0; 2]);
            let (u, v, ix, iy) = (self.u, self.v, self.ix, self.iy);
            let (b00, b10, b01, b11) = (n(ix, iy), n(ix + 1, iy), n(ix, iy + 1), n(ix + 1, iy + 1));
            let dx = ((b10 - b00) * (1.0 - v) + (b11 - b01) * v) / r;
            let dy = ((b01 - b00) * (1.0 - u) + (b11 - b10) * u) / r;
            (dx, dy)
        };
        match self.dz {
            None => {
                let (dx, dy) = on_layer(self.iz);
                Matrix3::from_columns(&[dx, dy, Vector3::zeros()])
            }
            Some(dz) => {
                let ((dx0, dy0), (dx1, dy1)) = (on_layer(self.iz), on_layer(self.iz + 1));
                let w = self.w;
                let b0 = self.layer(map, self.iz, &node);
                let b1 = self.layer(map, self.iz + 1, &node);
                Matrix3::from_columns(&[
                    dx0 * (1.0 - w) + dx1 * w,
                    dy0 * (1.0 - w) + dy1 * w,
                    (b1 - b0) / dz,
                ])
            }
        }
    }
}

impl GridMap {
    /// B and gradient at `p`; off the grid's extent, the nearest edge value with no
    /// gradient and σ [`OFF_MAP_SIGMA_UT`] (a reading there carries no information).
    pub fn sample_at(&self, p: [f64; 3]) -> MapSample {
        let cell = Cell::of(self, p);
        let (b_ut, grad) = match &self.gradient_ut_per_m {
            // Each corner's value carried halfway along its own gradient to the
            // point, then blended bilinearly. Along a cell edge the values'
            // blend errs by ½ f'' u(1−u) h² (u the fraction across, h the
            // spacing: a peak between nodes flattened by up to h²/8ℓ² of its
            // height at length scale ℓ, and least squares on the map shrunk by
            // as much), the blend of the corners' whole tangents by −½ f'' u(1−u) h²:
            // this, their mean, is exact for a field quadratic in (x, y). On a
            // bump of ℓ = 0.33 m at h = 0.1 m its RMS error is 1/35 of the
            // values' blend (`finer_than_the_values_blend_where_the_field_bends`).
            // The Jacobian is blended in the same pass over the corners.
            Some(g) => {
                let both = cell.blend(self, |k, [ox, oy]| {
                    let j = g
                        .get(k)
                        .map_or_else(Matrix3::zeros, |j| Matrix3::from_row_slice(j));
                    let b = Vector3::from(self.values_ut[k])
                        + (j.column(0) * ox + j.column(1) * oy) * 0.5;
                    let mut value_and_jacobian = Matrix3x4::zeros();
                    value_and_jacobian.set_column(0, &b);
                    value_and_jacobian.fixed_columns_mut::<3>(1).copy_from(&j);
                    value_and_jacobian
                });
                (
                    both.column(0).into_owned(),
                    Some(both.fixed_columns::<3>(1).into_owned()),
                )
            }
            // The interpolant's own gradient, only once the point is on the map.
            None => (
                cell.blend(self, |k, _| Vector3::from(self.values_ut[k])),
                None,
            ),
        };
        if !self.contains(p[0], p[1]) {
            // Off the map the field is unknown: the clamped edge value stays, with
            // no gradient (no pose information) and σ = OFF_MAP_SIGMA_UT, so every
            // estimator weighs such a reading at nothing.
            return MapSample {
                b_ut,
                grad: Matrix3::zeros(),
                sigma_ut: OFF_MAP_SIGMA_UT,
            };
        }
        let grad = grad.unwrap_or_else(|| cell.interpolant_gradient(self));
        let sigma_ut = match &self.sigma_ut {
            Some(sig) => cell.blend(self, |k, _| sig.get(k).copied().unwrap_or(0.0)),
            None => 0.0,
        };
        MapSample {
            b_ut,
            grad,
            sigma_ut,
        }
    }
}
