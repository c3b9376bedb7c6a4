//! Mamba's causal depthwise convolution and the SiLU after it as one CPU
//! kernel with its analytic backward, as Mamba's `causal_conv1d_fn` with
//! `activation = "silu"` (Dao-AILab/causal-conv1d).
//!
//! For every batch element, step `t` and channel `c`, with `K` taps and
//! zeros before the start:
//!
//! ```text
//! p[t,c] = bias[c] + sum_k w[k,c] x[t - (K - 1) + k, c]
//! y[t,c] = p[t,c] sigmoid(p[t,c])
//! ```
//!
//! Layout (row-major, `f32`): `x`, `y`: `[batch, length, channels]`; `w`:
//! `[taps, channels]` (tap `K - 1` multiplies the current step); `bias`:
//! `[channels]`. Written with burn tensor ops, the convolution was a
//! padded copy, a repeated bias and four shifted products and sums, and
//! the SiLU a libm `exp` an element, each a tensor the size of the
//! sequence with its own backward: a third of a training step. The
//! backward recomputes `p` a step at a time instead of keeping it. Batch
//! elements run in parallel on rayon; the loops run over the channels and
//! vectorise.

use rayon::prelude::*;

use crate::kernels::scan::kernel::sigmoid;
use muse_core::simd::{Simd, with_simd};

/// Sizes of one convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvShape {
    /// Sequences in the batch.
    pub batch: usize,
    /// Time steps per sequence.
    pub length: usize,
    /// Channels (`d_inner` of the Mamba block).
    pub channels: usize,
    /// Taps of the kernel (`d_conv`, 4 in Mamba).
    pub taps: usize,
}

impl ConvShape {
    /// Elements of `x` and `y`.
    pub fn sequence_len(&self) -> usize {
        self.batch * self.length * self.channels
    }
}

/// The inputs of a convolution, borrowed; layout in the module doc.
#[derive(Debug, Clone, Copy)]
pub struct ConvInputs<'a> {
    /// Sizes.
    pub shape: ConvShape,
    /// Input sequence `x`.
    pub x: &'a [f32],
    /// Taps `w`, `[taps, channels]`.
    pub weight: &'a [f32],
    /// Bias per channel.
    pub bias: &'a [f32],
}

/// Gradients of a scalar loss with respect to each input, in the inputs'
/// layouts.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvGradients {
    /// d loss / d x.
    pub x: Vec<f32>,
    /// d loss / d w.
    pub weight: Vec<f32>,
    /// d loss / d bias.
    pub bias: Vec<f32>,
}

impl ConvInputs<'_> {
    /// Panics unless every slice has the length its shape implies: a wrong
    /// length is a programming error of the caller, never user input.
    fn check(&self) {
        let shape = self.shape;
        let lengths = [
            ("x", self.x.len(), shape.sequence_len()),
            ("weight", self.weight.len(), shape.taps * shape.channels),
            ("bias", self.bias.len(), shape.channels),
        ];
        for (name, actual, expected) in lengths {
            assert_eq!(
                actual, expected,
                "causal conv: `{name}` has {actual} elements, its shape {shape:?} needs {expected}"
            );
        }
    }

    /// `x` of batch element `batch`, `[length, channels]`.
    fn element(&self, batch: usize) -> &[f32] {
        let sequence = self.shape.length * self.shape.channels;
        &self.x[batch * sequence..(batch + 1) * sequence]
    }

    /// The input rows tap by tap at step `t` of one element's `x`: `(tap,
    /// step)` for the taps that fall inside the sequence.
    fn taps_at(&self, t: usize) -> impl Iterator<Item = (usize, usize)> {
        let reach = self.shape.taps - 1;
        (0..self.shape.taps).filter_map(move |k| (t + k).checked_sub(reach).map(|step| (k, step)))
    }
}

/// `p[t]`, the convolution before the SiLU at step `t` of one element's
/// `x`, into `p`.
#[inline(always)]
fn pre_activation(inputs: &ConvInputs, x: &[f32], t: usize, p: &mut [f32]) {
    let channels = inputs.shape.channels;
    p.copy_from_slice(inputs.bias);
    for (k, step) in inputs.taps_at(t) {
        let row = &x[step * channels..(step + 1) * channels];
        let w_k = &inputs.weight[k * channels..(k + 1) * channels];
        for ((p, w), x) in p.iter_mut().zip(w_k).zip(row) {
            *p = w.mul_add(*x, *p);
        }
    }
}

/// Runs the convolution of one batch element, writing its `y`.
fn forward_element(simd: Simd, inputs: &ConvInputs, batch: usize, y: &mut [f32]) {
    with_simd!(simd, forward_element_body, (inputs: &ConvInputs, batch: usize, y: &mut [f32]) -> ())
}

#[inline(always)]
fn forward_element_body(inputs: &ConvInputs, batch: usize, y: &mut [f32]) {
    let x = inputs.element(batch);
    for (t, y_t) in y.chunks_exact_mut(inputs.shape.channels).enumerate() {
        pre_activation(inputs, x, t, y_t);
        for y in y_t.iter_mut() {
            *y *= sigmoid(*y);
        }
    }
}

/// `y = SiLU(causal_conv(x))`, `[batch, length, channels]`, on the widest
/// [`Simd`] level the CPU runs.
///
/// # Panics
/// When a slice's length does not match `inputs.shape`.
pub fn causal_conv_silu(inputs: &ConvInputs) -> Vec<f32> {
    causal_conv_silu_on(Simd::best(), inputs)
}

