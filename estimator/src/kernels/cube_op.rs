//! What the cubecl kernels of the MUSE ops share ([`crate::kernels::scan`],
//! [`crate::kernels::conv`] on burn's GPU backends, with the `wgpu` feature): their
//! inputs made contiguous, their outputs allocated, their launch sizes and
//! the activations, written as [`crate::kernels::scan::kernel`] defines them.

use burn::backend::{DType, Shape};
use burn_cubecl::cubecl;
use burn_cubecl::kernel::into_contiguous;
use burn_cubecl::ops::numeric::empty_device_dtype;
use burn_cubecl::tensor::CubeTensor;
use cubecl::calculate_cube_count_elemwise;
use cubecl::prelude::*;

/// `tensor` in row-major order, as the kernels index it.
///
/// # Panics
/// When the tensor is not `f32` (the MUSE network runs in f32).
pub(crate) fn contiguous_f32(tensor: CubeTensor) -> CubeTensor {
    assert_eq!(
        tensor.dtype,
        DType::F32,
        "the MUSE kernels need f32 tensors"
    );
    into_contiguous(tensor)
}

/// A new, uninitialised `f32` tensor of `shape` on `like`'s device.
pub(crate) fn empty_f32(like: &CubeTensor, shape: Shape) -> CubeTensor {
    empty_device_dtype(like.client.clone(), like.device.clone(), shape, DType::F32)
}

/// The cube count and size that give each of `units` threads one index
/// `ABSOLUTE_POS` on `like`'s device.
pub(crate) fn elementwise_launch(like: &CubeTensor, units: usize) -> (CubeCount, CubeDim) {
    let dim = CubeDim::new(&like.client, units);
    (calculate_cube_count_elemwise(&like.client, units, dim), dim)
}

/// `1 / (1 + exp(-x))`.
#[cube]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `x sigmoid(x)`.
#[cube]
pub(crate) fn silu(x: f32) -> f32 {
    x * sigmoid(x)
}

/// `ln(1 + exp(x))`, without overflow for large `x`.
#[cube]
pub(crate) fn softplus(x: f32) -> f32 {
    x.max(0.0) + (1.0 + (-x.abs()).exp()).ln()
}
