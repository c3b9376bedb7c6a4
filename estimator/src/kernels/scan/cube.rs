//! The selective scan on burn's GPU backends (cubecl: wgpu here), built
//! with the `wgpu` feature: the recurrences of [`super::kernel`] as cubecl
//! kernels, one thread a batch element and channel, stepping through time
//! with its `state` values in registers.
//!
//! The backward recomputes the states into a scratch tensor and walks
//! back through it. The gradients of `B`, `C` (summed over the channels),
//! `A` (over the batch) and `D` (over batch and time) are written per
//! thread and summed by burn's reductions, so that no thread waits on
//! another. The scratch and the shares of `B` and `C` are `length x
//! channels x state` floats a sequence (4.9 MB at the paper's sizes): the
//! backward runs over chunks of sequences that keep each under
//! [`CHUNK_BYTES`], as wgpu binds at most 128 MiB a buffer by default.

use burn::backend::ops::FloatTensorOps;
use burn::backend::{Cube, Shape, TensorMetadata};
use burn_cubecl::cubecl;
use burn_cubecl::tensor::CubeTensor;
use cubecl::prelude::*;

use super::{ScanTensors, SelectiveScanBackend};
use crate::kernels::cube_op::{
    contiguous_f32, elementwise_launch, empty_f32, sigmoid, silu, softplus,
};

/// `y = scan(u, delta, A, B, C, D) * SiLU(z)` for the thread's batch
/// element and channel (layouts in [`super::kernel`]).
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn scan_forward(
    u: &[f32],
    delta: &[f32],
    a: &[f32],
    b: &[f32],
    c: &[f32],
    d: &[f32],
    z: &[f32],
    y: &mut [f32],
    lanes: usize,
    length: usize,
    channels: usize,
    #[comptime] state: usize,
) {
    let lane = ABSOLUTE_POS;
    if lane >= lanes {
        terminate!();
    }
    let sequence = lane / channels;
    let channel = lane % channels;
    let mut h = zeroed(state);
    for t in 0..length {
        let at = (sequence * length + t) * channels + channel;
        let bt = (sequence * length + t) * state;
        advance(&mut h, u, delta, a, b, at, bt, channel, state);
        let mut s = d[channel] * u[at];
        #[unroll]
        for n in 0..state {
            s += c[bt + n] * h[n];
        }
        y[at] = s * silu(z[at]);
    }
}

/// `state` registers set to zero.
#[cube]
fn zeroed(#[comptime] state: usize) -> Array<f32> {
    let mut registers = Array::<f32>::new(state);
    #[unroll]
    for n in 0..state {
        registers[n] = 0.0;
    }
    registers
}

/// One step of the recurrence, `h = exp(dt A) h + dt B u`, for the
/// element `at` of `u` and `delta` (channel `channel`) and the row `bt` of
/// `B`.
#[cube]
#[allow(clippy::too_many_arguments)]
fn advance(
    h: &mut Array<f32>,
    u: &[f32],
    delta: &[f32],
    a: &[f32],
    b: &[f32],
    at: usize,
    bt: usize,
    channel: usize,
    #[comptime] state: usize,
) {
    let step = softplus(delta[at]);
    let input = u[at];
    #[unroll]
    for n in 0..state {
        h[n] = (step * a[channel * state + n]).exp() * h[n] + step * b[bt + n] * input;
    }
}

/// The largest scratch or share buffer of one backward launch, bytes.
const CHUNK_BYTES: usize = 64 << 20;

