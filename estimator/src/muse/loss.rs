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
//!   moves the mean (the decoupled optimisation of the paper).

use burn::tensor::{Tensor, s};

use super::ldl::negative_log_likelihood;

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
/// `[batch, frames, 21]`).
pub fn losses(mean: Tensor<3>, ldl: Tensor<3>, target: Tensor<3>, precision: &Tensor<2>) -> Losses {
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
    let nll = negative_log_likelihood(target - mean.detach(), ldl).mean();
    Losses {
        geodesic,
        smoothness,
        nll,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution, TensorData};

    fn scalar(t: Tensor<1>) -> f32 {
        t.into_data().try_to_vec::<f32>().expect("f32")[0]
    }

    #[test]
    fn geodesic_loss_is_zero_without_correction_and_negative_for_the_right_one() {
        let device = Device::flex();
        let target = Tensor::<3>::random([2, 10, 6], Distribution::Normal(0.0, 1.0), &device);
        let precision = Tensor::<2>::from_data(
            TensorData::new(
                nalgebra::Matrix6::<f32>::identity().as_slice().to_vec(),
                [6, 6],
            ),
            &device,
        );
        let zero = Tensor::<3>::zeros([2, 10, 6], &device);
        let ldl = Tensor::<3>::zeros([2, 10, 21], &device);
        let none = losses(zero, ldl.clone(), target.clone(), &precision);
        assert!(scalar(none.geodesic).abs() < 1e-6);
        let perfect = losses(target.clone(), ldl, target.clone(), &precision);
        let expected = -0.5 * scalar(target.powi_scalar(2).sum_dim(2).mean());
        assert!((scalar(perfect.geodesic) - expected).abs() < 1e-4);
        assert!(scalar(perfect.smoothness).abs() < 1e-10);
    }

    #[test]
    fn nll_does_not_move_the_mean() {
        let device = Device::flex().autodiff();
        let target = Tensor::<3>::random([1, 5, 6], Distribution::Normal(0.0, 1.0), &device);
        let mean = Tensor::<3>::zeros([1, 5, 6], &device).require_grad();
        let ldl = Tensor::<3>::zeros([1, 5, 21], &device).require_grad();
        let precision = Tensor::<2>::from_data(
            TensorData::new(
                nalgebra::Matrix6::<f32>::identity().as_slice().to_vec(),
                [6, 6],
            ),
            &device,
        );
        let grads = losses(mean.clone(), ldl.clone(), target, &precision)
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
}
