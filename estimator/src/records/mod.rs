//! What MUSE learns from and runs on: flights as frame-aligned records,
//! their on-disk form, windows cut from them and the network's inputs.
//!
//! - [`flight`]: one flight as frame-aligned records (VIO pose and
//!   covariance, ground truth, per-frame sensor features), loaded from a
//!   run folder by running the VIO over it.
//! - [`dataset`]: flights on disk as safetensors files and a JSON manifest
//!   (`muse dataset`), readable from Python.
//! - [`window`]: 100-frame windows cut from a flight, both trajectories
//!   re-anchored at the window start, and the error `xi = log(T_gt T_hat^-1)`.
//! - [`inputs`]: the training set's normalisation and batches of network
//!   tensors.
//! - [`synthetic`]: flights with a known, learnable VIO error, built in
//!   memory for tests and benchmarks.

pub mod dataset;
pub mod flight;
pub mod inputs;
pub mod synthetic;
pub mod window;
