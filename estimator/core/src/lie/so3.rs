//! SO(3): rotations as unit quaternions, tangent `phi` = rotation vector (rad).
//!
//! Every map here is evaluated from the quaternion, never from a rotation
//! matrix: the angle `2 atan2(|v|, w)` is well conditioned over the whole range
//! `[0, pi]`, including near `pi` where `acos((tr R - 1) / 2)` loses half its
//! digits. Coefficients that cancel catastrophically near zero are evaluated by
//! their Taylor series below 0.5 rad.
//!
//! Reference: Barfoot, *State Estimation for Robotics* (2017), section 7.1.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::{LieGroup, SO3};

/// Below this rotation angle (rad) the coefficient functions switch from their
/// closed forms to 7-term Taylor series. At 0.5 rad the truncated series is
/// exact to about 3e-16 (relative), and above it the closed forms are accurate
/// to about 2e-14 (relative, worst case SE(3)'s `Q` coefficients).
pub(super) const SERIES_ANGLE_RAD: f64 = 0.5;

/// Below this norm of the quaternion's vector part (`sin(angle / 2)`) the log
/// uses the series of `atan(x) / x`, truncated after `x^4` (error below 1e-25).
pub(super) const LOG_SERIES_SIN_HALF_ANGLE: f64 = 1e-4;

/// `sum_k coeffs[k] * theta_sq^k`, by Horner's rule.
pub(super) fn series(theta_sq: f64, coeffs: &[f64]) -> f64 {
    coeffs.iter().rev().fold(0.0, |acc, c| acc * theta_sq + c)
}

/// `sin(theta / 2) / theta = sum_k (-1)^k theta^2k / (2^(2k+1) (2k+1)!)`.
const SIN_HALF_OVER_ANGLE: [f64; 7] = [
    1.0 / 2.0,
    -1.0 / 48.0,
    1.0 / 3_840.0,
    -1.0 / 645_120.0,
    1.0 / 185_794_560.0,
    -1.0 / 81_749_606_400.0,
    1.0 / 51_011_754_393_600.0,
];

/// `(1 - cos theta) / theta^2 = sum_k (-1)^k theta^2k / (2k+2)!`.
const ONE_MINUS_COS_OVER_ANGLE_SQ: [f64; 7] = [
    1.0 / 2.0,
    -1.0 / 24.0,
    1.0 / 720.0,
    -1.0 / 40_320.0,
    1.0 / 3_628_800.0,
    -1.0 / 479_001_600.0,
    1.0 / 87_178_291_200.0,
];

/// `(theta - sin theta) / theta^3 = sum_k (-1)^k theta^2k / (2k+3)!`.
const ANGLE_MINUS_SIN_OVER_ANGLE_CUBED: [f64; 7] = [
    1.0 / 6.0,
    -1.0 / 120.0,
    1.0 / 5_040.0,
    -1.0 / 362_880.0,
    1.0 / 39_916_800.0,
    -1.0 / 6_227_020_800.0,
    1.0 / 1_307_674_368_000.0,
];

/// `(1 - (theta / 2) cot(theta / 2)) / theta^2 = sum_{n>=1} |B_2n| theta^(2n-2) / (2n)!`
/// (Bernoulli numbers; the series converges for `theta < 2 pi`).
const INVERSE_JACOBIAN_COEFF: [f64; 7] = [
    1.0 / 12.0,
    1.0 / 720.0,
    1.0 / 30_240.0,
    1.0 / 1_209_600.0,
    1.0 / 47_900_160.0,
    691.0 / 1_307_674_368_000.0,
    1.0 / 74_724_249_600.0,
];

/// `sin(theta / 2) / theta`, the scale from rotation vector to quaternion
/// vector part.
pub(super) fn sin_half_over_angle(theta: f64) -> f64 {
    if theta < SERIES_ANGLE_RAD {
        series(theta * theta, &SIN_HALF_OVER_ANGLE)
    } else {
        (0.5 * theta).sin() / theta
    }
}

/// `(1 - cos theta) / theta^2`, the `phi^` coefficient of `J_l`. The closed form
/// is written as `2 sin^2(theta / 2) / theta^2`, which does not cancel.
pub(super) fn one_minus_cos_over_angle_sq(theta: f64) -> f64 {
    if theta < SERIES_ANGLE_RAD {
        series(theta * theta, &ONE_MINUS_COS_OVER_ANGLE_SQ)
    } else {
        let s = (0.5 * theta).sin() / theta;
        2.0 * s * s
    }
}

/// `(theta - sin theta) / theta^3`, the `phi^2` coefficient of `J_l` and the
/// first coefficient of SE(3)'s `Q`.
pub(super) fn angle_minus_sin_over_angle_cubed(theta: f64) -> f64 {
    if theta < SERIES_ANGLE_RAD {
        series(theta * theta, &ANGLE_MINUS_SIN_OVER_ANGLE_CUBED)
    } else {
        (theta - theta.sin()) / (theta * theta * theta)
    }
}

/// `(1 - (theta / 2) cot(theta / 2)) / theta^2`
/// `= 1 / theta^2 - (1 + cos theta) / (2 theta sin theta)`, the `phi^2`
/// coefficient of `J_l^-1`; singular at `theta = 2 pi`.
pub(super) fn inverse_jacobian_coeff(theta: f64) -> f64 {
    if theta < SERIES_ANGLE_RAD {
        series(theta * theta, &INVERSE_JACOBIAN_COEFF)
    } else {
        let half = 0.5 * theta;
        (1.0 - half * half.cos() / half.sin()) / (theta * theta)
    }
}