/// The gradients of the thread's batch element (from `first`, the chunk's
/// first) and channel: `grad_u`, `grad_delta`, `grad_z` in place; its
/// shares of `grad_B`, `grad_C` (`[chunk, length, state, channels]`),
/// `grad_A` (`[batch, channels, state]`) and `grad_D` (`[batch,
/// channels]`), summed on the host.
#[cube(launch)]
#[allow(clippy::too_many_arguments)]
fn scan_backward(
    u: &[f32],
    delta: &[f32],
    a: &[f32],
    b: &[f32],
    c: &[f32],
    d: &[f32],
    z: &[f32],
    grad_y: &[f32],
    states: &mut [f32],
    grad_u: &mut [f32],
    grad_delta: &mut [f32],
    grad_z: &mut [f32],
    grad_b_shares: &mut [f32],
    grad_c_shares: &mut [f32],
    grad_a_shares: &mut [f32],
    grad_d_shares: &mut [f32],
    first: usize,
    lanes: usize,
    length: usize,
    channels: usize,
    #[comptime] state: usize,
) {
    let local = ABSOLUTE_POS;
    if local >= lanes {
        terminate!();
    }
    let in_chunk = local / channels;
    let sequence = first + in_chunk;
    let channel = local % channels;
    let lane = sequence * channels + channel;
    let mut h = zeroed(state);
    for t in 0..length {
        let at = (sequence * length + t) * channels + channel;
        let bt = (sequence * length + t) * state;
        advance(&mut h, u, delta, a, b, at, bt, channel, state);
        #[unroll]
        for n in 0..state {
            states[(local * length + t) * state + n] = h[n];
        }
    }

    let mut grad_h = zeroed(state);
    let mut grad_a = zeroed(state);
    let mut grad_d = 0.0f32;
    for back in 0..length {
        let t = length - 1 - back;
        let at = (sequence * length + t) * channels + channel;
        let bt = (sequence * length + t) * state;
        let step = softplus(delta[at]);
        let input = u[at];
        let gate = z[at];
        let gate_sigmoid = sigmoid(gate);
        let mut s = d[channel] * input;
        #[unroll]
        for n in 0..state {
            s += c[bt + n] * states[(local * length + t) * state + n];
        }
        grad_z[at] = grad_y[at] * s * gate_sigmoid * (1.0 + gate * (1.0 - gate_sigmoid));
        let grad_s = grad_y[at] * gate * gate_sigmoid;
        grad_d += grad_s * input;
        let mut grad_input = grad_s * d[channel];
        let mut grad_step = 0.0f32;
        #[unroll]
        for n in 0..state {
            let current = states[(local * length + t) * state + n];
            let mut previous = 0.0f32;
            if t > 0 {
                previous = states[(local * length + t - 1) * state + n];
            }
            let a_n = a[channel * state + n];
            let decay = (step * a_n).exp();
            let share = (((in_chunk * length + t) * state) + n) * channels + channel;
            grad_h[n] += grad_s * c[bt + n];
            grad_c_shares[share] = grad_s * current;
            let grad_decay = grad_h[n] * previous;
            grad_step += grad_decay * decay * a_n + grad_h[n] * b[bt + n] * input;
            grad_a[n] += grad_decay * decay * step;
            grad_b_shares[share] = grad_h[n] * step * input;
            grad_input += grad_h[n] * step * b[bt + n];
            grad_h[n] *= decay;
        }
        grad_u[at] = grad_input;
        grad_delta[at] = grad_step * sigmoid(delta[at]);
    }
    #[unroll]
    for n in 0..state {
        grad_a_shares[lane * state + n] = grad_a[n];
    }
    grad_d_shares[lane] = grad_d;
}

/// The sizes of a scan's inputs: batch, length, channels, state.
fn scan_sizes(inputs: &ScanTensors<Cube>) -> [usize; 4] {
    let [batch, length, channels] = inputs.u.shape().dims::<3>();
    let [_, state] = inputs.a.shape().dims::<2>();
    [batch, length, channels, state]
}

/// The seven inputs, each contiguous in row-major order, as the kernels read them.
fn contiguous_inputs(inputs: ScanTensors<Cube>) -> [CubeTensor; 7] {
    let ScanTensors {
        u,
        delta,
        a,
        b,
        c,
        d,
        z,
    } = inputs;
    [u, delta, a, b, c, d, z].map(contiguous_f32)
}

