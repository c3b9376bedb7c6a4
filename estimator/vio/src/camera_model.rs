//! The stereo rig of two pinhole cameras with radial-tangential
//! distortion: the epipolar constraint, and triangulation with a
//! first-order covariance.
//!
//! The camera model itself is `muse_core`'s [`CameraModel`]
//! (`muse_core::formats::camera_model`), re-exported here: the simulator renders through the same projection that
//! the VIO reads from the written calibration, so there is one model, with
//! the rig as built on one side and its calibration on the other. Its
//! conventions (camera frame x right, y down, z forward; pixel `(0, 0)` the
//! centre of the top-left pixel; normalised coordinates `[p.x / p.z,
//! p.y / p.z]`) hold here.

use nalgebra::{Matrix2, Matrix3, Matrix3x4, Matrix4, Vector2, Vector3};
use serde::{Deserialize, Serialize};

pub use muse_core::formats::camera_model::CameraModel;
use muse_core::lie::{SE3, so3};

/// [`StereoRig::is_rectified`] tolerance on rotation angle (rad),
/// off-axis baseline (m), intrinsics (px) and distortion coefficients.
const RECTIFIED_TOLERANCE: f64 = 1e-6;
/// Two rays whose `sin^2` of the angle between them is below this are
/// parallel: no triangulation.
const MIN_SIN2_RAY_ANGLE: f64 = 1e-18;

/// Covariance (normalised units squared) of a normalised point measured by
/// `camera` through a pixel observation with isotropic noise
/// `pixel_sigma_px`: `sigma^2 (J^T J)^-1` with `J` =
/// [`CameraModel::project_jacobian`].
fn normalised_covariance(
    camera: &CameraModel,
    normalised: [f64; 2],
    pixel_sigma_px: f64,
) -> Matrix2<f64> {
    let jacobian = camera.project_jacobian(normalised);
    let information = jacobian.transpose() * jacobian;
    let variance = pixel_sigma_px * pixel_sigma_px;
    information
        .try_inverse()
        .map_or(Matrix2::from_diagonal_element(f64::INFINITY), |inverse| {
            inverse * variance
        })
}

/// Settings of [`StereoRig::triangulate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TriangulationParams {
    /// Standard deviation of the pixel noise on each coordinate of both
    /// observations, pixels; sets the propagated covariance.
    pub pixel_sigma_px: f64,
    /// Points deeper than this in the left camera (m) are rejected: their
    /// parallax is too small for the depth to mean anything.
    pub max_depth_m: f64,
}

impl Default for TriangulationParams {
    fn default() -> Self {
        Self {
            pixel_sigma_px: 0.5,
            max_depth_m: 40.0,
        }
    }
}

/// A triangulated point and its first-order uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triangulated {
    /// The point in the left camera frame, metres.
    pub point_in_left: Vector3<f64>,
    /// Covariance of `point_in_left`, m^2, propagated to first order from
    /// the pixel noise on both observations.
    pub covariance: Matrix3<f64>,
}

/// Two cameras rigidly mounted together: the left (EuRoC `cam0`) and the
/// right (`cam1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoRig {
    /// The left camera (`cam0`).
    pub left: CameraModel,
    /// The right camera (`cam1`).
    pub right: CameraModel,
    /// Pose of the left camera in the right camera's frame:
    /// `point_in_right = right_from_left * point_in_left`, metres. For a
    /// rectified rig with the right camera `b` metres to the right this is
    /// a translation by `[-b, 0, 0]`.
    pub right_from_left: SE3,
}

impl StereoRig {
    /// A rig from the two cameras' poses on the body (`T_BS` of their
    /// `sensor.yaml`): `right_from_left = body_from_cam1^-1 * body_from_cam0`.
    pub fn from_body_poses(
        left: CameraModel,
        body_from_cam0: &SE3,
        right: CameraModel,
        body_from_cam1: &SE3,
    ) -> Self {
        Self {
            left,
            right,
            right_from_left: body_from_cam1.inverse() * body_from_cam0,
        }
    }

