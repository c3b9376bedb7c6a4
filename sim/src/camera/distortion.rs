//! Radial-tangential lens distortion (the OpenCV / Kalibr `radtan` model)
//! applied to rendered pinhole images.
//!
//! A normalised point `(x, y)` maps to
//! `x_d = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2)`,
//! `y_d = y (1 + k1 r^2 + k2 r^4) + p1 (r^2 + 2 y^2) + 2 p2 x y`.
//! The distorted image is made by rendering an undistorted pinhole image on
//! a canvas large enough to hold every undistorted ray the distorted image
//! sees, then sampling it bilinearly through a precomputed map.

use crate::render::{PinholeCamera, RadianceImage};

/// Applies `[k1, k2, p1, p2]` to normalised image coordinates.
pub fn distort(coefficients: &[f64; 4], x: f64, y: f64) -> (f64, f64) {
    let [k1, k2, p1, p2] = *coefficients;
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
    (
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// Inverts [`distort`] by Gauss-Newton on the 2 x 2 Jacobian (a few
/// iterations converge to 1e-12 over the field of view of real lenses).
pub fn undistort(coefficients: &[f64; 4], x_d: f64, y_d: f64) -> (f64, f64) {
    let (mut x, mut y) = (x_d, y_d);
    for _ in 0..20 {
        let (fx, fy) = distort(coefficients, x, y);
        let (ex, ey) = (fx - x_d, fy - y_d);
        if ex.abs().max(ey.abs()) < 1e-14 {
            break;
        }
        let h = 1e-7;
        let (ax, ay) = distort(coefficients, x + h, y);
        let (bx, by) = distort(coefficients, x, y + h);
        let (j00, j10, j01, j11) = ((ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h);
        let det = j00 * j11 - j01 * j10;
        if det.abs() < 1e-12 {
            break;
        }
        x -= (j11 * ex - j01 * ey) / det;
        y -= (-j10 * ex + j00 * ey) / det;
    }
    (x, y)
}

/// Where each pixel of a distorted image samples the undistorted render.
#[derive(Debug, Clone)]
pub struct DistortionMap {
    /// The undistorted camera to render: same focal lengths, a canvas that
    /// covers every ray of the distorted image.
    pub render_camera: PinholeCamera,
    output: PinholeCamera,
    /// Source pixel (u, v) in the render for each output pixel, row-major.
    sources: Vec<[f32; 2]>,
}

impl DistortionMap {
    /// The map for `camera` (the distorted camera's intrinsics and size)
    /// with radial-tangential `coefficients`.
    pub fn new(camera: &PinholeCamera, coefficients: [f64; 4]) -> Self {
        let (w, h) = (camera.width, camera.height);
        let normalised: Vec<(f64, f64)> = (0..h)
            .flat_map(|v| (0..w).map(move |u| (u, v)))
            .map(|(u, v)| {
                undistort(
                    &coefficients,
                    (u as f64 - camera.cx) / camera.fx,
                    (v as f64 - camera.cy) / camera.fy,
                )
            })
            .collect();
        let (mut x_min, mut x_max, mut y_min, mut y_max) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in &normalised {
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
            .map(|&(x, y)| [(camera.fx * x + cx) as f32, (camera.fy * y + cy) as f32])
            .collect();
        Self {
            render_camera,
            output: *camera,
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
        RadianceImage {
            width: self.output.width,
            height: self.output.height,
            pixels,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EUROC_CAM0: [f64; 4] = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05];

    #[test]
    fn undistort_inverts_distort_over_the_field_of_view() {
        let mut worst = 0.0f64;
        let mut count = 0;
        for i in -10..=10 {
            for j in -10..=10 {
                let (x, y) = (i as f64 * 0.08, j as f64 * 0.05);
                let (xd, yd) = distort(&EUROC_CAM0, x, y);
                let (ux, uy) = undistort(&EUROC_CAM0, xd, yd);
                worst = worst.max((ux - x).abs().max((uy - y).abs()));
                count += 1;
            }
        }
        assert!(count > 400);
        assert!(worst < 1e-10, "{worst}");
    }

    #[test]
    fn a_ray_lands_where_the_distortion_model_puts_it() {
        let camera = PinholeCamera {
            width: 376,
            height: 240,
            fx: 229.327,
            fy: 228.648,
            cx: 183.3575,
            cy: 123.9375,
        };
        let map = DistortionMap::new(&camera, EUROC_CAM0);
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
        for (u, v) in [(30usize, 200usize), (350, 10), (188, 124)] {
            let (x, y) = undistort(
                &EUROC_CAM0,
                (u as f64 - camera.cx) / camera.fx,
                (v as f64 - camera.cy) / camera.fy,
            );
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
