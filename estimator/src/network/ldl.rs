//! The LDL parameterisation of a 6x6 covariance (paper eq. 8):
//! `Sigma = L diag(exp(d)) L^T` with `L` unit lower triangular from 15
//! parameters `l` and 6 log variances `d`, so that any 21 real numbers give
//! a symmetric positive definite matrix.
//!
//! The 21 network outputs are `[d_0..d_5, l_10, l_20, l_21, l_30, l_31,
//! l_32, l_40, .., l_54]`: `d` first, then the strictly lower triangle row
//! by row.

use burn::tensor::{Tensor, s};
use nalgebra::{Matrix6, Vector6};

/// Outputs per frame of the covariance decoder.
pub const LDL_DIM: usize = 21;

/// Largest `|d|` used: `exp(+-30)` keeps variances and their inverses inside
/// f32 and f64 for any network output, however extreme.
pub const LOG_VARIANCE_LIMIT: f64 = 30.0;

/// Position in the 21 outputs of `L[row][column]`, `row > column`.
fn lower_index(row: usize, column: usize) -> usize {
    6 + row * (row - 1) / 2 + column
}

/// The covariance of one frame's 21 outputs, in `f64`.
pub fn covariance_from_ldl(outputs: &[f32]) -> Matrix6<f64> {
    let mut lower = Matrix6::<f64>::identity();
    for row in 1..6 {
        for column in 0..row {
            lower[(row, column)] = f64::from(outputs[lower_index(row, column)]);
        }
    }
    let variances = Vector6::from_fn(|k, _| {
        f64::from(outputs[k])
            .clamp(-LOG_VARIANCE_LIMIT, LOG_VARIANCE_LIMIT)
            .exp()
    });
    let covariance = lower * Matrix6::from_diagonal(&variances) * lower.transpose();
    (covariance + covariance.transpose()) * 0.5
}

/// The negative log-likelihood of `residual = xi - mu` under the LDL
/// covariance of `ldl`, per frame: `0.5 (|D^-1/2 L^-1 r|^2 + sum d) + 3
/// ln(2 pi)`. `residual`: `[batch, frames, 6]`, `ldl`: `[batch, frames,
/// 21]`; returns `[batch, frames]`. `L^-1 r` by forward substitution, so no
/// matrix is inverted.
pub fn negative_log_likelihood(residual: Tensor<3>, ldl: Tensor<3>) -> Tensor<2> {
    let [batch, frames, _] = residual.dims();
    let log_variance = ldl
        .clone()
        .slice(s![.., .., 0..6])
        .clamp(-LOG_VARIANCE_LIMIT, LOG_VARIANCE_LIMIT);
    let mut whitened: Vec<Tensor<3>> = Vec::with_capacity(6);
    for row in 0..6 {
        let mut z = residual.clone().slice(s![.., .., row..row + 1]);
        for (column, z_column) in whitened.iter().enumerate() {
            let at = lower_index(row, column);
            z = z - ldl.clone().slice(s![.., .., at..at + 1]) * z_column.clone();
        }
        whitened.push(z);
    }
    let z = Tensor::cat(whitened, 2);
    let mahalanobis = (z.powi_scalar(2) * log_variance.clone().neg().exp()).sum_dim(2);
    let log_det = log_variance.sum_dim(2);
    let constant = 3.0 * (2.0 * std::f64::consts::PI).ln();
    ((mahalanobis + log_det) * 0.5 + constant).reshape([batch, frames])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_outputs(rng: &mut ChaCha8Rng, scale: f32) -> Vec<f32> {
        (0..LDL_DIM)
            .map(|_| rng.random_range(-scale..scale))
            .collect()
    }

    #[test]
    fn any_outputs_give_a_symmetric_positive_definite_covariance() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut cases: Vec<Vec<f32>> = (0..500).map(|_| random_outputs(&mut rng, 3.0)).collect();
        cases.push(vec![0.0; LDL_DIM]);
        cases.push([vec![-1e4; 6], vec![0.0; 15]].concat());
        cases.push([vec![1e4; 6], vec![0.0; 15]].concat());
        cases.push([vec![0.0; 6], vec![50.0; 15]].concat());
        cases.push([vec![-30.0; 6], vec![-20.0; 15]].concat());
        assert!(cases.len() > 500);
        for outputs in &cases {
            let covariance = covariance_from_ldl(outputs);
            assert!((covariance - covariance.transpose()).norm() <= 1e-12 * covariance.norm());
            assert!(covariance.cholesky().is_some(), "not SPD for {outputs:?}");
        }
    }

    #[test]
    fn zero_outputs_give_the_identity() {
        assert_eq!(covariance_from_ldl(&[0.0; LDL_DIM]), Matrix6::identity());
    }

    #[test]
    fn tensor_nll_matches_the_closed_form_gaussian() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let frames = 8;
        let outputs: Vec<f32> = (0..frames)
            .flat_map(|_| random_outputs(&mut rng, 1.0))
            .collect();
        let residuals: Vec<f32> = (0..frames * 6)
            .map(|_| rng.random_range(-2.0..2.0))
            .collect();
        let device = Device::flex();
        let nll = negative_log_likelihood(
            Tensor::from_data(TensorData::new(residuals.clone(), [1, frames, 6]), &device),
            Tensor::from_data(
                TensorData::new(outputs.clone(), [1, frames, LDL_DIM]),
                &device,
            ),
        );
        let nll = nll.into_data().try_to_vec::<f32>().expect("f32");
        for frame in 0..frames {
            let covariance = covariance_from_ldl(&outputs[frame * LDL_DIM..(frame + 1) * LDL_DIM]);
            let r = Vector6::from_fn(|k, _| f64::from(residuals[frame * 6 + k]));
            let inverse = covariance.try_inverse().expect("SPD");
            let expected = 0.5
                * ((r.transpose() * inverse * r)[0]
                    + covariance.determinant().ln()
                    + 6.0 * (2.0 * std::f64::consts::PI).ln());
            assert!(
                (f64::from(nll[frame]) - expected).abs() < 1e-4 * expected.abs().max(1.0),
                "frame {frame}: {} vs {expected}",
                nll[frame]
            );
        }
    }
}
