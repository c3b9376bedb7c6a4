//! The one pinhole camera with radial-tangential distortion of the harness:
//! projection, its Jacobian, and undistortion, for the camera an EuRoC
//! `sensor.yaml` describes ([`CameraCalibration`]).
//!
//! The simulator renders its images through this model with the rig's
//! cameras as built, and the VIO (`muse-vio`) reads it from the calibration
//! written beside them: one projection, two sets of parameters. Where the
//! two sets differ (a realistic rig's residual calibration errors), the
//! difference is the rig's error, not a second implementation's.
//!
//! # Conventions
//!
//! - Camera frame: x right, y down, z forward (along the optical axis),
//!   metres.
//! - Pixel coordinates `[u, v]`: `u` to the right, `v` down, and `(0, 0)` is
//!   the centre of the top-left pixel (so the image spans `[-0.5,
//!   width - 0.5]` in `u`).
//! - Normalised coordinates `[x, y]` are undistorted image-plane
//!   coordinates: the point `p_cam` projects to `[p.x / p.z, p.y / p.z]`.
//!   They are unitless.
//! - Distortion is Kalibr's and OpenCV's radial-tangential model
//!   `[k1, k2, p1, p2]`, applied to normalised coordinates before the
//!   intrinsics (see [`CameraModel::distort`]).

use nalgebra::{Matrix2, Vector2, Vector3};

use super::yaml::CameraCalibration;

/// Newton iterations of [`CameraModel::undistort`] stop once the distorted
/// residual is this small (normalised units, max norm).
const UNDISTORT_TOLERANCE: f64 = 1e-15;
/// Newton iterations of [`CameraModel::undistort`] never exceed this; the
/// EuRoC cam0 model converges in at most 6 over its whole image.
const UNDISTORT_MAX_ITERATIONS: usize = 30;

/// A pinhole camera with optional radial-tangential distortion.
///
/// Maps normalised coordinates to pixels as `u = fx * x_d + cx`,
/// `v = fy * y_d + cy`, where `[x_d, y_d]` is the distorted normalised point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal focal length, pixels.
    pub fx: f64,
    /// Vertical focal length, pixels.
    pub fy: f64,
    /// Principal point, column, pixels.
    pub cx: f64,
    /// Principal point, row, pixels.
    pub cy: f64,
    /// Radial-tangential coefficients `[k1, k2, p1, p2]` (unitless), or
    /// `None` for an undistorted (rectified) camera.
    pub distortion: Option<[f64; 4]>,
}

impl CameraModel {
    /// The camera an EuRoC `sensor.yaml` describes (`resolution`,
    /// `intrinsics: [fu, fv, cu, cv]`, radial-tangential distortion).
    pub fn from_calibration(calibration: &CameraCalibration) -> Self {
        let [fx, fy, cx, cy] = calibration.intrinsics;
        Self {
            width: calibration.resolution[0],
            height: calibration.resolution[1],
            fx,
            fy,
            cx,
            cy,
            distortion: calibration.distortion,
        }
    }

    /// Whether the camera has non-zero distortion coefficients.
    pub fn is_distorted(&self) -> bool {
        self.distortion
            .is_some_and(|coefficients| coefficients.iter().any(|&c| c != 0.0))
    }

    /// Applies the radial-tangential distortion to a normalised point:
    /// with `r^2 = x^2 + y^2`,
    /// `x_d = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2)`,
    /// `y_d = y (1 + k1 r^2 + k2 r^4) + p1 (r^2 + 2 y^2) + 2 p2 x y`.
    /// Identity without distortion. Unitless in, unitless out.
    pub fn distort(&self, normalised: [f64; 2]) -> [f64; 2] {
        self.distort_with_jacobian(normalised).0
    }

    /// [`Self::distort`] and its 2x2 Jacobian `d[x_d, y_d] / d[x, y]`.
    fn distort_with_jacobian(&self, normalised: [f64; 2]) -> ([f64; 2], Matrix2<f64>) {
        let [x, y] = normalised;
        let Some([k1, k2, p1, p2]) = self.distortion else {
            return (normalised, Matrix2::identity());
        };
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
        let distorted = [
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        ];
        // d(radial)/dx = 2 x s and d(radial)/dy = 2 y s.
        let s = k1 + 2.0 * k2 * r2;
        let cross = 2.0 * x * y * s + 2.0 * p1 * x + 2.0 * p2 * y;
        let jacobian = Matrix2::new(
            radial + 2.0 * x * x * s + 2.0 * p1 * y + 6.0 * p2 * x,
            cross,
            cross,
            radial + 2.0 * y * y * s + 6.0 * p1 * y + 2.0 * p2 * x,
        );
        (distorted, jacobian)
    }

