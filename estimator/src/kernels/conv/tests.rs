//! The fused convolution against a plain `f64` convolution and burn
//! autodiff of the same convolution written with tensor ops.

use burn::tensor::activation::silu;
use burn::tensor::{Device, Tensor, TensorData, s};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::kernel::{
    ConvInputs, ConvShape, causal_conv_silu, causal_conv_silu_backward_on, causal_conv_silu_on,
};
use muse_core::simd::Simd;

/// Random inputs: `x` in (-2, 2), taps in (-1, 1), bias in (-1, 1), so that
/// the SiLU sees both signs and its saturated tails.
struct RandomConv {
    shape: ConvShape,
    values: [Vec<f32>; 3],
}

impl RandomConv {
    fn new(shape: ConvShape, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut draw = |len: usize, bound: f32| -> Vec<f32> {
            (0..len).map(|_| rng.random_range(-bound..bound)).collect()
        };
        let x = draw(shape.sequence_len(), 2.0);
        let weight = draw(shape.taps * shape.channels, 1.0);
        let bias = draw(shape.channels, 1.0);
        Self {
            shape,
            values: [x, weight, bias],
        }
    }

    fn inputs(&self) -> ConvInputs<'_> {
        let [x, weight, bias] = &self.values;
        ConvInputs {
            shape: self.shape,
            x,
            weight,
            bias,
        }
    }
}

/// Channels not a multiple of the vector width, so the loops' tails run.
const SHAPE: ConvShape = ConvShape {
    batch: 3,
    length: 23,
    channels: 37,
    taps: 4,
};

/// `SiLU(p)` with `p[t,c] = bias[c] + sum_k w[k,c] x[t - 3 + k, c]`, in `f64`
/// one output at a time.
fn reference(inputs: &ConvInputs) -> Vec<f64> {
    let ConvShape {
        batch,
        length,
        channels,
        taps,
    } = inputs.shape;
    let mut y = Vec::with_capacity(inputs.shape.sequence_len());
    for b in 0..batch {
        for t in 0..length {
            for c in 0..channels {
                let mut p = f64::from(inputs.bias[c]);
                for k in 0..taps {
                    if let Some(step) = (t + k).checked_sub(taps - 1) {
                        let x = inputs.x[(b * length + step) * channels + c];
                        p += f64::from(inputs.weight[k * channels + c]) * f64::from(x);
                    }
                }
                y.push(p / (1.0 + (-p).exp()));
            }
        }
    }
    y
}

#[test]
fn kernel_matches_the_f64_convolution() {
    for (shape, seed) in [(SHAPE, 1), (ConvShape { length: 2, ..SHAPE }, 2)] {
        let conv = RandomConv::new(shape, seed);
        let kernel = causal_conv_silu(&conv.inputs());
        let expected = reference(&conv.inputs());
        let worst = kernel
            .iter()
            .zip(&expected)
            .map(|(k, e)| (f64::from(*k) - e).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-5,
            "length {}: worst error {worst:e}",
            shape.length
        );
    }
}

#[test]
fn changing_a_later_input_leaves_earlier_outputs_unchanged() {
    let conv = RandomConv::new(SHAPE, 3);
    let before = causal_conv_silu(&conv.inputs());
    let [mut x, weight, bias] = conv.values.clone();
    let (changed_step, channels) = (11, SHAPE.channels);
    for value in &mut x[changed_step * channels..(changed_step + 1) * channels] {
        *value += 1.5;
    }
    let after = causal_conv_silu(&ConvInputs {
        shape: SHAPE,
        x: &x,
        weight: &weight,
        bias: &bias,
    });
    let first_element = SHAPE.length * channels;
    assert_eq!(
        before[..changed_step * channels],
        after[..changed_step * channels]
    );
    assert_ne!(
        before[changed_step * channels..(changed_step + 1) * channels],
        after[changed_step * channels..(changed_step + 1) * channels]
    );
    assert_eq!(before[first_element..], after[first_element..]);
}

/// The convolution as Mamba blocks wrote it with burn tensor ops: a padded
/// copy, the bias repeated over the sequence, four shifted products.
fn tensor_op_conv_silu(x: Tensor<3>, weight: Tensor<2>, bias: Tensor<1>) -> Tensor<3> {
    let [batch, length, channels] = x.dims();
    let taps = weight.dims()[0];
    let padding = Tensor::<3>::zeros([batch, taps - 1, channels], &x.device());
    let padded = Tensor::cat(vec![padding, x], 1);
    let mut p = bias
        .reshape([1, 1, channels])
        .repeat_dim(0, batch)
        .repeat_dim(1, length);
    for tap in 0..taps {
        let shifted = padded.clone().slice(s![.., tap..tap + length, ..]);
        let w = weight
            .clone()
            .slice(s![tap..tap + 1, ..])
            .reshape([1, 1, channels]);
        p = p + shifted * w;
    }
    silu(p)
}

