//! The MUSE estimator (Multimodal Uncertainty and State Estimation): a
//! learned, non-zero-mean Gaussian over each SE(3) pose error of a VIO, from
//! images, IMU and the VIO's own output.
//!
//! - [`flight`]: one flight as frame-aligned records (VIO pose and
//!   covariance, ground truth, per-frame sensor features), loaded from a
//!   run folder by running the VIO over it.
//! - [`encoders`]: the pretrained, frozen image (SuperPoint-style) and IMU
//!   (RoNIN-style ResNet1D) encoders, and their pretraining.
//! - [`image_statistics`]: the hand-built per-frame image and track
//!   statistics (the cheap image encoder kept as an ablation).
//! - [`dataset`]: flights on disk as safetensors files and a JSON manifest
//!   (`muse dataset`), readable from Python.
//! - [`window`]: 100-frame windows cut from a flight, both trajectories
//!   re-anchored at the window start, and the error `xi = log(T_gt T_hat^-1)`.
//!
//! Error convention (paper eq. 1-3): `T_err = T_gt * T_hat^-1`,
//! `xi = log(T_err) = [rho; phi]` (m, rad), a left perturbation in the
//! window's frame (each trajectory relative to its own pose at the window
//! start); the corrected pose is `T' = exp(mu) * T_hat` in that frame,
//! `T_hat_s exp(mu) T_hat_s^-1 T_hat` in the VIO's world.

pub mod compute;
pub mod conv;
#[cfg(feature = "wgpu")]
mod cube_op;
pub mod dataset;
mod dense;
pub mod encoders;
pub mod evaluation;
pub mod flight;
pub mod image_statistics;
pub mod inputs;
mod kernel_op;
pub mod ldl;
pub mod loss;
pub mod mamba;
pub mod model;
pub mod param_ids;
pub mod plain;
pub mod predict;
pub mod scan;
pub mod simd;
pub mod stream;
pub mod synthetic;
pub mod train;
pub mod window;
