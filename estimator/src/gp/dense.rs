//! The dense Cholesky factor of the large GP systems (a window's, a likelihood's),
//! by `faer`: its blocked factorisation of a window's 1050 × 1050 curl-free system
//! is about 4.6 times nalgebra's (18 ms against 82 ms on one core of the 2-core CI
//! machine), and the regression is mostly such factorisations. The small σ systems
//! stay on nalgebra. [`Factor::from_lower`] takes a matrix built in faer's layout
//! (`gp::model::gram_factor`); [`Factor::new`] and the solves copy nalgebra
//! matrices in and out (O(n²), against O(n³) work).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Conj, Mat};
use nalgebra::{DMatrix, DVector};

/// L Lᵀ = K of a symmetric positive-definite matrix: L in the lower triangle of
/// the matrix K was given in (factored in place: a window's system is 4.4 MB,
/// and faer's `Llt` would allocate, clear and copy a second one), zeros above.
pub struct Factor {
    l: Mat<f64>,
}

fn to_faer(m: &DMatrix<f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

fn from_faer(m: &Mat<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

impl Factor {
    /// The factor, or `None` if `k` is not (numerically) positive definite.
    pub fn new(k: &DMatrix<f64>) -> Option<Self> {
        Self::from_lower(Mat::from_fn(k.nrows(), k.ncols(), |i, j| {
            if i >= j {
                k[(i, j)]
            } else {
                0.0
            }
        }))
    }

    /// The factor of the symmetric matrix whose lower triangle (diagonal
    /// included) `k` holds; its upper triangle must be zero.
    pub fn from_lower(mut k: Mat<f64>) -> Option<Self> {
        let par = faer::get_global_parallelism();
        let mut mem = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
            k.nrows(),
            par,
            Default::default(),
        ));
        llt::factor::cholesky_in_place(
            k.as_mut(),
            Default::default(),
            par,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .ok()?;
        Some(Self { l: k })
    }

    /// K⁻¹ B in place (B has K's rows).
    fn solve_in_place(&self, mut b: Mat<f64>) -> Mat<f64> {
        let par = faer::get_global_parallelism();
        let mut mem = MemBuffer::new(llt::solve::solve_in_place_scratch::<f64>(
            self.l.nrows(),
            b.ncols(),
            par,
        ));
        llt::solve::solve_in_place_with_conj(
            self.l.as_ref(),
            Conj::No,
            b.as_mut(),
            par,
            MemStack::new(&mut mem),
        );
        b
    }

    /// K⁻¹ B.
    pub fn solve(&self, b: &DMatrix<f64>) -> DMatrix<f64> {
        from_faer(&self.solve_in_place(to_faer(b)))
    }

    /// K⁻¹ y.
    pub fn solve_vector(&self, y: &DVector<f64>) -> DVector<f64> {
        let x = self.solve_in_place(Mat::from_fn(y.len(), 1, |i, _| y[i]));
        DVector::from_fn(y.len(), |i, _| x[(i, 0)])
    }

    /// ln det K.
    pub fn log_det(&self) -> f64 {
        (0..self.l.nrows()).map(|i| 2.0 * self.l[(i, i)].ln()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The factor agrees with nalgebra's on a small SPD system.
    #[test]
    fn the_factor_solves_like_nalgebras() {
        let a = DMatrix::from_fn(6, 6, |i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0);
        let k = &a * a.transpose() + DMatrix::identity(6, 6);
        let b = DMatrix::from_fn(6, 2, |i, j| (i + 2 * j) as f64);
        let ours = Factor::new(&k).unwrap();
        let theirs = k.clone().cholesky().unwrap();
        assert!((ours.solve(&b) - theirs.solve(&b)).norm() < 1e-10);
        let y = b.column(1).into_owned();
        assert!((ours.solve_vector(&y) - theirs.solve(&y)).norm() < 1e-10);
        assert!((ours.log_det() - k.determinant().ln()).abs() < 1e-10);
        // Not positive definite: no factor.
        assert!(Factor::new(&(-k)).is_none());
    }
}
