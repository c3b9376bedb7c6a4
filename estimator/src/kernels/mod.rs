//! The hand-written kernels MUSE's Mamba blocks run on, as burn
//! operations with analytic backward passes.
//!
//! - [`scan`]: the selective scan (Mamba's recurrence over the sequence).
//! - [`conv`]: the causal depthwise convolution and SiLU of a block.
//!
//! Each has a CPU kernel (compiled for every [`muse_core::simd`] level) and,
//! with the `wgpu` feature, a cubecl kernel for burn's GPU backends; what
//! the CPU ops share is in `kernel_op`, what the cubecl ops share in
//! `cube_op`.

pub mod conv;
#[cfg(feature = "wgpu")]
mod cube_op;
mod kernel_op;
pub mod scan;
