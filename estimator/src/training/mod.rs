//! Training MUSE.
//!
//! - [`loss`]: the objectives of paper section III-E (geodesic and Gaussian
//!   negative log-likelihood) in normalised units.
//! - [`train`]: the training loop: flights split by flight, windows,
//!   AdamW, validation, checkpoints and resuming.
//! - [`param_ids`]: parameter identities across a checkpoint, so that the
//!   optimiser's states resume on the right tensors.

pub mod loss;
pub mod param_ids;
pub mod train;
