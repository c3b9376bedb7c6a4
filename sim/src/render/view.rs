//! The camera and what one rendered image sees: a pinhole model, the poses
//! across its exposure, and the moving boxes drawn with the scene.

use muse_core::formats::camera_model::CameraModel;
use muse_core::lie::SE3;
use nalgebra::{Matrix4, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Nearest depth the renderer draws, m (camera-frame z).
pub const NEAR_M: f64 = 0.05;
/// Farthest depth the renderer draws, m (camera-frame z); the largest hall
/// the project uses is 22 x 20 m.
pub const FAR_M: f64 = 100.0;

/// The undistorted pinhole camera the rasteriser draws, OpenCV convention:
/// camera frame x right, y down, z forward (optical axis); pixel `(u, v) =
/// (fx x/z + cx, fy y/z + cy)`, the CENTRE of the top-left pixel is
/// `(0, 0)`. Focal lengths and principal point in pixels.
///
/// It is the renderer's input, not a second camera model: its projection is
/// [`CameraModel`]'s without distortion ([`Self::model`]), and a distorted
/// camera is rendered through a wider one of these and resampled
/// (`camera::distortion`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinholeCamera {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal focal length, pixels.
    pub fx: f64,
    /// Vertical focal length, pixels.
    pub fy: f64,
    /// Principal point, column, pixels (0 = centre of the first column).
    pub cx: f64,
    /// Principal point, row, pixels (0 = centre of the first row).
    pub cy: f64,
}

impl PinholeCamera {
    /// The size and intrinsics of `camera`, its distortion (if any) left
    /// out.
    pub fn of(camera: &CameraModel) -> Self {
        Self {
            width: camera.width,
            height: camera.height,
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
        }
    }

    /// This camera as the harness's camera model, without distortion.
    pub fn model(&self) -> CameraModel {
        CameraModel {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            distortion: None,
        }
    }

    /// Pixel `(u, v)` of a point in the camera frame (m), or `None` behind
    /// the camera (z <= 0) or not finite: [`CameraModel::project_point`].
    pub fn project(&self, point_in_camera: &Vector3<f64>) -> Option<[f64; 2]> {
        self.model().project_point(point_in_camera)
    }

    /// Why this camera cannot be rendered, if it cannot.
    pub(crate) fn invalid_reason(&self) -> Option<String> {
        if self.width == 0 || self.height == 0 {
            return Some(format!(
                "image size {} x {} is empty",
                self.width, self.height
            ));
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.fx) || !positive(self.fy) {
            return Some(format!(
                "focal lengths fx = {}, fy = {} must be finite and > 0",
                self.fx, self.fy
            ));
        }
        if !self.cx.is_finite() || !self.cy.is_finite() {
            return Some(format!(
                "principal point ({}, {}) must be finite",
                self.cx, self.cy
            ));
        }
        None
    }

    /// WebGPU clip coordinates from camera-frame points, reversed depth:
    /// depth 1 at [`NEAR_M`], 0 at [`FAR_M`]. NDC x = 2 (u + 0.5) / width - 1
    /// and NDC y = 1 - 2 (v + 0.5) / height, since WebGPU puts the top-left
    /// pixel's centre at framebuffer (0.5, 0.5) where OpenCV puts it at 0.
    pub(crate) fn clip_from_camera(&self) -> Matrix4<f64> {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let depth_scale = -NEAR_M / (FAR_M - NEAR_M);
        let depth_offset = NEAR_M * FAR_M / (FAR_M - NEAR_M);
        #[rustfmt::skip]
        let m = Matrix4::new(
            2.0 * self.fx / w, 0.0, 2.0 * (self.cx + 0.5) / w - 1.0, 0.0,
            0.0, -2.0 * self.fy / h, 1.0 - 2.0 * (self.cy + 0.5) / h, 0.0,
            0.0, 0.0, depth_scale, depth_offset,
            0.0, 0.0, 1.0, 0.0,
        );
        m
    }
}

/// One image to render: the camera, and the poses `world_from_camera`
/// across its exposure; the image is the AVERAGE of the renders at these
/// poses (motion blur by sub-frames). One pose = no blur.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// The camera's intrinsics and image size.
    pub camera: PinholeCamera,
    /// Camera poses (camera frame as in [`PinholeCamera`]) spread over the
    /// exposure, equally weighted; at least one.
    pub world_from_camera: &'a [SE3],
}

/// A moving box drawn with the scene (a walking person occluding the
/// view): pose of its centre and half extents, m. Its faces carry a
/// clothing-like texture stretched over each face (box z is "up": the
/// lower 45 % of each side looks like trousers, the rest like a shirt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicBox {
    /// Pose of the box centre: box frame to world frame.
    pub world_from_box: SE3,
    /// Half extents along the box's x, y, z axes, m.
    pub half_extents_m: [f64; 3],
}

impl DynamicBox {
    /// The eight corners in the world frame, m, corner `i` at
    /// `(±hx, ±hy, ±hz)` with bit 0 of `i` choosing the sign of x (set:
    /// +), bit 1 of y and bit 2 of z.
    pub fn corners_in_world(&self) -> [Point3<f64>; 8] {
        let h = self.half_extents_m;
        std::array::from_fn(|i| {
            let sign = |bit: usize| if i & (1 << bit) != 0 { 1.0 } else { -1.0 };
            self.world_from_box * Point3::new(sign(0) * h[0], sign(1) * h[1], sign(2) * h[2])
        })
    }
}

/// Linear radiance image, row-major f32, `width * height`, the first row at
/// the top (pixel `(u, v)` at index `v * width + u`); units as in
/// [`crate::render::LightingSpec`].
#[derive(Debug, Clone, PartialEq)]
pub struct RadianceImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Radiance per pixel, row-major.
    pub pixels: Vec<f32>,
}

impl RadianceImage {
    /// Radiance at column `u`, row `v`; panics outside the image.
    pub fn at(&self, u: u32, v: u32) -> f32 {
        self.pixels[(v * self.width + u) as usize]
    }
}

/// The pose of a camera at `eye` (world, m) whose optical axis points
/// along `forward` (world, any length), image rows along the world's down
/// direction as far as the axis allows: `world_from_camera` in the frame of
/// [`PinholeCamera`]. `forward` must not be vertical.
pub(crate) fn world_from_camera_looking(eye: Point3<f64>, forward: Vector3<f64>) -> SE3 {
    let z = forward.normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    let rotation =
        nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    SE3::from_parts(
        nalgebra::Translation3::from(eye.coords),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rotation),
    )
}
