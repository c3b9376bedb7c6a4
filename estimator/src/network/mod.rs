//! The MUSE network (paper section III-C to III-E) and its parts.
//!
//! - [`model`]: the whole network: one encoder per stream, tokens joined
//!   along the sequence, four causal Mamba blocks, mean and LDL decoders.
//! - [`mamba`]: one Mamba block (Gu and Dao 2023) on the fused kernels of
//!   [`crate::kernels`].
//! - [`ldl`]: the LDL parameterisation of a 6x6 covariance (paper eq. 8).
//! - [`encoders`]: the pretrained, frozen image (SuperPoint-style) and IMU
//!   (RoNIN-style ResNet1D) encoders, and their pretraining.
//! - [`image_statistics`]: the hand-built per-frame image and track
//!   statistics (the cheap image encoder kept as an ablation).
//! - `dense`: fully connected layers on every token of a batch as one
//!   matrix product.

pub(crate) mod dense;
pub mod encoders;
pub mod image_statistics;
pub mod ldl;
pub mod mamba;
pub mod model;