/// `shares` (`[leading.., summed]` flattened) summed over `dim` and
/// reshaped to `shape`.
fn summed(shares: CubeTensor, dim: usize, shape: Shape) -> CubeTensor {
    Cube::float_reshape(Cube::float_sum_dim(shares, dim), shape)
}

impl SelectiveScanBackend for Cube {
    fn selective_scan(inputs: ScanTensors<Self>) -> CubeTensor {
        let [batch, length, channels, state] = scan_sizes(&inputs);
        let [u, delta, a, b, c, d, z] = contiguous_inputs(inputs);
        let y = empty_f32(&u, u.shape());
        let lanes = batch * channels;
        let (count, dim) = elementwise_launch(&u, lanes);
        scan_forward::launch(
            &u.client.clone(),
            count,
            dim,
            u.into_buffer_arg(),
            delta.into_buffer_arg(),
            a.into_buffer_arg(),
            b.into_buffer_arg(),
            c.into_buffer_arg(),
            d.into_buffer_arg(),
            z.into_buffer_arg(),
            y.clone().into_buffer_arg(),
            lanes,
            length,
            channels,
            state,
        );
        y
    }

    fn selective_scan_backward(inputs: ScanTensors<Self>, grad_y: CubeTensor) -> ScanTensors<Self> {
        let [batch, length, channels, state] = scan_sizes(&inputs);
        let [u, delta, a, b, c, d, z] = contiguous_inputs(inputs);
        let grad_y = contiguous_f32(grad_y);
        let [grad_u, grad_delta, grad_z] = [(); 3].map(|()| empty_f32(&u, u.shape()));
        let grad_a_shares = empty_f32(&u, Shape::new([batch, channels, state]));
        let grad_d_shares = empty_f32(&u, Shape::new([batch, channels]));
        let sequence_bytes = length * channels * state * size_of::<f32>();
        let chunk = (CHUNK_BYTES / sequence_bytes).clamp(1, batch.max(1));
        let mut grad_b_chunks = Vec::new();
        let mut grad_c_chunks = Vec::new();
        for first in (0..batch).step_by(chunk) {
            let sequences = chunk.min(batch - first);
            let lanes = sequences * channels;
            let states = empty_f32(&u, Shape::new([lanes, length, state]));
            let share_shape = Shape::new([sequences, length, state, channels]);
            let [grad_b_shares, grad_c_shares] =
                [(); 2].map(|()| empty_f32(&u, share_shape.clone()));
            let (count, dim) = elementwise_launch(&u, lanes);
            scan_backward::launch(
                &u.client.clone(),
                count,
                dim,
                u.clone().into_buffer_arg(),
                delta.clone().into_buffer_arg(),
                a.clone().into_buffer_arg(),
                b.clone().into_buffer_arg(),
                c.clone().into_buffer_arg(),
                d.clone().into_buffer_arg(),
                z.clone().into_buffer_arg(),
                grad_y.clone().into_buffer_arg(),
                states.into_buffer_arg(),
                grad_u.clone().into_buffer_arg(),
                grad_delta.clone().into_buffer_arg(),
                grad_z.clone().into_buffer_arg(),
                grad_b_shares.clone().into_buffer_arg(),
                grad_c_shares.clone().into_buffer_arg(),
                grad_a_shares.clone().into_buffer_arg(),
                grad_d_shares.clone().into_buffer_arg(),
                first,
                lanes,
                length,
                channels,
                state,
            );
            let chunk_shape = Shape::new([sequences, length, state]);
            grad_b_chunks.push(summed(grad_b_shares, 3, chunk_shape.clone()));
            grad_c_chunks.push(summed(grad_c_shares, 3, chunk_shape));
        }
        ScanTensors {
            u: grad_u,
            delta: grad_delta,
            a: summed(grad_a_shares, 0, a.shape()),
            b: Cube::float_cat(grad_b_chunks, 0),
            c: Cube::float_cat(grad_c_chunks, 0),
            d: summed(grad_d_shares, 0, d.shape()),
            z: grad_z,
        }
    }
}
