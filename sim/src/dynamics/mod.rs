//! Rigid-body dynamics: the arena, the quadrotor airframe and its rapier
//! world.

pub mod arena;
pub mod vehicle;
pub mod world;

pub use muse_estimator::inertial::GRAVITY_M_S2;
