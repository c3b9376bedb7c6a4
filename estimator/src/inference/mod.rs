//! Running a trained MUSE, and scoring it against the baselines.
//!
//! - [`predict`]: per-window Gaussians in physical units, and a whole
//!   corrected trajectory with its covariance.
//! - [`stream`]: one update per new frame, O(1) in the frames seen.
//! - [`plain`]: the network in plain `f32` loops, the CPU inference path.
//! - [`evaluation`]: MUSE against its baselines on 100-frame overlapping
//!   chunks (paper section IV-B).

pub mod evaluation;
pub mod plain;
pub mod predict;
pub mod stream;
