//! Measures of sensor logs and of estimates.
//!
//! - [`allan`]: overlapping Allan deviation, for IMU noise.

pub mod allan;
