//! The training objectives (paper section III-E), in normalised units.
//!
//! - `L_geo` (DPC-Net): `1/(2T) sum_i (|r_i|^2_P - |xi_i|^2_P)` with the
//!   corrected error `r_i = log(exp(xi_i) exp(-mu_i))`, taken to first order
//!   as `xi_i - mu_i` (the second-order BCH term `[xi, mu] / 2` is below
//!   1e-3 of the error for the centimetre and milliradian errors here), and
//!   `P` the inverse covariance of the training errors; subtracting
//!   `|xi_i|^2_P` makes zero correction score zero.
//! - `L_s`, the smoothness term, weighted `lambda_s = 100`: the corrected
//!   error should change smoothly from frame to frame, `1/(T-1) sum_i
//!   |r_i - r_{i-1}|^2_P` (the paper's `Delta log(T_gt^-1) - Delta
//!   log(exp(xi) T_gt^-1)` is the frame-to-frame change of the correction;
//!   we take its P-norm).
//! - `L_nll`: the mean Gaussian negative log-likelihood of `xi` under `(mu,
//!   Sigma)`. The mean enters detached, so that the covariance loss never
//!   moves the mean (the decoupled optimisation of the paper). With a
//!   covariance base `A` (`Sigma = A (L D L^T) A^T`) the residual is
//!   whitened by `A^-1` first and `ln det A` added.

use burn::tensor::{Tensor, s};

use crate::network::ldl::negative_log_likelihood;
use crate::records::inputs::CovarianceBaseTensors;

/// The smoothness weight `lambda_s` of the paper.
pub const SMOOTHNESS_WEIGHT: f64 = 100.0;

/// The loss terms of one batch, each a scalar tensor.
#[derive(Debug, Clone)]
pub struct Losses {
    /// `L_geo` without the smoothness term.
    pub geodesic: Tensor<1>,
    /// `L_s` (unweighted).
    pub smoothness: Tensor<1>,
    /// `L_nll`.
    pub nll: Tensor<1>,
}

impl Losses {
    /// `L_geo + lambda_s L_s + L_nll`, or `L_nll` alone for a zero-mean model.
    pub fn total(&self, with_mean: bool) -> Tensor<1> {
        if with_mean {
            self.geodesic.clone() + self.smoothness.clone() * SMOOTHNESS_WEIGHT + self.nll.clone()
        } else {
            self.nll.clone()
        }
    }
}

/// `v^T P v` per frame: `v` `[batch, frames, 6]`, `precision` `[6, 6]`,
/// returns `[batch, frames]`.
fn weighted_square(v: Tensor<3>, precision: &Tensor<2>) -> Tensor<2> {
    let [batch, frames, _] = v.dims();
    let flat = v.reshape([batch * frames, 6]);
    let weighted = flat.clone().matmul(precision.clone());
    (weighted * flat).sum_dim(1).reshape([batch, frames])
}