    /// Whether the rig is an ideal rectified pair: identical intrinsics and
    /// resolution, no distortion, identity rotation, and the right camera
    /// purely along the left camera's +x axis, all within 1e-6 (rad, px, m).
    /// Rectified rigs take the closed-form disparity paths.
    pub fn is_rectified(&self) -> bool {
        let (l, r) = (&self.left, &self.right);
        let close = |a: f64, b: f64| (a - b).abs() <= RECTIFIED_TOLERANCE;
        let undistorted = |camera: &CameraModel| {
            camera.distortion.is_none_or(|coefficients| {
                coefficients.iter().all(|c| c.abs() <= RECTIFIED_TOLERANCE)
            })
        };
        let t = self.right_from_left.translation.vector;
        let angle = so3::log(&self.right_from_left.rotation).norm();
        l.width == r.width
            && l.height == r.height
            && close(l.fx, r.fx)
            && close(l.fy, r.fy)
            && close(l.cx, r.cx)
            && close(l.cy, r.cy)
            && undistorted(l)
            && undistorted(r)
            && angle <= RECTIFIED_TOLERANCE
            && t.x < -RECTIFIED_TOLERANCE
            && t.y.abs() <= RECTIFIED_TOLERANCE
            && t.z.abs() <= RECTIFIED_TOLERANCE
    }

    /// Distance between the two optical centres, metres.
    pub fn baseline_m(&self) -> f64 {
        self.right_from_left.translation.vector.norm()
    }

    /// The essential matrix `E = [t]_x R` of `right_from_left = (R, t)`:
    /// `[x_r, y_r, 1] E [x_l, y_l, 1]^T = 0` for normalised observations of
    /// one point.
    pub fn essential_matrix(&self) -> Matrix3<f64> {
        so3::hat(&self.right_from_left.translation.vector)
            * self.right_from_left.rotation.to_rotation_matrix().matrix()
    }

    /// Distance of the right observation from the epipolar line of the left
    /// one, in the right image's undistorted pixels (the normalised-plane
    /// distance times the right camera's `fx`). Infinite when the line is
    /// undefined (the left point coincides with the epipole direction).
    pub fn epipolar_distance_px(
        &self,
        left_normalised: [f64; 2],
        right_normalised: [f64; 2],
    ) -> f64 {
        let line = self.essential_matrix() * homogeneous(left_normalised);
        let norm = line.x.hypot(line.y);
        if norm.is_nan() || norm <= 0.0 {
            return f64::INFINITY;
        }
        homogeneous(right_normalised).dot(&line).abs() / norm * self.right.fx
    }

