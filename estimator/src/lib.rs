//! The MUSE estimator (Multimodal Uncertainty and State Estimation): a
//! learned, non-zero-mean Gaussian over each SE(3) pose error of a VIO, from
//! images, IMU and the VIO's own output (the MUSE paper, section III).
//!
//! The crate sits on [`muse_core`] (Lie groups, sensor data, formats,
//! metrics) and [`muse_vio`] (the toy VIO whose output it corrects); it is
//! the only crate of the harness that links the DL framework (burn). Its
//! modules, by role:
//!
//! - [`records`]: what MUSE learns from: one flight as frame-aligned
//!   records, the on-disk dataset (safetensors + JSON manifest), 100-frame
//!   windows, the network's normalised inputs, and synthetic flights for
//!   tests and benchmarks.
//! - [`network`]: the model (encoders, Mamba blocks, mean and LDL
//!   decoders), its layers, the pretrained frozen encoders and their
//!   pretraining, and the hand-built image-statistics encoder.
//! - [`kernels`]: the hand-written selective scan and causal convolution,
//!   on the CPU and (with the `wgpu` feature) as cubecl GPU kernels, with
//!   their analytic backward passes.
//! - [`compute`]: where the network runs (CPU or wgpu) and seeded draws.
//! - [`training`]: the losses, the training loop and checkpoints.
//! - [`inference`]: running a trained model: per-window prediction, the
//!   streaming update, the plain-loop CPU network, and the evaluation
//!   against the baselines on 100-frame chunks.
//!
//! Error convention (paper eq. 1-3): `T_err = T_gt * T_hat^-1`,
//! `xi = log(T_err) = [rho; phi]` (m, rad), a left perturbation in the
//! window's frame (each trajectory relative to its own pose at the window
//! start); the corrected pose is `T' = exp(mu) * T_hat` in that frame,
//! `T_hat_s exp(mu) T_hat_s^-1 T_hat` in the VIO's world.

pub mod compute;
pub mod inference;
pub mod kernels;
pub mod network;
pub mod records;
pub mod training;
