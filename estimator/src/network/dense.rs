//! Fully connected layers on every token of a batch as one matrix product.
//!
//! burn's `linear` on a `[batch, length, input]` tensor runs one product
//! per sequence at the sizes of this network (it folds the batch into the
//! rows only when that makes the output squarer): at batch 16 and 300
//! tokens that is 16 products of 300 rows, each packing the weight again,
//! and a backward that forms 16 weight gradients of 300 rows each and
//! then sums them. Folding the batch into the rows first gives one product
//! of 4800 rows forward and one of depth 4800 for the weight's gradient.

use burn::nn::Linear;
use burn::tensor::Tensor;
use burn::tensor::module::linear;

/// `x W + b` on every row of `x`, `[batch, length, input]` to `[batch,
/// length, output]`, with `W` `[input, output]` (burn's layout).
pub(crate) fn linear_tokens(x: Tensor<3>, weight: Tensor<2>, bias: Option<Tensor<1>>) -> Tensor<3> {
    let [batch, length, input] = x.dims();
    let output = weight.dims()[1];
    linear(x.reshape([batch * length, input]), weight, bias).reshape([batch, length, output])
}

/// `layer` on every token of `x`, as [`linear_tokens`].
pub(crate) fn dense(layer: &Linear, x: Tensor<3>) -> Tensor<3> {
    linear_tokens(
        x,
        layer.weight.val(),
        layer.bias.as_ref().map(|bias| bias.val()),
    )
}

#[cfg(test)]
mod tests {
    use burn::nn::LinearConfig;
    use burn::tensor::{Device, Distribution};

    use super::*;
    use crate::compute::seeded;

    fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
        tensor.into_data().try_to_vec::<f32>().expect("f32 values")
    }

    /// Forward and backward against burn's own `Linear` on the 3-D input
    /// (one product per sequence): the same function of the same leaves.
    #[test]
    fn dense_on_every_token_is_the_layer_on_each_sequence() {
        let device = Device::flex().autodiff();
        let (layer, x, target) = seeded(&device, 11, |device| {
            let normal = Distribution::Normal(0.0, 1.0);
            let layer = LinearConfig::new(5, 7).init(device);
            let x = Tensor::<3>::random([3, 4, 5], normal, device);
            let target = Tensor::<3>::random([3, 4, 7], normal, device);
            (layer, x, target)
        });
        let weight = layer.weight.val().require_grad();
        let bias = layer.bias.as_ref().expect("a bias").val().require_grad();
        let x = x.require_grad();
        let run = |folded: bool| {
            let y = match folded {
                true => linear_tokens(x.clone(), weight.clone(), Some(bias.clone())),
                false => linear(x.clone(), weight.clone(), Some(bias.clone())),
            };
            assert_eq!(y.dims(), [3, 4, 7]);
            let grads = (y.clone() * target.clone()).sum().backward();
            let grad = |tensor: Option<Vec<f32>>| tensor.expect("a gradient");
            [
                values(y),
                grad(x.grad(&grads).map(values)),
                grad(weight.grad(&grads).map(values)),
                grad(bias.grad(&grads).map(values)),
            ]
        };
        let (folded, per_sequence) = (run(true), run(false));
        for (name, (found, expected)) in ["y", "dx", "dW", "db"]
            .into_iter()
            .zip(folded.iter().zip(&per_sequence))
        {
            assert_eq!(found.len(), expected.len(), "{name}");
            let worst = found
                .iter()
                .zip(expected)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "{name}: worst difference {worst}");
        }
    }
}