    /// Triangulates one point from its normalised observations in the left
    /// and right cameras.
    ///
    /// Rectified rigs (see [`Self::is_rectified`]) use the closed form
    /// `z = b / (x_l - x_r)` (so `z = fx b / d` for a pixel disparity `d`),
    /// `x = x_l z`, `y = (y_l + y_r) / 2 * z`. Other rigs use the midpoint
    /// method: with rays `lambda_1 f_1` from the left centre and
    /// `c + lambda_2 f_2` from the right centre `c` (left frame),
    /// `A = [f_1, -f_2]` and `lambda = (A^T A)^-1 A^T c`, the point is
    /// `(lambda_1 f_1 + c + lambda_2 f_2) / 2`.
    ///
    /// Returns `None` when the rays are parallel, the point lies behind
    /// either camera, or it is deeper than `params.max_depth_m` in the left
    /// camera.
    ///
    /// Covariance, first order: `Sigma = J Sigma_obs J^T`, where `J` is the
    /// 3x4 Jacobian of the point with respect to `[x_l, y_l, x_r, y_r]` and
    /// `Sigma_obs = diag(Sigma_l, Sigma_r)`, `Sigma_i = sigma^2 (P_i^T
    /// P_i)^-1` with `P_i` the projection Jacobian (pixels per normalised
    /// unit, distortion included) and `sigma = params.pixel_sigma_px`. For
    /// the closed form `J` is analytic (`dz/dx_l = -z^2 / b`, ...); for the
    /// midpoint it follows from differentiating the normal equations:
    /// `d lambda = (A^T A)^-1 (dA^T r - A^T dA lambda)` with the residual
    /// `r = c - A lambda`.
    pub fn triangulate(
        &self,
        left_normalised: [f64; 2],
        right_normalised: [f64; 2],
        params: &TriangulationParams,
    ) -> Option<Triangulated> {
        let (point_in_left, jacobian) = if self.is_rectified() {
            self.triangulate_rectified(left_normalised, right_normalised)?
        } else {
            self.triangulate_midpoint(left_normalised, right_normalised)?
        };
        let point_in_right = self.right_from_left * nalgebra::Point3::from(point_in_left);
        if !(point_in_left.z > 0.0 && point_in_right.z > 0.0)
            || point_in_left.z > params.max_depth_m
            || !point_in_left.iter().all(|c| c.is_finite())
        {
            return None;
        }
        let mut observation_covariance = Matrix4::zeros();
        observation_covariance
            .fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&normalised_covariance(
                &self.left,
                left_normalised,
                params.pixel_sigma_px,
            ));
        observation_covariance
            .fixed_view_mut::<2, 2>(2, 2)
            .copy_from(&normalised_covariance(
                &self.right,
                right_normalised,
                params.pixel_sigma_px,
            ));
        let covariance = jacobian * observation_covariance * jacobian.transpose();
        Some(Triangulated {
            point_in_left,
            covariance: (covariance + covariance.transpose()) * 0.5,
        })
    }

    /// Closed-form rectified triangulation and its Jacobian with respect to
    /// `[x_l, y_l, x_r, y_r]`; `None` for a non-positive disparity.
    fn triangulate_rectified(
        &self,
        left: [f64; 2],
        right: [f64; 2],
    ) -> Option<(Vector3<f64>, Matrix3x4<f64>)> {
        let baseline = -self.right_from_left.translation.vector.x;
        let disparity = left[0] - right[0];
        if disparity.is_nan() || disparity <= 0.0 {
            return None;
        }
        let z = baseline / disparity;
        let y_mean = 0.5 * (left[1] + right[1]);
        let point = Vector3::new(left[0] * z, y_mean * z, z);
        // dz/dx_l = -z^2 / b, dz/dx_r = z^2 / b.
        let dz = z * z / baseline;
        #[rustfmt::skip]
        let jacobian = Matrix3x4::new(
            z - left[0] * dz, 0.0,     left[0] * dz, 0.0,
            -y_mean * dz,     0.5 * z, y_mean * dz,  0.5 * z,
            -dz,              0.0,     dz,           0.0,
        );
        Some((point, jacobian))
    }

    /// Midpoint triangulation and its Jacobian with respect to
    /// `[x_l, y_l, x_r, y_r]`; `None` for parallel rays.
    fn triangulate_midpoint(
        &self,
        left: [f64; 2],
        right: [f64; 2],
    ) -> Option<(Vector3<f64>, Matrix3x4<f64>)> {
        let left_from_right = self.right_from_left.inverse();
        let rotation = left_from_right.rotation.to_rotation_matrix().into_inner();
        let centre = left_from_right.translation.vector;
        let f1 = homogeneous(left);
        let f2 = rotation * homogeneous(right);
        let normal = Matrix2::new(f1.dot(&f1), -f1.dot(&f2), -f1.dot(&f2), f2.dot(&f2));
        let determinant = normal.determinant();
        let parallel_bound = MIN_SIN2_RAY_ANGLE * f1.norm_squared() * f2.norm_squared();
        if determinant.is_nan() || determinant <= parallel_bound {
            return None;
        }
        let normal_inverse = normal.try_inverse()?;
        let a_transpose_c = Vector2::new(f1.dot(&centre), -f2.dot(&centre));
        let lambda = normal_inverse * a_transpose_c;
        let on_left = f1 * lambda.x;
        let on_right = centre + f2 * lambda.y;
        let point = (on_left + on_right) * 0.5;
        let residual = centre - (f1 * lambda.x - f2 * lambda.y);

        // Each input moves one ray direction: x_l, y_l move f1 along the
        // left camera's x, y axes; x_r, y_r move f2 along the right's.
        let directions = [
            (Vector3::x(), Vector3::zeros()),
            (Vector3::y(), Vector3::zeros()),
            (Vector3::zeros(), rotation.column(0).into_owned()),
            (Vector3::zeros(), rotation.column(1).into_owned()),
        ];
        let mut jacobian = Matrix3x4::zeros();
        for (column, (df1, df2)) in directions.iter().enumerate() {
            // dA = [df1, -df2]; dA^T r and A^T dA lambda, A = [f1, -f2].
            let da_lambda = df1 * lambda.x - df2 * lambda.y;
            let rhs = Vector2::new(df1.dot(&residual), -df2.dot(&residual))
                - Vector2::new(f1.dot(&da_lambda), -f2.dot(&da_lambda));
            let d_lambda = normal_inverse * rhs;
            let d_point =
                (f1 * d_lambda.x + df1 * lambda.x + f2 * d_lambda.y + df2 * lambda.y) * 0.5;
            jacobian.set_column(column, &d_point);
        }
        Some((point, jacobian))
    }
}

