//! Radial-tangential lens distortion (the OpenCV / Kalibr `radtan` model of
//! [`CameraModel`]) applied to rendered pinhole images.
//!
//! The distorted image is made by rendering an undistorted pinhole image on
//! a canvas large enough to hold every undistorted ray the distorted image
//! sees, then sampling it bilinearly through a precomputed map. The rays are
//! the camera model's own undistortion of each pixel, so the image lands
//! where the model (and so the written calibration) projects.

use muse_core::formats::camera_model::CameraModel;

use crate::render::{PinholeCamera, RadianceImage};

/// Where each pixel of a distorted image samples the undistorted render.
#[derive(Debug, Clone)]
pub struct DistortionMap {
    /// The undistorted camera to render: same focal lengths, a canvas that
    /// covers every ray of the distorted image.
    pub render_camera: PinholeCamera,
    /// `[width, height]` of the distorted image, pixels.
    output_size: [u32; 2],
    /// Source pixel (u, v) in the render for each output pixel, row-major.
    sources: Vec<[f32; 2]>,
}

impl DistortionMap {
    /// The map for `camera`, the distorted camera (its intrinsics, size and
    /// radial-tangential coefficients).
    pub fn new(camera: &CameraModel) -> Self {
        let (w, h) = (camera.width, camera.height);
        let normalised: Vec<[f64; 2]> = (0..h)
            .flat_map(|v| (0..w).map(move |u| [f64::from(u), f64::from(v)]))
            .map(|pixel| camera.undistort(pixel))
            .collect();
        let (mut x_min, mut x_max, mut y_min, mut y_max) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &[x, y] in &normalised {
            x_min = x_min.min(x);
            x_max = x_max.max(x);
            y_min = y_min.min(y);
            y_max = y_max.max(y);
        }
        let margin = 2.0;
        let cx = -x_min * camera.fx + margin;
        let cy = -y_min * camera.fy + margin;
        let render_camera = PinholeCamera {
            width: ((x_max - x_min) * camera.fx + 2.0 * margin).ceil() as u32 + 1,
            height: ((y_max - y_min) * camera.fy + 2.0 * margin).ceil() as u32 + 1,
            fx: camera.fx,
            fy: camera.fy,
            cx,
            cy,
        };
        let sources = normalised
            .iter()
            .map(|&[x, y]| [(camera.fx * x + cx) as f32, (camera.fy * y + cy) as f32])
            .collect();
        Self {
            render_camera,
            output_size: [w, h],
            sources,
        }
    }

    /// The distorted image from a render made with [`Self::render_camera`].
    pub fn apply(&self, render: &RadianceImage) -> RadianceImage {
        let (w, h) = (render.width as usize, render.height as usize);
        let at = |u: usize, v: usize| render.pixels[v.min(h - 1) * w + u.min(w - 1)];
        let pixels = self
            .sources
            .iter()
            .map(|&[su, sv]| {
                let (u0, v0) = (su.floor().max(0.0), sv.floor().max(0.0));
                let (fu, fv) = (su - u0, sv - v0);
                let (u0, v0) = (u0 as usize, v0 as usize);
                let top = at(u0, v0) * (1.0 - fu) + at(u0 + 1, v0) * fu;
                let bottom = at(u0, v0 + 1) * (1.0 - fu) + at(u0 + 1, v0 + 1) * fu;
                top * (1.0 - fv) + bottom * fv
            })
            .collect();
        let [width, height] = self.output_size;
        RadianceImage {
            width,
            height,
            pixels,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::rig::CameraSpec;

    /// The default camera (EuRoC cam0 at half resolution) with EuRoC cam0's
    /// distortion, as a scenario builds it.
    fn distorted_camera() -> CameraModel {
        CameraSpec {
            distortion: Some([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]),
            ..CameraSpec::default()
        }
        .camera_model()
    }

    #[test]
    fn a_ray_lands_where_the_distortion_model_puts_it() {
        let camera = distorted_camera();
        let map = DistortionMap::new(&camera);
        let r = &map.render_camera;
        assert!(
            r.width > camera.width && r.height > camera.height,
            "barrel distortion sees a wider field"
        );
        // Renders whose value is their own u (or v) coordinate: the distorted
        // image then holds, at each pixel, where its ray hits the render.
        let coordinate = |of_v: bool| RadianceImage {
            width: r.width,
            height: r.height,
            pixels: (0..r.height)
                .flat_map(|v| (0..r.width).map(move |u| if of_v { v as f32 } else { u as f32 }))
                .collect(),
        };
        let (along_u, along_v) = (map.apply(&coordinate(false)), map.apply(&coordinate(true)));
        assert_eq!(
            [along_u.width, along_u.height],
            [camera.width, camera.height]
        );
        for (u, v) in [(30usize, 200usize), (350, 10), (188, 124)] {
            let [x, y] = camera.undistort([u as f64, v as f64]);
            let index = v * camera.width as usize + u;
            let (got_u, got_v) = (along_u.pixels[index] as f64, along_v.pixels[index] as f64);
            assert!(
                (got_u - (camera.fx * x + r.cx)).abs() < 1e-2,
                "u at ({u}, {v}): {got_u}"
            );
            assert!(
                (got_v - (camera.fy * y + r.cy)).abs() < 1e-2,
                "v at ({u}, {v}): {got_v}"
            );
        }
    }
}
