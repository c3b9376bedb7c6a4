//! The bottom crate of the MUSE harness: the sensor interface, its files and
//! the measures of an estimate, with no simulator, VIO or network linked in.
//!
//! - [`lie`]: SO(3) and SE(3) on nalgebra (exp, log, Jacobians), tangent
//!   order `[rho; phi]`.
//! - [`data`]: sensor data types (`ImuSample`, `PoseStamped`, ...), time as
//!   `i64` nanoseconds.
//! - [`formats`]: EuRoC ASL folders, TUM trajectories, Kalibr-style YAML
//!   and the camera model it describes, PNG images, fault timelines, pose
//!   covariances, and atomic file writes.
//! - [`inertial`]: strapdown integration of IMU samples.
//! - [`metrics`]: measures of sensor logs and estimates: Allan deviation,
//!   evo-style ATE and RPE, NEES, and the calibration of a predicted
//!   uncertainty (LL, ENCE, coverage).
//! - [`simd`]: the vector-instruction level the hand-written kernels are
//!   compiled for, picked once at run time.
//!
//! The simulator, the VIO (`muse-vio`) and the MUSE estimator
//! (`muse-estimator`) depend on this crate, never the other way round, so
//! that a user who needs only the formats and metrics compiles neither
//! burn nor a renderer.

pub mod data;
pub mod formats;
pub mod inertial;
pub mod lie;
pub mod metrics;
pub mod simd;