/// `2 atan2(n, w) / n`, the scale from a quaternion's vector part (norm `n`,
/// scalar part `w >= 0`) to the rotation vector.
pub(super) fn angle_over_vector_norm(n: f64, w: f64) -> f64 {
    if n < LOG_SERIES_SIN_HALF_ANGLE {
        // 2 atan(x) / n with x = n / w: (2 / w) (1 - x^2 / 3 + x^4 / 5).
        let x_sq = (n / w) * (n / w);
        2.0 / w * (1.0 - x_sq / 3.0 + x_sq * x_sq / 5.0)
    } else {
        2.0 * n.atan2(w) / n
    }
}

/// The skew-symmetric matrix `phi^` with `phi^ p = phi x p`.
///
/// `phi`: a rotation vector (rad) or any 3-vector.
pub fn hat(phi: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(
        0.0, -phi.z, phi.y, //
        phi.z, 0.0, -phi.x, //
        -phi.y, phi.x, 0.0,
    )
}

/// The inverse of [`hat`]: the 3-vector of the skew-symmetric part
/// `(m - m^T) / 2` of `m`, so `vee(hat(phi)) = phi` exactly.
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// The exponential map: the rotation by angle `|phi|` (rad) about axis
/// `phi / |phi|`, i.e. `expm(hat(phi))` (Rodrigues).
///
/// Computed as the quaternion `[cos(theta / 2); sin(theta / 2) / theta * phi]`,
/// with the Taylor series of `sin(theta / 2) / theta` for small angles, so
/// `exp(0)` is exactly the identity. Any angle is accepted.
pub fn exp(phi: &Vector3<f64>) -> SO3 {
    let theta = phi.norm();
    let v = phi * sin_half_over_angle(theta);
    UnitQuaternion::new_normalize(Quaternion::new((0.5 * theta).cos(), v.x, v.y, v.z))
}

/// The logarithm: the rotation vector `phi` (rad) with `exp(phi) = r` and
/// angle `|phi|` in `[0, pi]`.
///
/// Computed from the quaternion `(w, v)` taken with `w >= 0` (so the angle
/// `2 atan2(|v|, w)` is at most `pi`), which stays accurate near `pi` (where
/// `w -> 0` and the axis `v / |v|` is well defined) and down to zero (series of
/// `atan(x) / x` for small `|v|`; `log(identity)` is exactly 0). At exactly
/// `pi` either of the two equivalent axes may be returned.
pub fn log(r: &SO3) -> Vector3<f64> {
    let q = r.quaternion();
    // q and -q are the same rotation; the one with w >= 0 has angle <= pi.
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    v * angle_over_vector_norm(v.norm(), w)
}

/// The left Jacobian of SO(3),
/// `J_l(phi) = I + (1 - cos theta) / theta^2 phi^ + (theta - sin theta) / theta^3 phi^2`,
/// with `exp(phi + d) ≈ exp(J_l(phi) d) * exp(phi)` for small `d`.
///
/// `phi`: rotation vector (rad), any angle. Barfoot (2017), section 7.1.
pub fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let phi_hat = hat(phi);
    Matrix3::identity()
        + phi_hat * one_minus_cos_over_angle_sq(theta)
        + phi_hat * phi_hat * angle_minus_sin_over_angle_cubed(theta)
}

/// The inverse of [`left_jacobian`],
/// `J_l^-1(phi) = I - phi^ / 2 + (1 / theta^2 - (1 + cos theta) / (2 theta sin theta)) phi^2`.
///
/// `phi`: rotation vector (rad). Valid for `|phi| < 2 pi`: the Jacobian is
/// singular at `2 pi` (and its multiples), where the result is meaningless.
/// Every `log` output (`|phi| <= pi`) is in range. Barfoot (2017), section 7.1.
pub fn left_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let phi_hat = hat(phi);
    Matrix3::identity() - phi_hat * 0.5 + phi_hat * phi_hat * inverse_jacobian_coeff(theta)
}

/// SO(3) with tangent `phi` (rotation vector, rad); see the [`so3`](self)
/// free functions for the conventions.
impl LieGroup<3, 3> for SO3 {
    fn identity() -> Self {
        UnitQuaternion::identity()
    }

    fn compose(&self, other: &Self) -> Self {
        self * other
    }

    fn inverse(&self) -> Self {
        UnitQuaternion::inverse(self)
    }

    fn exp(phi: &Vector3<f64>) -> Self {
        exp(phi)
    }

    fn log(&self) -> Vector3<f64> {
        log(self)
    }

    fn hat(phi: &Vector3<f64>) -> Matrix3<f64> {
        hat(phi)
    }

    fn vee(matrix: &Matrix3<f64>) -> Vector3<f64> {
        vee(matrix)
    }

    /// For SO(3) the adjoint is the rotation matrix itself.
    fn adjoint(&self) -> Matrix3<f64> {
        self.to_rotation_matrix().into_inner()
    }

    fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
        left_jacobian(phi)
    }

    fn left_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
        left_jacobian_inverse(phi)
    }

    fn to_matrix(&self) -> Matrix3<f64> {
        self.to_rotation_matrix().into_inner()
    }
}
