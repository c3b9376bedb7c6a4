//! Measures of sensor logs and of estimates.
//!
//! - [`allan`]: overlapping Allan deviation, for IMU noise.
//! - [`evaluation`]: one trajectory against its reference: ATE, RPE and
//!   NEES together, as `muse evaluate` reports them.
//! - [`nees`]: filter consistency, the NEES of pose estimates with
//!   covariance, and the chi-square distribution it is judged against.
//! - [`trajectory`]: trajectory accuracy as evo computes it: time
//!   association, Umeyama alignment, APE (ATE) and RPE.

pub mod allan;
pub mod evaluation;
pub mod nees;
pub mod trajectory;
