//! A toy stereo visual-inertial odometry on the sensor interface of
//! `muse-core`: small and readable, but real. It writes each pose with its
//! 6x6 covariance, the input MUSE corrects.
//!
//! - [`camera_model`]: pinhole + radial-tangential cameras and the stereo
//!   rig, triangulation.
//! - [`frontend`]: FAST corners tracked with pyramidal Lucas-Kanade,
//!   matched left to right, triangulated.
//! - [`motion`]: the stereo motion between frames (RANSAC, 3D-3D).
//! - [`filter`]: the error-state EKF with one stochastic clone.
//! - [`initializer`]: gravity and velocity from the first second.
//! - [`odometry`]: the VIO: IMU and frames in, poses with covariance out.
//! - [`dataset`]: the VIO run over an EuRoC ASL folder.

pub mod camera_model;
pub mod dataset;
pub mod filter;
pub mod frontend;
pub mod initializer;
pub mod motion;
pub mod odometry;
