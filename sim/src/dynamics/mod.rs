//! Rigid-body dynamics: the arena, the quadrotor airframe and its rapier
//! world.

pub mod arena;
pub mod vehicle;
pub mod world;

pub use muse_core::inertial::GRAVITY_M_S2;
