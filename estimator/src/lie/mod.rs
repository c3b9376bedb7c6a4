//! Lie groups SO(3) and SE(3) on nalgebra.

/// A rotation, `a_from_b`.
pub type SO3 = nalgebra::UnitQuaternion<f64>;
/// A rigid transform, `a_from_b`: `point_in_a = a_from_b * point_in_b`.
pub type SE3 = nalgebra::Isometry3<f64>;
