//! Measures of sensor logs and of estimates.
//!
//! - [`allan`]: overlapping Allan deviation, for IMU noise.
//! - [`evaluation`]: one trajectory against its reference: ATE, RPE and
//!   NEES together, as `muse score` reports them.
//! - [`nees`]: filter consistency, the NEES of pose estimates with
//!   covariance, and the chi-square distribution it is judged against.
//! - [`trajectory`]: trajectory accuracy as evo computes it: time
//!   association, Umeyama alignment, APE (ATE) and RPE.
//! - [`uncertainty`]: the MUSE paper's scores of a predicted Gaussian over
//!   pose errors on overlapping chunks (corrected RMSE, GEO, LL, NEES,
//!   sigma coverage, ENCE) and its empirical-covariance baseline.

pub mod allan;
pub mod evaluation;
pub mod nees;
pub mod trajectory;
pub mod uncertainty;
