//! The dense Cholesky factor of the large GP systems (a window's, a likelihood's),
//! by `faer`: its blocked factorisation of a window's 1050 × 1050 curl-free system
//! is about 4.6 times nalgebra's (18 ms against 82 ms on one core of the 2-core CI
//! machine), and the regression is mostly such factorisations. The small σ systems
//! stay on nalgebra. [`Factor::from_lower`] takes a matrix built in faer's layout
//! (`gp::model::gram_factor`); [`Factor::new`] and the solves copy nalgebra
//! matrices in and out (O(n²), against O(n³) work).

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use nalgebra::{DMatrix, DVector};

/// L Lᵀ = K of a symmetric positive-definite matrix.
pub struct Factor {
    llt: faer::linalg::solvers::Llt<f64>,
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
        Self::from_lower(to_faer(k))
    }

    /// The factor of the symmetric matrix whose lower triangle (diagonal
    /// included) `k` holds; its upper triangle is not read.
    pub fn from_lower(k: Mat<f64>) -> Option<Self> {
        let llt = k.llt(Side::Lower).ok()?;
        Some(Self { llt })
    }

    /// K⁻¹ B.
    pub fn solve(&self, b: &DMatrix<f64>) -> DMatrix<f64> {
        from_faer(&self.llt.solve(to_faer(b)))
    }

    /// K⁻¹ y.
    pub fn solve_vector(&self, y: &DVector<f64>) -> DVector<f64> {
        let rhs = Mat::from_fn(y.len(), 1, |i, _| y[i]);
        let x = self.llt.solve(rhs);
        DVector::from_fn(y.len(), |i, _| x[(i, 0)])
    }

    /// ln det K.
    pub fn log_det(&self) -> f64 {
        let l = self.llt.L();
        (0..l.nrows()).map(|i| 2.0 * l[(i, i)].ln()).sum()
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
