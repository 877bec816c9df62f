//! The SE-today model's prior mean: a Gaussian-smoothed local average of the survey.

use nalgebra::Vector3;

/// The GP's prior mean: the survey's field averaged with a Gaussian weight of
/// `length_m` on a lattice of cells, interpolated bilinearly between cell centres.
pub(super) struct PriorMean {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    values: Vec<Vector3<f64>>,
}

impl PriorMean {
    pub(super) fn new(
        positions: &[Vector3<f64>],
        fields: &[Vector3<f64>],
        origin: [f64; 2],
        extent: [f64; 2],
        length_m: f64,
    ) -> Self {
        let global = fields.iter().sum::<Vector3<f64>>() / fields.len().max(1) as f64;
        if length_m.is_nan() || length_m <= 0.0 {
            return Self {
                origin,
                cell: 1.0,
                nx: 1,
                ny: 1,
                values: vec![global],
            };
        }
        let cell = length_m / 3.0;
        let nx = (extent[0] / cell).ceil() as usize + 1;
        let ny = (extent[1] / cell).ceil() as usize + 1;
        let (mut sums, mut counts) = (vec![Vector3::zeros(); nx * ny], vec![0.0; nx * ny]);
        for (p, b) in positions.iter().zip(fields) {
            let i = (((p.x - origin[0]) / cell).floor().max(0.0) as usize).min(nx - 1);
            let j = (((p.y - origin[1]) / cell).floor().max(0.0) as usize).min(ny - 1);
            sums[j * nx + i] += b;
            counts[j * nx + i] += 1.0;
        }
        // Separable Gaussian smoothing of the sums and counts, along x then y.
        let reach = (2.0 * length_m / cell).ceil() as isize;
        let weights: Vec<(isize, f64)> = (-reach..=reach)
            .map(|d| {
                (
                    d,
                    (-(d as f64 * cell).powi(2) / (2.0 * length_m * length_m)).exp(),
                )
            })
            .collect();
        let smooth = |sums: &[Vector3<f64>], counts: &[f64], along_x: bool| {
            let (mut s2, mut c2) = (vec![Vector3::zeros(); nx * ny], vec![0.0; nx * ny]);
            for j in 0..ny {
                for i in 0..nx {
                    for &(d, w) in &weights {
                        let (ii, jj) = if along_x {
                            (i as isize + d, j as isize)
                        } else {
                            (i as isize, j as isize + d)
                        };
                        if ii < 0 || jj < 0 || ii >= nx as isize || jj >= ny as isize {
                            continue;
                        }
                        let k = jj as usize * nx + ii as usize;
                        s2[j * nx + i] += sums[k] * w;
                        c2[j * nx + i] += counts[k] * w;
                    }
                }
            }
            (s2, c2)
        };
        let (s1, c1) = smooth(&sums, &counts, true);
        let (s2, c2) = smooth(&s1, &c1, false);
        // Where few samples are near, lean on the global mean (one pseudo-sample).
        let values = s2
            .iter()
            .zip(&c2)
            .map(|(s, &c)| (s + global) / (c + 1.0))
            .collect();
        Self {
            origin,
            cell,
            nx,
            ny,
            values,
        }
    }

    pub(super) fn at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        if self.values.len() == 1 {
            return self.values[0];
        }
        // Cell centres sit at origin + (i + ½) cell.
        let fx = ((p.x - self.origin[0]) / self.cell - 0.5).clamp(0.0, (self.nx - 1) as f64);
        let fy = ((p.y - self.origin[1]) / self.cell - 0.5).clamp(0.0, (self.ny - 1) as f64);
        let i = (fx.floor() as usize).min(self.nx.saturating_sub(2));
        let j = (fy.floor() as usize).min(self.ny.saturating_sub(2));
        let (u, v) = (fx - i as f64, fy - j as f64);
        let at =
            |i: usize, j: usize| self.values[j.min(self.ny - 1) * self.nx + i.min(self.nx - 1)];
        at(i, j) * ((1.0 - u) * (1.0 - v))
            + at(i + 1, j) * (u * (1.0 - v))
            + at(i, j + 1) * ((1.0 - u) * v)
            + at(i + 1, j + 1) * (u * v)
    }
}