/// [`causal_conv_silu`] on `simd` (or the widest level below it the CPU
/// runs).
pub fn causal_conv_silu_on(simd: Simd, inputs: &ConvInputs) -> Vec<f32> {
    inputs.check();
    let mut y = vec![0.0f32; inputs.shape.sequence_len()];
    let sequence = inputs.shape.length * inputs.shape.channels;
    if sequence == 0 {
        return y;
    }
    y.par_chunks_mut(sequence)
        .enumerate()
        .for_each(|(batch, y_batch)| forward_element(simd, inputs, batch, y_batch));
    y
}

/// One batch element's `dL/dw` and `dL/d bias`, summed over the batch
/// afterwards.
struct ParameterGradients {
    weight: Vec<f32>,
    bias: Vec<f32>,
}

/// Backward of one batch element: writes its `dL/dx`, returns its shares of
/// `dL/dw` and `dL/d bias`.
fn backward_element(
    simd: Simd,
    inputs: &ConvInputs,
    batch: usize,
    grad_y: &[f32],
    grad_x: &mut [f32],
) -> ParameterGradients {
    with_simd!(simd, backward_element_body, (inputs: &ConvInputs, batch: usize, grad_y: &[f32], grad_x: &mut [f32]) -> ParameterGradients)
}

/// With `g = dL/dp = dL/dy SiLU'(p)`, `SiLU'(p) = sigmoid(p) (1 + p (1 -
/// sigmoid(p)))`: `dL/d bias += g`, and for each tap `k` reading step `s`,
/// `dL/dw[k] += g x[s]` and `dL/dx[s] += g w[k]`.
#[inline(always)]
fn backward_element_body(
    inputs: &ConvInputs,
    batch: usize,
    grad_y: &[f32],
    grad_x: &mut [f32],
) -> ParameterGradients {
    let ConvShape { channels, taps, .. } = inputs.shape;
    let x = inputs.element(batch);
    let mut parameters = ParameterGradients {
        weight: vec![0.0f32; taps * channels],
        bias: vec![0.0f32; channels],
    };
    let mut p = vec![0.0f32; channels];
    let mut g = vec![0.0f32; channels];
    for (t, grad_y_t) in grad_y.chunks_exact(channels).enumerate() {
        pre_activation(inputs, x, t, &mut p);
        for (((g, p), grad_out), grad_bias) in g
            .iter_mut()
            .zip(&p)
            .zip(grad_y_t)
            .zip(parameters.bias.iter_mut())
        {
            let sigma = sigmoid(*p);
            *g = grad_out * sigma * p.mul_add(1.0 - sigma, 1.0);
            *grad_bias += *g;
        }
        for (k, step) in inputs.taps_at(t) {
            let span = step * channels..(step + 1) * channels;
            let taps_k = k * channels..(k + 1) * channels;
            let (x_s, grad_x_s) = (&x[span.clone()], &mut grad_x[span]);
            let (w_k, grad_w_k) = (
                &inputs.weight[taps_k.clone()],
                &mut parameters.weight[taps_k],
            );
            for ((((grad_x, grad_w), w), x), g) in grad_x_s
                .iter_mut()
                .zip(grad_w_k.iter_mut())
                .zip(w_k)
                .zip(x_s)
                .zip(&g)
            {
                *grad_w = g.mul_add(*x, *grad_w);
                *grad_x = g.mul_add(*w, *grad_x);
            }
        }
    }
    parameters
}

/// Gradients of a loss with respect to every input, given `grad_y` =
/// d loss / d y (`[batch, length, channels]`), on the widest [`Simd`] level
/// the CPU runs.
///
/// # Panics
/// When a slice's length does not match `inputs.shape`.
pub fn causal_conv_silu_backward(inputs: &ConvInputs, grad_y: &[f32]) -> ConvGradients {
    causal_conv_silu_backward_on(Simd::best(), inputs, grad_y)
}

/// [`causal_conv_silu_backward`] on `simd` (or the widest level below it
/// the CPU runs).
pub fn causal_conv_silu_backward_on(
    simd: Simd,
    inputs: &ConvInputs,
    grad_y: &[f32],
) -> ConvGradients {
    inputs.check();
    let shape = inputs.shape;
    assert_eq!(
        grad_y.len(),
        shape.sequence_len(),
        "causal conv backward: grad_y has {} elements, {shape:?} needs {}",
        grad_y.len(),
        shape.sequence_len()
    );
    let mut grads = ConvGradients {
        x: vec![0.0f32; shape.sequence_len()],
        weight: vec![0.0f32; shape.taps * shape.channels],
        bias: vec![0.0f32; shape.channels],
    };
    let sequence = shape.length * shape.channels;
    if sequence == 0 {
        return grads;
    }
    let partials: Vec<ParameterGradients> = grads
        .x
        .par_chunks_mut(sequence)
        .enumerate()
        .map(|(batch, grad_x)| {
            let grad_y_batch = &grad_y[batch * sequence..(batch + 1) * sequence];
            backward_element(simd, inputs, batch, grad_y_batch, grad_x)
        })
        .collect();
    for partial in partials {
        for (total, part) in grads.weight.iter_mut().zip(partial.weight) {
            *total += part;
        }
        for (total, part) in grads.bias.iter_mut().zip(partial.bias) {
            *total += part;
        }
    }
    grads
}
