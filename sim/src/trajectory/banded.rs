//! Cholesky factorisation and solve of symmetric positive definite banded
//! matrices, for the normal equations of spline least squares (Golub and
//! Van Loan, "Matrix Computations", 4th ed., Algorithm 4.3.5). Cost is
//! `O(n * W^2)` for `n` unknowns and band width `W`, against `O(n^3)` dense.

use nalgebra::SVector;

/// A symmetric `n x n` matrix whose non-zeros lie within `WIDTH - 1`
/// diagonals of the main one. The lower band is stored by rows:
/// `rows[i][k]` holds entry `(i, i - k)`.
#[derive(Debug, Clone)]
pub(crate) struct SymmetricBanded<const WIDTH: usize> {
    rows: Vec<[f64; WIDTH]>,
}

/// The Cholesky factor `L` (`A = L L^T`) of a [`SymmetricBanded`] matrix,
/// same layout.
#[derive(Debug, Clone)]
pub(crate) struct BandedCholesky<const WIDTH: usize> {
    rows: Vec<[f64; WIDTH]>,
}

/// The matrix is not (numerically) positive definite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct NotPositiveDefinite;

impl<const WIDTH: usize> SymmetricBanded<WIDTH> {
    /// The `n x n` zero matrix.
    pub(crate) fn zeros(n: usize) -> Self {
        Self {
            rows: vec![[0.0; WIDTH]; n],
        }
    }

    /// Adds `value` to entries `(i, j)` and `(j, i)`; `|i - j| < WIDTH`.
    pub(crate) fn add(&mut self, i: usize, j: usize, value: f64) {
        let (row, col) = if i >= j { (i, j) } else { (j, i) };
        self.rows[row][row - col] += value;
    }

    /// Factorises `A = L L^T`.
    pub(crate) fn cholesky(&self) -> Result<BandedCholesky<WIDTH>, NotPositiveDefinite> {
        let n = self.rows.len();
        let mut l = vec![[0.0; WIDTH]; n];
        for i in 0..n {
            let first = i.saturating_sub(WIDTH - 1);
            for j in first..=i {
                let mut sum = self.rows[i][i - j];
                // Row j's band starts at or before row i's, so `first` bounds both.
                for k in first..j {
                    sum -= l[i][i - k] * l[j][j - k];
                }
                if i == j {
                    if !(sum > 0.0 && sum.is_finite()) {
                        return Err(NotPositiveDefinite);
                    }
                    l[i][0] = sum.sqrt();
                } else {
                    l[i][i - j] = sum / l[j][0];
                }
            }
        }
        Ok(BandedCholesky { rows: l })
    }
}

impl<const WIDTH: usize> BandedCholesky<WIDTH> {
    /// Solves `A x = b` for a right-hand side of `D`-vectors (`D` systems
    /// sharing the matrix), in place.
    pub(crate) fn solve_in_place<const D: usize>(&self, b: &mut [SVector<f64, D>]) {
        let n = self.rows.len();
        // Forward substitution, L y = b.
        for i in 0..n {
            let sum = (i.saturating_sub(WIDTH - 1)..i)
                .fold(b[i], |sum, k| sum - b[k] * self.rows[i][i - k]);
            b[i] = sum / self.rows[i][0];
        }
        // Back substitution, L^T x = y.
        for i in (0..n).rev() {
            let sum =
                ((i + 1)..n.min(i + WIDTH)).fold(b[i], |sum, k| sum - b[k] * self.rows[k][k - i]);
            b[i] = sum / self.rows[i][0];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Vector2};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn banded_solve_matches_dense_cholesky_on_random_spd_matrices() {
        const WIDTH: usize = 4;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let sizes = [1_usize, 3, 4, 9, 40];
        assert!(!sizes.is_empty());
        for &n in &sizes {
            let mut banded = SymmetricBanded::<WIDTH>::zeros(n);
            let mut dense = DMatrix::<f64>::zeros(n, n);
            // A = sum of rank-one updates over WIDTH consecutive unknowns (the
            // shape of spline normal equations) plus a small ridge.
            for start in 0..n {
                let row: Vec<f64> = (0..WIDTH).map(|_| rng.random_range(-1.0..1.0)).collect();
                for a in 0..WIDTH {
                    for b in 0..=a {
                        let (i, j) = (start + a, start + b);
                        if i < n {
                            banded.add(i, j, row[a] * row[b]);
                            dense[(i, j)] += row[a] * row[b];
                            if i != j {
                                dense[(j, i)] += row[a] * row[b];
                            }
                        }
                    }
                }
                banded.add(start, start, 0.1);
                dense[(start, start)] += 0.1;
            }
            let rhs: Vec<Vector2<f64>> = (0..n)
                .map(|_| Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)))
                .collect();
            let mut x = rhs.clone();
            banded
                .cholesky()
                .expect("the test matrix is positive definite")
                .solve_in_place(&mut x);
            let dense_cholesky = dense
                .clone()
                .cholesky()
                .expect("the test matrix is positive definite");
            for axis in 0..2 {
                let b = DVector::from_iterator(n, rhs.iter().map(|v| v[axis]));
                let expected = dense_cholesky.solve(&b);
                for i in 0..n {
                    assert!(
                        (x[i][axis] - expected[i]).abs() < 1e-10 * (1.0 + expected[i].abs()),
                        "n = {n}, row {i}: banded {} vs dense {}",
                        x[i][axis],
                        expected[i]
                    );
                }
            }
        }
    }

    #[test]
    fn indefinite_matrix_is_rejected() {
        let mut matrix = SymmetricBanded::<2>::zeros(2);
        matrix.add(0, 0, 1.0);
        matrix.add(1, 1, 1.0);
        matrix.add(1, 0, 2.0);
        assert_eq!(matrix.cholesky().err(), Some(NotPositiveDefinite));
    }
}
