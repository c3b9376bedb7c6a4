//! The simulator: a quadrotor flying a reference trajectory through an
//! indoor arena, observed by an IMU (and, later, a stereo camera).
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