/// A tensor that autodiff tracks.
fn leaf<const D: usize>(values: &[f32], dims: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values.to_vec(), dims), device).require_grad()
}

fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

/// The output and the gradients of `x`, the taps and the bias of `sum(y *
/// loss_weights)` on the autodiff `device`, through the fused op or the
/// tensor-op convolution.
fn outputs_and_gradients(
    conv: &RandomConv,
    loss_weights: &[f32],
    device: &Device,
    fused: bool,
) -> [Vec<f32>; 4] {
    let ConvShape {
        batch,
        length,
        channels,
        taps,
    } = conv.shape;
    let [x, weight, bias] = &conv.values;
    let x_t = leaf(x, [batch, length, channels], device);
    let w_t = leaf(weight, [taps, channels], device);
    let b_t = leaf(bias, [channels], device);
    let y = match fused {
        true => super::causal_conv_silu(x_t.clone(), w_t.clone(), b_t.clone()),
        false => tensor_op_conv_silu(x_t.clone(), w_t.clone(), b_t.clone()),
    };
    let loss_weights = Tensor::<3>::from_data(
        TensorData::new(loss_weights.to_vec(), [batch, length, channels]),
        device,
    );
    let grads = (y.clone() * loss_weights).sum().backward();
    [
        values(y),
        values(x_t.grad(&grads).expect("grad x")),
        values(w_t.grad(&grads).expect("grad w")),
        values(b_t.grad(&grads).expect("grad bias")),
    ]
}

/// Asserts that `found` is within `tolerance` of `expected` relative to
/// `max(|expected|, 1e-2)`, for the output and each gradient.
fn assert_close(found: &[Vec<f32>; 4], expected: &[Vec<f32>; 4], tolerance: f32) {
    let names = ["y", "x", "weight", "bias"];
    for (name, (found, expected)) in names.iter().zip(found.iter().zip(expected)) {
        let worst = found
            .iter()
            .zip(expected)
            .map(|(f, e)| (f - e).abs() / e.abs().max(1e-2))
            .fold(0.0, f32::max);
        assert!(
            worst < tolerance,
            "{name}: worst relative difference {worst:e}"
        );
    }
}

#[test]
fn op_gradients_match_autodiff_of_the_tensor_op_convolution() {
    let conv = RandomConv::new(SHAPE, 4);
    let loss_weights = RandomConv::new(SHAPE, 5).values[0].clone();
    let device = Device::flex().autodiff();
    assert_close(
        &outputs_and_gradients(&conv, &loss_weights, &device, true),
        &outputs_and_gradients(&conv, &loss_weights, &device, false),
        1e-4,
    );
}

#[cfg(feature = "wgpu")]
#[test]
fn gpu_op_matches_the_cpu_op_forward_and_backward() {
    let conv = RandomConv::new(SHAPE, 6);
    let loss_weights = RandomConv::new(SHAPE, 7).values[0].clone();
    let gpu = crate::compute::ComputeDevice::Wgpu
        .device()
        .unwrap_or_else(|error| panic!("{error}"))
        .autodiff();
    assert_close(
        &outputs_and_gradients(&conv, &loss_weights, &gpu, true),
        &outputs_and_gradients(&conv, &loss_weights, &Device::flex().autodiff(), true),
        1e-4,
    );
}

#[test]
fn every_simd_level_gives_the_same_bits() {
    let conv = RandomConv::new(SHAPE, 6);
    let grad_y = RandomConv::new(SHAPE, 7).values[0].clone();
    let baseline_y = causal_conv_silu_on(Simd::Baseline, &conv.inputs());
    let baseline = causal_conv_silu_backward_on(Simd::Baseline, &conv.inputs(), &grad_y);
    let bits = |values: &[f32]| values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for simd in Simd::available() {
        let y = causal_conv_silu_on(simd, &conv.inputs());
        let grads = causal_conv_silu_backward_on(simd, &conv.inputs(), &grad_y);
        assert_eq!(bits(&y), bits(&baseline_y), "{simd:?}: y");
        assert_eq!(bits(&grads.x), bits(&baseline.x), "{simd:?}: x");
        assert_eq!(bits(&grads.weight), bits(&baseline.weight), "{simd:?}: w");
        assert_eq!(bits(&grads.bias), bits(&baseline.bias), "{simd:?}: bias");
    }
}
