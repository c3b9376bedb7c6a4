//! The causal convolution and SiLU on burn's GPU backends (cubecl: wgpu
//! here), built with the `wgpu` feature: [`super::kernel`]'s sums as cubecl
//! kernels, one thread an output element (forward and `grad_x`) or a
//! channel (`grad_weight`, `grad_bias`, summed over batch and time).

use burn::backend::{Cube, TensorMetadata};
use burn_cubecl::cubecl;
use burn_cubecl::tensor::CubeTensor;
use cubecl::prelude::*;

use super::{CausalConvBackend, ConvTensors};
use crate::kernels::cube_op::{contiguous_f32, elementwise_launch, empty_f32, sigmoid, silu};

/// `p[t,c] = bias[c] + sum_k w[k,c] x[t - (K - 1) + k, c]` at `index`
/// (`[batch, length, channels]` flattened).
#[cube]
fn pre_activation(
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    index: usize,
    length: usize,
    channels: usize,
    #[comptime] taps: usize,
) -> f32 {
    let channel = index % channels;
    let t = (index / channels) % length;
    let mut p = bias[channel];
    #[unroll]
    for k in 0..taps {
        if t + k >= taps - 1 {
            p += weight[k * channels + channel] * x[index + (k + 1) * channels - taps * channels];
        }
    }
    p
}

/// `y = SiLU(p)` an element.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn conv_forward(
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    y: &mut [f32],
    elements: usize,
    length: usize,
    channels: usize,
    #[comptime] taps: usize,
) {
    let index = ABSOLUTE_POS;
    if index >= elements {
        terminate!();
    }
    let p = pre_activation(x, weight, bias, index, length, channels, taps);
    y[index] = silu(p);
}

/// `d loss / d p = grad_y SiLU'(p)` an element.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn conv_grad_pre(
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    grad_y: &[f32],
    grad_p: &mut [f32],
    elements: usize,
    length: usize,
    channels: usize,
    #[comptime] taps: usize,
) {
    let index = ABSOLUTE_POS;
    if index >= elements {
        terminate!();
    }
    let p = pre_activation(x, weight, bias, index, length, channels, taps);
    let s = sigmoid(p);
    grad_p[index] = grad_y[index] * s * (1.0 + p * (1.0 - s));
}

/// `grad_x[t,c] = sum_k w[k,c] grad_p[t + (K - 1) - k, c]` an element.
#[cube(launch)]
fn conv_grad_x(
    weight: &[f32],
    grad_p: &[f32],
    grad_x: &mut [f32],
    elements: usize,
    length: usize,
    channels: usize,
    #[comptime] taps: usize,
) {
    let index = ABSOLUTE_POS;
    if index >= elements {
        terminate!();
    }
    let channel = index % channels;
    let t = (index / channels) % length;
    let mut sum = 0.0f32;
    #[unroll]
    for k in 0..taps {
        if t + taps - 1 - k < length {
            sum += weight[k * channels + channel] * grad_p[index + (taps - 1 - k) * channels];
        }
    }
    grad_x[index] = sum;
}

/// `grad_w[k,c] = sum_{b,t} grad_p[t,c] x[t - (K - 1) + k, c]` and
/// `grad_bias[c] = sum_{b,t} grad_p[t,c]`, a thread a channel.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn conv_grad_parameters(
    x: &[f32],
    grad_p: &[f32],
    grad_weight: &mut [f32],
    grad_bias: &mut [f32],
    sequences: usize,
    length: usize,
    channels: usize,
    #[comptime] taps: usize,
) {
    let channel = ABSOLUTE_POS;
    if channel >= channels {
        terminate!();
    }
    let mut sums = Array::<f32>::new(taps);
    #[unroll]
    for k in 0..taps {
        sums[k] = 0.0;
    }
    let mut bias_sum = 0.0f32;
    for row in 0..sequences * length {
        let t = row % length;
        let index = row * channels + channel;
        let g = grad_p[index];
        bias_sum += g;
        #[unroll]
        for k in 0..taps {
            if t + k >= taps - 1 {
                sums[k] += g * x[index + (k + 1) * channels - taps * channels];
            }
        }
    }
    #[unroll]
    for k in 0..taps {
        grad_weight[k * channels + channel] = sums[k];
    }
    grad_bias[channel] = bias_sum;
}

/// The sizes of a convolution's input: batch, length, channels, taps.
fn conv_sizes(inputs: &ConvTensors<Cube>) -> [usize; 4] {
    let [batch, length, channels] = inputs.x.shape().dims::<3>();
    let [taps, _] = inputs.weight.shape().dims::<2>();
    [batch, length, channels, taps]
}

impl CausalConvBackend for Cube {
    fn causal_conv_silu(inputs: ConvTensors<Self>) -> CubeTensor {
        let [batch, length, channels, taps] = conv_sizes(&inputs);
        let [x, weight, bias] = [inputs.x, inputs.weight, inputs.bias].map(contiguous_f32);
        let y = empty_f32(&x, x.shape());
        let elements = batch * length * channels;
        let (count, dim) = elementwise_launch(&x, elements);
        conv_forward::launch(
            &x.client.clone(),
            count,
            dim,
            x.into_buffer_arg(),
            weight.into_buffer_arg(),
            bias.into_buffer_arg(),
            y.clone().into_buffer_arg(),
            elements,
            length,
            channels,
            taps,
        );
        y
    }

    fn causal_conv_silu_backward(
        inputs: ConvTensors<Self>,
        grad_y: CubeTensor,
    ) -> ConvTensors<Self> {
        let [batch, length, channels, taps] = conv_sizes(&inputs);
        let [x, weight, bias] = [inputs.x, inputs.weight, inputs.bias].map(contiguous_f32);
        let grad_y = contiguous_f32(grad_y);
        let elements = batch * length * channels;
        let client = x.client.clone();
        let grad_p = empty_f32(&x, x.shape());
        let (count, dim) = elementwise_launch(&x, elements);
        conv_grad_pre::launch(
            &client,
            count.clone(),
            dim,
            x.clone().into_buffer_arg(),
            weight.clone().into_buffer_arg(),
            bias.clone().into_buffer_arg(),
            grad_y.into_buffer_arg(),
            grad_p.clone().into_buffer_arg(),
            elements,
            length,
            channels,
            taps,
        );
        let grad_x = empty_f32(&x, x.shape());
        conv_grad_x::launch(
            &client,
            count,
            dim,
            weight.clone().into_buffer_arg(),
            grad_p.clone().into_buffer_arg(),
            grad_x.clone().into_buffer_arg(),
            elements,
            length,
            channels,
            taps,
        );
        let grad_weight = empty_f32(&x, weight.shape());
        let grad_bias = empty_f32(&x, bias.shape());
        let (count, dim) = elementwise_launch(&x, channels);
        conv_grad_parameters::launch(
            &client,
            count,
            dim,
            x.into_buffer_arg(),
            grad_p.into_buffer_arg(),
            grad_weight.clone().into_buffer_arg(),
            grad_bias.clone().into_buffer_arg(),
            batch,
            length,
            channels,
            taps,
        );
        ConvTensors {
            x: grad_x,
            weight: grad_weight,
            bias: grad_bias,
        }
    }
}
