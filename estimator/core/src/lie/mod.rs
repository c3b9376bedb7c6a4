//! Lie groups SO(3) and SE(3) on nalgebra.
//!
//! The groups are nalgebra's own types ([`SO3`] is a unit quaternion, [`SE3`]
//! an isometry); this module adds the exponential and logarithm maps, `hat` and
//! `vee`, the adjoint and the left Jacobians, as free functions in [`so3`] and
//! [`se3`] and through the generic [`LieGroup`] trait (in the manner of
//! sophus-rs), so that one test suite runs over both groups.
//!
//! # Conventions
//!
//! - Elements are `a_from_b`: `point_in_a = a_from_b * point_in_b`, and
//!   `a_from_c = a_from_b * b_from_c` (`compose`).
//! - so(3) tangent `phi` (rad): the rotation vector, axis times angle.
//! - se(3) tangent `xi = [rho; phi]`, translation part FIRST (Barfoot's and
//!   DPC-Net's order): `rho` in metres, `phi` in radians.
//! - `exp(xi) = [[exp(phi), J_l(phi) rho], [0, 1]]`, so `rho` is not the
//!   translation unless `phi = 0`.
//! - The left Jacobian `J_l(xi)` is defined by
//!   `exp(xi + d) ≈ exp(J_l(xi) d) * exp(xi)` for small `d`; perturbations are
//!   applied on the left, in frame `a`.
//! - `adjoint(g) v` moves a tangent across `g`:
//!   `g * exp(v) * g^-1 = exp(adjoint(g) v)`. For SE(3) in `[rho; phi]` order
//!   it is `[[R, t^ R], [0, R]]`.
//! - `log` returns rotation angles in `[0, pi]`.
//!
//! Reference: T. D. Barfoot, *State Estimation for Robotics* (2017), section
//! 7.1 (exponential maps, adjoints, Jacobians; eq. 7.86 for the SE(3) `Q`).
//!
//! # Calling the group maps on the aliases
//!
//! nalgebra's `UnitQuaternion` has an inherent `exp(&self)` (the quaternion
//! exponential) that shadows [`LieGroup::exp`] in the path `SO3::exp`. Call
//! [`so3::exp`] / [`se3::exp`], or `<SO3 as LieGroup<3, 3>>::exp`, or go
//! through a generic `G: LieGroup<DOF, DIM>`:
//!
//! ```
//! use muse_core::lie::se3;
//! use nalgebra::Vector6;
//!
//! // 0.3 m along x while turning 90 degrees about z: [rho; phi].
//! let xi = Vector6::new(0.3, 0.0, 0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2);
//! let world_from_body = se3::exp(&xi);
//! assert!((se3::log(&world_from_body) - xi).norm() < 1e-12);
//! // The translation is J_l(phi) rho, not rho: the arc bends towards +y.
//! assert!(world_from_body.translation.y > 0.0);
//! // The adjoint moves a perturbation across the transform.
//! let v = Vector6::new(0.01, -0.02, 0.0, 0.001, 0.0, 0.002);
//! let moved = world_from_body * se3::exp(&v) * world_from_body.inverse();
//! assert!((se3::log(&moved) - se3::adjoint(&world_from_body) * v).norm() < 1e-12);
//! ```

use nalgebra::{SMatrix, SVector};

pub mod se3;
pub mod so3;

#[cfg(test)]
mod tests;

/// A rotation, `a_from_b`.
pub type SO3 = nalgebra::UnitQuaternion<f64>;
/// A rigid transform, `a_from_b`: `point_in_a = a_from_b * point_in_b`.
pub type SE3 = nalgebra::Isometry3<f64>;

/// A matrix Lie group with `DOF` degrees of freedom, acting on homogeneous
/// coordinates of size `DIM` (SO(3): `DOF = 3`, `DIM = 3`; SE(3): `DOF = 6`,
/// `DIM = 4`).
///
/// Tangent vectors follow the module conventions: so(3) is the rotation vector
/// `phi` (rad), se(3) is `[rho; phi]` with the translation part first.
/// Elements are `a_from_b` and compose as `a_from_c = a_from_b.compose(&b_from_c)`.
pub trait LieGroup<const DOF: usize, const DIM: usize>: Sized + Copy {
    /// The identity element.
    fn identity() -> Self;

    /// The group product `self * other` (`a_from_b * b_from_c = a_from_c`).
    fn compose(&self, other: &Self) -> Self;

    /// The inverse element (`a_from_b -> b_from_a`).
    fn inverse(&self) -> Self;

    /// The exponential map from the tangent (so(3): `phi` in rad; se(3):
    /// `[rho; phi]`, rho in m, phi in rad) to the group.
    fn exp(tangent: &SVector<f64, DOF>) -> Self;

    /// The logarithm, inverse of [`LieGroup::exp`]; the rotation angle of the
    /// result is in `[0, pi]`. Tangent order as in [`LieGroup::exp`].
    fn log(&self) -> SVector<f64, DOF>;

    /// The Lie algebra matrix `tangent^` (`DIM x DIM`), with
    /// `exp(tangent) = expm(hat(tangent))`. Tangent order as in [`LieGroup::exp`].
    fn hat(tangent: &SVector<f64, DOF>) -> SMatrix<f64, DIM, DIM>;

    /// The inverse of [`LieGroup::hat`]; the result is in the tangent order of
    /// [`LieGroup::exp`].
    fn vee(matrix: &SMatrix<f64, DIM, DIM>) -> SVector<f64, DOF>;

    /// The adjoint matrix, `self * exp(v) * self^-1 = exp(adjoint * v)`, in the
    /// tangent order of [`LieGroup::exp`].
    fn adjoint(&self) -> SMatrix<f64, DOF, DOF>;

    /// The left Jacobian `J_l(tangent)`:
    /// `exp(tangent + d) ≈ exp(J_l(tangent) d) * exp(tangent)` for small `d`.
    /// Tangent order as in [`LieGroup::exp`].
    fn left_jacobian(tangent: &SVector<f64, DOF>) -> SMatrix<f64, DOF, DOF>;

    /// The inverse of [`LieGroup::left_jacobian`], valid for rotation angles
    /// `|phi| < 2 pi` (it is singular at `2 pi`). Tangent order as in
    /// [`LieGroup::exp`].
    fn left_jacobian_inverse(tangent: &SVector<f64, DOF>) -> SMatrix<f64, DOF, DOF>;

    /// The matrix of the element acting on (homogeneous) coordinates: the
    /// rotation matrix for SO(3), the 4x4 homogeneous transform for SE(3).
    fn to_matrix(&self) -> SMatrix<f64, DIM, DIM>;
}