    /// Projects a normalised point to pixels, distortion included.
    pub fn project(&self, normalised: [f64; 2]) -> [f64; 2] {
        let [xd, yd] = self.distort(normalised);
        [self.fx * xd + self.cx, self.fy * yd + self.cy]
    }

    /// The 2x2 Jacobian of [`Self::project`], `d[u, v] / d[x, y]`, in pixels
    /// per normalised unit.
    pub fn project_jacobian(&self, normalised: [f64; 2]) -> Matrix2<f64> {
        let (_, distortion) = self.distort_with_jacobian(normalised);
        Matrix2::new(self.fx, 0.0, 0.0, self.fy) * distortion
    }

    /// Projects a point in the camera frame (metres) to pixels; `None` when
    /// it is not in front of the camera (`z <= 0`) or not finite. The pixel
    /// may lie outside the image (see [`Self::contains`]).
    pub fn project_point(&self, point_in_camera: &Vector3<f64>) -> Option<[f64; 2]> {
        let z = point_in_camera.z;
        if z <= 0.0 || !point_in_camera.iter().all(|c| c.is_finite()) {
            return None;
        }
        Some(self.project([point_in_camera.x / z, point_in_camera.y / z]))
    }

    /// Inverts [`Self::project`]: the normalised point whose projection is
    /// `pixel`. Newton's method on the distortion (quadratic convergence;
    /// the residual reaches 1e-15 in normalised units over the whole image
    /// of a EuRoC camera). Where the distortion polynomial has no inverse
    /// (far outside the image of a strongly distorted camera) it returns the
    /// iterate with the smallest residual.
    pub fn undistort(&self, pixel: [f64; 2]) -> [f64; 2] {
        let target = [
            (pixel[0] - self.cx) / self.fx,
            (pixel[1] - self.cy) / self.fy,
        ];
        if !self.is_distorted() {
            return target;
        }
        let mut estimate = Vector2::from(target);
        let mut best = (f64::INFINITY, target);
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let (distorted, jacobian) = self.distort_with_jacobian(estimate.into());
            let residual = Vector2::new(distorted[0] - target[0], distorted[1] - target[1]);
            let size = residual.amax();
            if size.is_nan() || size >= best.0 {
                break;
            }
            best = (size, estimate.into());
            if size <= UNDISTORT_TOLERANCE {
                break;
            }
            let Some(inverse) = jacobian.try_inverse() else {
                break;
            };
            estimate -= inverse * residual;
        }
        best.1
    }

    /// Whether `pixel` lies at least `margin_px` pixels inside the image,
    /// measured from the centres of the border pixels: `margin_px <= u <=
    /// width - 1 - margin_px`, likewise for `v`.
    pub fn contains(&self, pixel: [f64; 2], margin_px: f64) -> bool {
        let max_u = f64::from(self.width) - 1.0 - margin_px;
        let max_v = f64::from(self.height) - 1.0 - margin_px;
        pixel[0] >= margin_px && pixel[0] <= max_u && pixel[1] >= margin_px && pixel[1] <= max_v
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// EuRoC MH_01 `cam0/sensor.yaml`, full resolution.
    fn euroc_cam0() -> CameraModel {
        CameraModel::from_calibration(&CameraCalibration {
            resolution: [752, 480],
            intrinsics: [458.654, 457.296, 367.215, 248.375],
            distortion: Some([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]),
        })
    }

    /// Pixels on a 5 px grid over the whole image, corners included.
    fn image_grid(camera: &CameraModel) -> Vec<[f64; 2]> {
        let (w, h) = (
            f64::from(camera.width) - 1.0,
            f64::from(camera.height) - 1.0,
        );
        let steps_u = (w / 5.0).ceil() as usize;
        let steps_v = (h / 5.0).ceil() as usize;
        (0..=steps_v)
            .flat_map(|i| (0..=steps_u).map(move |j| (i, j)))
            .map(|(i, j)| [(j as f64 * 5.0).min(w), (i as f64 * 5.0).min(h)])
            .collect()
    }

    #[test]
    fn a_calibration_gives_its_size_intrinsics_and_distortion() {
        let camera = euroc_cam0();
        assert_eq!([camera.width, camera.height], [752, 480]);
        assert_eq!(
            [camera.fx, camera.fy, camera.cx, camera.cy],
            [458.654, 457.296, 367.215, 248.375]
        );
        assert!(camera.is_distorted());
        let zeros = CameraModel {
            distortion: Some([0.0; 4]),
            ..camera
        };
        assert!(!zeros.is_distorted());
        assert_eq!(zeros.distort([0.3, -0.2]), [0.3, -0.2]);
        assert_eq!(
            zeros.undistort([10.0, 20.0]),
            [
                (10.0 - camera.cx) / camera.fx,
                (20.0 - camera.cy) / camera.fy
            ]
        );
    }

    #[test]
    fn undistortion_inverts_projection_to_1e_12_over_the_euroc_image() {
        let camera = euroc_cam0();
        let pixels = image_grid(&camera);
        assert!(pixels.len() > 10_000);
        let mut worst_residual: f64 = 0.0;
        for pixel in &pixels {
            let normalised = camera.undistort(*pixel);
            let target = [
                (pixel[0] - camera.cx) / camera.fx,
                (pixel[1] - camera.cy) / camera.fy,
            ];
            let distorted = camera.distort(normalised);
            worst_residual = worst_residual
                .max((distorted[0] - target[0]).abs())
                .max((distorted[1] - target[1]).abs());
            let back = camera.project(normalised);
            assert!(
                (back[0] - pixel[0]).abs() < 1e-9 && (back[1] - pixel[1]).abs() < 1e-9,
                "pixel {pixel:?} -> {normalised:?} -> {back:?}"
            );
        }
        assert!(worst_residual < 1e-12, "worst residual {worst_residual:e}");
    }

    #[test]
    fn projection_inverts_undistortion_for_points_in_view() {
        let camera = euroc_cam0();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut checked = 0;
        for _ in 0..5000 {
            let normalised = [rng.random_range(-0.9..0.9), rng.random_range(-0.6..0.6)];
            let pixel = camera.project(normalised);
            if !camera.contains(pixel, 0.0) {
                continue;
            }
            let back = camera.undistort(pixel);
            assert!(
                (back[0] - normalised[0]).abs() < 1e-12 && (back[1] - normalised[1]).abs() < 1e-12,
                "{normalised:?} -> {pixel:?} -> {back:?}"
            );
            checked += 1;
        }
        assert!(checked > 3000, "only {checked} points landed in the image");
    }

    #[test]
    fn projection_jacobian_matches_finite_differences() {
        let camera = euroc_cam0();
        let step = 1e-7;
        for normalised in [[0.0, 0.0], [0.5, -0.3], [-0.8, 0.55], [0.1, 0.4]] {
            let analytic = camera.project_jacobian(normalised);
            for axis in 0..2 {
                let mut plus = normalised;
                let mut minus = normalised;
                plus[axis] += step;
                minus[axis] -= step;
                let (p, m) = (camera.project(plus), camera.project(minus));
                for row in 0..2 {
                    let numeric = (p[row] - m[row]) / (2.0 * step);
                    assert!(
                        (numeric - analytic[(row, axis)]).abs() < 1e-4,
                        "d{row}/d{axis} at {normalised:?}: {numeric} vs {}",
                        analytic[(row, axis)]
                    );
                }
            }
        }
    }

    #[test]
    fn project_point_rejects_points_behind_the_camera() {
        let camera = CameraModel {
            distortion: None,
            ..euroc_cam0()
        };
        assert_eq!(
            camera.project_point(&Vector3::new(0.0, 0.0, 2.0)),
            Some([camera.cx, camera.cy])
        );
        assert!(camera.project_point(&Vector3::new(0.1, 0.0, 0.0)).is_none());
        assert!(
            camera
                .project_point(&Vector3::new(0.1, 0.0, -1.0))
                .is_none()
        );
        assert!(
            camera
                .project_point(&Vector3::new(f64::NAN, 0.0, 1.0))
                .is_none()
        );
    }
}
