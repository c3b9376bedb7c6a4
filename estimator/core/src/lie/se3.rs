//! SE(3): rigid transforms as nalgebra isometries, tangent `xi = [rho; phi]`
//! with the translation part `rho` (m) FIRST and the rotation vector `phi`
//! (rad) second (Barfoot's and DPC-Net's order).
//!
//! `exp(xi) = [[exp(phi), J_l(phi) rho], [0, 1]]`. The left Jacobian is
//! Barfoot's `[[J_l(phi), Q(rho, phi)], [0, J_l(phi)]]` with `Q` from eq. 7.86,
//! whose coefficients are evaluated by Taylor series below
//! 0.5 rad (as in [`so3`]), where their closed forms cancel
//! catastrophically.
//!
//! Reference: Barfoot, *State Estimation for Robotics* (2017), section 7.1.

use nalgebra::{Isometry3, Matrix3, Matrix4, Matrix6, Translation3, Vector3, Vector6};

use super::so3::{self, SERIES_ANGLE_RAD, series};
use super::{LieGroup, SE3};

/// `(theta^2 + 2 cos theta - 2) / (2 theta^4) = sum_{k>=2} (-1)^k theta^(2k-4) / (2k)!`.
const Q_SECOND_COEFF: [f64; 7] = [
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
];

/// `(2 theta - 3 sin theta + theta cos theta) / (2 theta^5)
/// = sum_{k>=2} (-1)^k (k - 1) theta^(2k-4) / (2k+1)!`.
const Q_THIRD_COEFF: [f64; 7] = [
    1.0 / 120.0,
    -1.0 / 2_520.0,
    1.0 / 120_960.0,
    -1.0 / 9_979_200.0,
    1.0 / 1_245_404_160.0,
    -1.0 / 217_945_728_000.0,
    1.0 / 50_812_489_728_000.0,
];

/// The second coefficient of `Q`, `(theta^2 + 2 cos theta - 2) / (2 theta^4)`
/// (Barfoot writes it `-(1 - theta^2 / 2 - cos theta) / theta^4`).
pub(super) fn q_second_coeff(theta: f64) -> f64 {
    if theta < SERIES_ANGLE_RAD {
        series(theta * theta, &Q_SECOND_COEFF)
    } else {
        let theta_sq = theta * theta;
        (theta_sq + 2.0 * theta.cos() - 2.0) / (2.0 * theta_sq * theta_sq)
    }
}

/// The third coefficient of `Q`, `(2 theta - 3 sin theta + theta cos theta) / (2 theta^5)`
/// (Barfoot writes it
/// `-(1/2) ((1 - theta^2 / 2 - cos theta) / theta^4 - 3 (theta - sin theta - theta^3 / 6) / theta^5)`).
pub(super) fn q_third_coeff(theta: f64) -> f64 {
    if theta < SERIES_ANGLE_RAD {
        series(theta * theta, &Q_THIRD_COEFF)
    } else {
        let theta_sq = theta * theta;
        (2.0 * theta - 3.0 * theta.sin() + theta * theta.cos())
            / (2.0 * theta_sq * theta_sq * theta)
    }
}

/// Barfoot's `Q(rho, phi)` (eq. 7.86), the upper-right block of the SE(3) left
/// Jacobian of `[rho; phi]`.
fn q_matrix(rho: &Vector3<f64>, phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let r = so3::hat(rho);
    let p = so3::hat(phi);
    let pr = p * r;
    let rp = r * p;
    let prp = pr * p;
    let ppr = p * pr;
    let rpp = rp * p;
    r * 0.5
        + (pr + rp + prp) * so3::angle_minus_sin_over_angle_cubed(theta)
        + (ppr + rpp - prp * 3.0) * q_second_coeff(theta)
        + (prp * p + p * prp) * q_third_coeff(theta)
}

/// Splits `xi = [rho; phi]` into its translation part `rho` (m) and rotation
/// part `phi` (rad).
fn split(xi: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (
        xi.fixed_rows::<3>(0).into_owned(),
        xi.fixed_rows::<3>(3).into_owned(),
    )
}

/// Stacks `[rho; phi]`.
fn join(rho: &Vector3<f64>, phi: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z)
}

/// The 4x4 Lie algebra matrix `xi^ = [[phi^, rho], [0, 0]]`.
///
/// `xi = [rho; phi]`, translation first: `rho` in m, `phi` in rad.
pub fn hat(xi: &Vector6<f64>) -> Matrix4<f64> {
    let (rho, phi) = split(xi);
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&so3::hat(&phi));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&rho);
    m
}

