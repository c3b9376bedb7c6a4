//! The bottom crate of the MUSE harness: the sensor interface and everything
//! that estimates from it.
//!
//! - [`lie`]: SO(3) and SE(3) on nalgebra (exp, log, Jacobians), tangent order
//!   `[rho; phi]`.
//! - [`data`]: sensor data types (`ImuSample`, `PoseStamped`, ...), time as
//!   `i64` nanoseconds.
//! - [`formats`]: EuRoC ASL folders, TUM trajectories, Kalibr-style YAML.
//! - [`inertial`]: strapdown integration of IMU samples.
//! - [`metrics`]: measures of sensor logs and estimates (Allan deviation).
//!
//! The simulator depends on this crate, never the other way round, so that
//! the estimator runs on real data with no simulator linked in.

pub mod data;
pub mod formats;
pub mod inertial;
pub mod lie;
pub mod metrics;
pub mod muse;
pub mod vio;
