//! The simulator: a quadrotor flying a reference trajectory through an
//! indoor arena, observed by an IMU and a stereo camera, with faults
//! injected on a schedule.
//!
//! - [`dynamics`]: the arena and the rapier quadrotor (rotors, motor lag,
//!   rotor drag), stepped at 1 kHz.
//! - [`control`]: the geometric controller that tracks the reference.
//! - [`trajectory`]: reference trajectories (hover, circle, figure-8,
//!   square, random loops, replays of recorded flights).
//! - [`imu`]: the IMU model (Kalibr's noise convention: white noise and
//!   bias random walk).
//! - [`camera`]: the stereo rig and image formation (exposure, motion
//!   blur, lens distortion, sensor noise).
//! - [`render`]: the wgpu renderer of the textured arena.
//! - [`faults`]: the fault schedule and its injection into the sensors.
//! - [`flight`]: the flight loop that drives all of these and hands each
//!   sample to a recorder.
//! - [`record`]: the recorder that writes an EuRoC ASL dataset.
//!
//! World frame: z up, gravity `-9.81 m/s^2` along z, origin at the centre of
//! the arena floor. (rapier's default gravity is -Y; this crate always passes
//! its own z-up gravity.)

pub mod camera;
pub mod control;
pub mod dynamics;
pub mod faults;
pub mod flight;
pub mod imu;
pub mod record;
pub mod render;
pub mod trajectory;