/// The inverse of [`hat`]: `[rho; phi]` (translation first) from the top three
/// rows of `m`, with `phi` from the skew-symmetric part of the top-left block.
pub fn vee(m: &Matrix4<f64>) -> Vector6<f64> {
    let rho = m.fixed_view::<3, 1>(0, 3).into_owned();
    let phi = so3::vee(&m.fixed_view::<3, 3>(0, 0).into_owned());
    join(&rho, &phi)
}

/// The exponential map, `exp(xi) = [[exp(phi), J_l(phi) rho], [0, 1]]`
/// (`= expm(hat(xi))`).
///
/// `xi = [rho; phi]`, translation first: `rho` in m, `phi` in rad (any angle).
/// The translation of the result is `J_l(phi) rho`, not `rho`, unless `phi = 0`.
pub fn exp(xi: &Vector6<f64>) -> SE3 {
    let (rho, phi) = split(xi);
    Isometry3::from_parts(
        Translation3::from(so3::left_jacobian(&phi) * rho),
        so3::exp(&phi),
    )
}

/// The logarithm: `[rho; phi]` (translation first; `rho` in m, `phi` in rad)
/// with `exp([rho; phi]) = t`, `phi = so3::log(R)` of angle in `[0, pi]` and
/// `rho = J_l^-1(phi) * translation`.
pub fn log(t: &SE3) -> Vector6<f64> {
    let phi = so3::log(&t.rotation);
    let rho = so3::left_jacobian_inverse(&phi) * t.translation.vector;
    join(&rho, &phi)
}

/// The adjoint of `t = (R, p)` in `[rho; phi]` order, `[[R, p^ R], [0, R]]`,
/// so that `t * exp(xi) * t^-1 = exp(adjoint(t) * xi)`.
///
/// A twist `xi` (translation first) expressed in frame `b` maps to
/// `adjoint(a_from_b) * xi` in frame `a`.
pub fn adjoint(t: &SE3) -> Matrix6<f64> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(so3::hat(&t.translation.vector) * r));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    m
}

/// The left Jacobian of SE(3), `[[J_l(phi), Q(rho, phi)], [0, J_l(phi)]]`
/// (Barfoot 2017, eq. 7.86 for `Q`), with
/// `exp(xi + d) ≈ exp(J_l(xi) d) * exp(xi)` for small `d`.
///
/// `xi = [rho; phi]`, translation first: `rho` in m, `phi` in rad (any angle).
pub fn left_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
    let (rho, phi) = split(xi);
    let j = so3::left_jacobian(&phi);
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&j);
    m.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&q_matrix(&rho, &phi));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&j);
    m
}

/// The inverse of [`left_jacobian`],
/// `[[J_l^-1(phi), -J_l^-1(phi) Q(rho, phi) J_l^-1(phi)], [0, J_l^-1(phi)]]`.
///
/// `xi = [rho; phi]`, translation first: `rho` in m, `phi` in rad. Valid for
/// `|phi| < 2 pi` (singular at `2 pi`); every `log` output is in range.
pub fn left_jacobian_inverse(xi: &Vector6<f64>) -> Matrix6<f64> {
    let (rho, phi) = split(xi);
    let j_inv = so3::left_jacobian_inverse(&phi);
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&j_inv);
    m.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-j_inv * q_matrix(&rho, &phi) * j_inv));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&j_inv);
    m
}

/// SE(3) with tangent `[rho; phi]` (translation first, m and rad); see the
/// [`se3`](self) free functions for the conventions.
impl LieGroup<6, 4> for SE3 {
    fn identity() -> Self {
        Isometry3::identity()
    }

    fn compose(&self, other: &Self) -> Self {
        self * other
    }

    fn inverse(&self) -> Self {
        Isometry3::inverse(self)
    }

    fn exp(xi: &Vector6<f64>) -> Self {
        exp(xi)
    }

    fn log(&self) -> Vector6<f64> {
        log(self)
    }

    fn hat(xi: &Vector6<f64>) -> Matrix4<f64> {
        hat(xi)
    }

    fn vee(matrix: &Matrix4<f64>) -> Vector6<f64> {
        vee(matrix)
    }

    fn adjoint(&self) -> Matrix6<f64> {
        adjoint(self)
    }

    fn left_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
        left_jacobian(xi)
    }

    fn left_jacobian_inverse(xi: &Vector6<f64>) -> Matrix6<f64> {
        left_jacobian_inverse(xi)
    }

    fn to_matrix(&self) -> Matrix4<f64> {
        self.to_homogeneous()
    }
}