/// The three loss terms for predicted `mean` and `ldl` against the
/// normalised errors `target` (`[batch, frames, 6]` each; `ldl`
/// `[batch, frames, 21]`), the covariance relative to `base` when given.
pub fn losses(
    mean: Tensor<3>,
    ldl: Tensor<3>,
    target: Tensor<3>,
    precision: &Tensor<2>,
    base: Option<&CovarianceBaseTensors>,
) -> Losses {
    let [_, frames, _] = target.dims();
    let residual = target.clone() - mean.clone();
    let geodesic = (weighted_square(residual.clone(), precision)
        - weighted_square(target.clone(), precision))
    .mean()
        * 0.5;
    let smoothness = if frames > 1 {
        let step = residual.clone().slice(s![.., 1..frames, ..])
            - residual.slice(s![.., 0..frames - 1, ..]);
        weighted_square(step, precision).mean()
    } else {
        Tensor::zeros([1], &target.device())
    };
    let residual = target - mean.detach();
    let nll = match base {
        None => negative_log_likelihood(residual, ldl),
        Some(base) => {
            let [batch, frames, _] = residual.dims();
            let whitened = (base.whitening.clone() * residual.unsqueeze_dim::<4>(2))
                .sum_dim(3)
                .reshape([batch, frames, 6]);
            negative_log_likelihood(whitened, ldl) + base.log_det.clone()
        }
    }
    .mean();
    Losses {
        geodesic,
        smoothness,
        nll,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compute::seeded;
    use burn::tensor::{Device, Distribution, TensorData};

    fn scalar(t: Tensor<1>) -> f32 {
        t.into_data().try_to_vec::<f32>().expect("f32")[0]
    }

    #[test]
    fn geodesic_loss_is_zero_without_correction_and_negative_for_the_right_one() {
        let device = Device::flex();
        let target = seeded(&device, 1, |device| {
            Tensor::<3>::random([2, 10, 6], Distribution::Normal(0.0, 1.0), device)
        });
        let precision = Tensor::<2>::from_data(
            TensorData::new(
                nalgebra::Matrix6::<f32>::identity().as_slice().to_vec(),
                [6, 6],
            ),
            &device,
        );
        let zero = Tensor::<3>::zeros([2, 10, 6], &device);
        let ldl = Tensor::<3>::zeros([2, 10, 21], &device);
        let none = losses(zero, ldl.clone(), target.clone(), &precision, None);
        assert!(scalar(none.geodesic).abs() < 1e-6);
        let perfect = losses(target.clone(), ldl, target.clone(), &precision, None);
        let expected = -0.5 * scalar(target.powi_scalar(2).sum_dim(2).mean());
        assert!((scalar(perfect.geodesic) - expected).abs() < 1e-4);
        assert!(scalar(perfect.smoothness).abs() < 1e-10);
    }

    #[test]
    fn nll_does_not_move_the_mean() {
        let device = Device::flex().autodiff();
        let target = seeded(&device, 2, |device| {
            Tensor::<3>::random([1, 5, 6], Distribution::Normal(0.0, 1.0), device)
        });
        let mean = Tensor::<3>::zeros([1, 5, 6], &device).require_grad();
        let ldl = Tensor::<3>::zeros([1, 5, 21], &device).require_grad();
        let precision = Tensor::<2>::from_data(
            TensorData::new(
                nalgebra::Matrix6::<f32>::identity().as_slice().to_vec(),
                [6, 6],
            ),
            &device,
        );
        let grads = losses(mean.clone(), ldl.clone(), target, &precision, None)
            .nll
            .backward();
        assert!(
            mean.grad(&grads)
                .is_none_or(|g| g.abs().max().into_scalar::<f32>() == 0.0)
        );
        assert!(
            ldl.grad(&grads)
                .expect("grad of ldl")
                .abs()
                .max()
                .into_scalar::<f32>()
                > 0.0
        );
    }

    #[test]
    fn nll_on_a_covariance_base_is_the_gaussian_nll_of_the_based_covariance() {
        use crate::network::ldl::covariance_from_ldl;
        use nalgebra::{Matrix6, Vector6};
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let device = Device::flex();
        let frames = 4;
        let (mut residuals, mut ldls, mut whitening, mut log_dets) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut expected = 0.0;
        for _ in 0..frames {
            let base = Matrix6::<f64>::from_fn(|r, c| match r.cmp(&c) {
                std::cmp::Ordering::Greater => rng.random_range(-1.0..1.0),
                std::cmp::Ordering::Equal => rng.random_range(0.1..3.0),
                std::cmp::Ordering::Less => 0.0,
            });
            let ldl: Vec<f32> = (0..21).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let residual = Vector6::<f64>::from_fn(|_, _| rng.random_range(-2.0..2.0));
            let covariance = base * covariance_from_ldl(&ldl) * base.transpose();
            let mahalanobis = residual.dot(&(covariance.try_inverse().expect("SPD") * residual));
            expected += 0.5 * (mahalanobis + covariance.determinant().ln())
                + 3.0 * (2.0 * std::f64::consts::PI).ln();
            let inverse = base.try_inverse().expect("triangular");
            whitening.extend(inverse.transpose().iter().map(|&v| v as f32));
            log_dets.push(base.diagonal().iter().map(|d| d.ln()).sum::<f64>() as f32);
            residuals.extend(residual.iter().map(|&v| v as f32));
            ldls.extend(ldl);
        }
        expected /= frames as f64;
        let base = CovarianceBaseTensors {
            whitening: Tensor::from_data(TensorData::new(whitening, [1, frames, 6, 6]), &device),
            log_det: Tensor::from_data(TensorData::new(log_dets, [1, frames]), &device),
        };
        let target = Tensor::<3>::from_data(TensorData::new(residuals, [1, frames, 6]), &device);
        let ldl = Tensor::<3>::from_data(TensorData::new(ldls, [1, frames, 21]), &device);
        let precision = Tensor::<2>::from_data(
            TensorData::new(Matrix6::<f32>::identity().as_slice().to_vec(), [6, 6]),
            &device,
        );
        let zero = Tensor::<3>::zeros([1, frames, 6], &device);
        let nll = scalar(losses(zero, ldl, target, &precision, Some(&base)).nll);
        assert!(
            (f64::from(nll) - expected).abs() < 1e-3 * expected.abs().max(1.0),
            "{nll} against {expected}"
        );
    }
}