/// `[x, y, 1]`.
fn homogeneous(normalised: [f64; 2]) -> Vector3<f64> {
    Vector3::new(normalised[0], normalised[1], 1.0)
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use nalgebra::{Point3, Translation3, UnitQuaternion};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// EuRoC MH_01 `cam0/sensor.yaml`, full resolution.
    fn euroc_cam0() -> CameraModel {
        CameraModel {
            width: 752,
            height: 480,
            fx: 458.654,
            fy: 457.296,
            cx: 367.215,
            cy: 248.375,
            distortion: Some([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]),
        }
    }

    /// The simulator's rectified camera (376 x 240, fx = 229.327).
    fn muse_camera() -> CameraModel {
        CameraModel {
            width: 376,
            height: 240,
            fx: 229.327,
            fy: 228.648,
            cx: 183.3575,
            cy: 123.9375,
            distortion: None,
        }
    }

    /// The simulator's rectified rig: 0.11 m baseline.
    fn rectified_rig() -> StereoRig {
        StereoRig {
            left: muse_camera(),
            right: muse_camera(),
            right_from_left: SE3::from_parts(
                Translation3::new(-0.11, 0.0, 0.0),
                UnitQuaternion::identity(),
            ),
        }
    }

    /// A verged, distorted rig: the right camera 0.2 m to the right,
    /// 0.03 m forward, yawed 8 degrees inwards and rolled 2 degrees.
    fn rotated_rig() -> StereoRig {
        let mut right = euroc_cam0();
        right.fx = 455.0;
        right.cx = 370.0;
        let left_from_right = SE3::from_parts(
            Translation3::new(0.2, 0.01, 0.03),
            UnitQuaternion::from_euler_angles(0.0, -8.0_f64.to_radians(), 0.0)
                * UnitQuaternion::from_euler_angles(2.0_f64.to_radians(), 0.0, 0.0),
        );
        StereoRig {
            left: euroc_cam0(),
            right,
            right_from_left: left_from_right.inverse(),
        }
    }

    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        // Box-Muller; 1 - u keeps the logarithm finite.
        let u: f64 = rng.random_range(0.0..1.0);
        let v: f64 = rng.random_range(0.0..1.0);
        (-2.0 * (1.0 - u).ln()).sqrt() * (2.0 * PI * v).cos()
    }

    #[test]
    fn rig_from_body_poses_recovers_the_simulator_baseline() {
        // The simulator's T_BS: camera z along body x, camera x along body -y.
        let rotation = UnitQuaternion::from_matrix(&Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let body_from_cam0 = SE3::from_parts(Translation3::new(0.08, 0.055, 0.0), rotation);
        let body_from_cam1 = SE3::from_parts(Translation3::new(0.08, -0.055, 0.0), rotation);
        let rig = StereoRig::from_body_poses(
            muse_camera(),
            &body_from_cam0,
            muse_camera(),
            &body_from_cam1,
        );
        let t = rig.right_from_left.translation.vector;
        assert!((t - Vector3::new(-0.11, 0.0, 0.0)).norm() < 1e-12, "{t}");
        assert!(rig.is_rectified());
        assert!((rig.baseline_m() - 0.11).abs() < 1e-12);
        assert!(!rotated_rig().is_rectified());
        let mut swapped = rig;
        swapped.right_from_left = rig.right_from_left.inverse();
        assert!(!swapped.is_rectified(), "right camera on the left");
    }

    /// Known points in front of both cameras of `rig`.
    fn known_points(rig: &StereoRig) -> Vec<Vector3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut points = Vec::new();
        while points.len() < 500 {
            let z = rng.random_range(0.5..20.0);
            let p = Vector3::new(
                rng.random_range(-0.6..0.6) * z,
                rng.random_range(-0.4..0.4) * z,
                z,
            );
            let in_right = rig.right_from_left * Point3::from(p);
            if in_right.z > 0.1 {
                points.push(p);
            }
        }
        points
    }

    fn observe(rig: &StereoRig, point: &Vector3<f64>) -> ([f64; 2], [f64; 2]) {
        let in_right = rig.right_from_left * Point3::from(*point);
        (
            [point.x / point.z, point.y / point.z],
            [in_right.x / in_right.z, in_right.y / in_right.z],
        )
    }

    #[test]
    fn triangulation_recovers_known_points_on_rectified_and_rotated_rigs() {
        let params = TriangulationParams::default();
        for rig in [rectified_rig(), rotated_rig()] {
            let points = known_points(&rig);
            assert!(points.len() >= 500);
            for point in &points {
                let (left, right) = observe(&rig, point);
                let triangulated = rig
                    .triangulate(left, right, &params)
                    .unwrap_or_else(|| panic!("no triangulation of {point}"));
                let error = (triangulated.point_in_left - point).norm();
                assert!(error < 1e-9 * point.z, "{point}: error {error:e}");
                assert!(rig.epipolar_distance_px(left, right) < 1e-9);
            }
        }
    }

    #[test]
    fn rectified_closed_form_matches_the_midpoint_method_and_fx_b_over_d() {
        let rig = rectified_rig();
        let params = TriangulationParams::default();
        for depth in [0.5, 2.0, 7.0, 30.0] {
            let point = Vector3::new(0.3, -0.2, depth);
            let (left, right) = observe(&rig, &point);
            let (closed, closed_jacobian) = rig.triangulate_rectified(left, right).unwrap();
            let (midpoint, midpoint_jacobian) = rig.triangulate_midpoint(left, right).unwrap();
            let gap = (closed - midpoint).norm();
            assert!(gap < 1e-10 * depth * depth, "depth {depth}: gap {gap:e}");
            // Along the rows both estimators are the same function; across
            // them (skew rays) they are different estimators, so each
            // Jacobian is checked against its own finite differences.
            let x_columns = [0, 2];
            for column in x_columns {
                let difference = closed_jacobian.column(column) - midpoint_jacobian.column(column);
                assert!(difference.amax() < 1e-9 * depth * depth, "column {column}");
            }
            let step = 1e-7;
            for column in 0..4 {
                let mut plus = [left[0], left[1], right[0], right[1]];
                let mut minus = plus;
                plus[column] += step;
                minus[column] -= step;
                let split = |x: [f64; 4]| ([x[0], x[1]], [x[2], x[3]]);
                let (lp, rp) = split(plus);
                let (lm, rm) = split(minus);
                let closed_fd = (rig.triangulate_rectified(lp, rp).unwrap().0
                    - rig.triangulate_rectified(lm, rm).unwrap().0)
                    / (2.0 * step);
                let midpoint_fd = (rig.triangulate_midpoint(lp, rp).unwrap().0
                    - rig.triangulate_midpoint(lm, rm).unwrap().0)
                    / (2.0 * step);
                let tolerance = 1e-5 * depth * depth * depth;
                assert!((closed_fd - closed_jacobian.column(column)).amax() < tolerance);
                assert!(
                    (midpoint_fd - midpoint_jacobian.column(column)).amax() < tolerance,
                    "midpoint column {column}: {midpoint_fd} vs {}",
                    midpoint_jacobian.column(column)
                );
            }
            let disparity_px = rig.left.fx * (left[0] - right[0]);
            let triangulated = rig.triangulate(left, right, &params).unwrap();
            let expected = rig.left.fx * 0.11 / disparity_px;
            assert!((triangulated.point_in_left.z - expected).abs() < 1e-12 * depth);
        }
    }

    #[test]
    fn triangulation_rejects_far_parallel_and_behind_points() {
        let params = TriangulationParams::default();
        let rig = rectified_rig();
        let (left, right) = observe(&rig, &Vector3::new(0.0, 0.0, 50.0));
        assert!(
            rig.triangulate(left, right, &params).is_none(),
            "beyond 40 m"
        );
        assert!(
            rig.triangulate([0.1, 0.0], [0.1, 0.0], &params).is_none(),
            "zero disparity"
        );
        assert!(
            rig.triangulate([0.1, 0.0], [0.12, 0.0], &params).is_none(),
            "negative disparity"
        );
        // A rig that is not rectified (the right camera sits 2 cm behind),
        // so the midpoint path runs.
        let mut general = rectified_rig();
        general.right_from_left.translation.vector.z = 0.02;
        assert!(!general.is_rectified());
        assert!(
            general
                .triangulate([0.1, 0.05], [0.1, 0.05], &params)
                .is_none(),
            "parallel rays"
        );
        assert!(
            general
                .triangulate([0.1, 0.0], [0.2, 0.0], &params)
                .is_none(),
            "behind"
        );
        let (left, right) = observe(&general, &Vector3::new(0.1, 0.0, 3.0));
        assert!(general.triangulate(left, right, &params).is_some());
    }

    /// Sample covariance of `count` triangulations of `point` under Gaussian
    /// pixel noise of `sigma` px on all four pixel coordinates.
    fn monte_carlo_covariance(
        rig: &StereoRig,
        point: &Vector3<f64>,
        sigma: f64,
        count: usize,
        seed: u64,
    ) -> Matrix3<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let params = TriangulationParams {
            pixel_sigma_px: sigma,
            max_depth_m: 1e3,
        };
        let left_px = rig.left.project_point(point).unwrap();
        let in_right = rig.right_from_left * Point3::from(*point);
        let right_px = rig.right.project_point(&in_right.coords).unwrap();
        let mut samples = Vec::with_capacity(count);
        for _ in 0..count {
            let noisy_left = [
                left_px[0] + sigma * gaussian(&mut rng),
                left_px[1] + sigma * gaussian(&mut rng),
            ];
            let noisy_right = [
                right_px[0] + sigma * gaussian(&mut rng),
                right_px[1] + sigma * gaussian(&mut rng),
            ];
            let triangulated = rig
                .triangulate(
                    rig.left.undistort(noisy_left),
                    rig.right.undistort(noisy_right),
                    &params,
                )
                .unwrap();
            samples.push(triangulated.point_in_left);
        }
        assert_eq!(samples.len(), count);
        let mean = samples.iter().sum::<Vector3<f64>>() / count as f64;
        samples
            .iter()
            .map(|s| (s - mean) * (s - mean).transpose())
            .sum::<Matrix3<f64>>()
            / (count as f64 - 1.0)
    }

    #[test]
    fn propagated_covariance_matches_monte_carlo() {
        // Seeded; 40k samples give about 0.7% relative sampling error on a
        // variance. The tolerance (6% of the largest standard deviation
        // squared, entrywise) leaves room for the second-order terms a
        // first-order propagation omits at these disparities (>= 12 px).
        let sigma = 0.5;
        let count = 40_000;
        let cases = [
            (rectified_rig(), Vector3::new(0.3, -0.2, 2.0)),
            (rotated_rig(), Vector3::new(0.2, 0.1, 3.0)),
            (rotated_rig(), Vector3::new(-0.5, -0.3, 2.5)),
        ];
        for (index, (rig, point)) in cases.iter().enumerate() {
            let (left, right) = observe(rig, point);
            let params = TriangulationParams {
                pixel_sigma_px: sigma,
                max_depth_m: 40.0,
            };
            let predicted = rig.triangulate(left, right, &params).unwrap().covariance;
            let sampled = monte_carlo_covariance(rig, point, sigma, count, 100 + index as u64);
            let scale = predicted.diagonal().max();
            let difference = (predicted - sampled).amax() / scale;
            assert!(
                difference < 0.06,
                "case {index}: predicted {predicted} sampled {sampled} (rel {difference})"
            );
            for axis in 0..3 {
                let ratio = sampled[(axis, axis)] / predicted[(axis, axis)];
                assert!(
                    (ratio - 1.0).abs() < 0.08,
                    "case {index} axis {axis}: variance ratio {ratio}"
                );
            }
        }
    }
}
