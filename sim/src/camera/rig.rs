//! The stereo rig: two rectified pinhole cameras like the EuRoC VI-sensor's,
//! mounted looking forward on the vehicle.
//!
//! Camera frames follow OpenCV: x right, y down, z along the optical axis.
//! `cam1` (right) sits `baseline_m` along `cam0`'s x axis, with the same
//! orientation, so the pair is rectified: a point at depth `z` shows the
//! disparity `fx * baseline / z` along the image rows.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use muse_core::formats::camera_model::CameraModel;
use muse_core::formats::yaml::CameraCalibration;
use muse_core::lie::SE3;

/// Scenario parameters of the stereo camera (`[camera]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSpec {
    /// Whether the flight renders the cameras (`--no-camera` turns it off).
    pub enabled: bool,
    /// Image `[width, height]`, pixels.
    pub resolution: [u32; 2],
    /// `[fx, fy, cx, cy]`, pixels, with the centre of the top-left pixel at
    /// (0, 0). The default is EuRoC cam0 (458.654, 457.296, 367.215,
    /// 248.375 at 752 x 480) scaled to half resolution:
    /// `f / 2` and `(c + 0.5) / 2 - 0.5`.
    pub intrinsics: [f64; 4],
    /// Radial-tangential distortion `[k1, k2, p1, p2]` of both cameras;
    /// `None` (the default) for rectified, undistorted images. EuRoC cam0's
    /// is `[-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]`.
    pub distortion: Option<[f64; 4]>,
    /// Distance between the two optical centres along cam0's x axis, m.
    pub baseline_m: f64,
    /// Frame rate, Hz (20 as EuRoC, 15 as the ZED 2i); must divide the
    /// physics rate.
    pub rate_hz: f64,
    /// Position of cam0 (left) in the body frame (`body_from_cam0`
    /// translation), m.
    pub body_from_cam0_translation_m: [f64; 3],
    /// Rotation of `body_from_cam0` as roll, pitch, yaw (extrinsic x-y-z),
    /// degrees. The default `[-90, 0, -90]` points the optical axis along
    /// body x (forward), image x along body -y, image y along body -z.
    pub body_from_cam0_rotation_rpy_deg: [f64; 3],
    /// Nominal exposure time, ms; the image timestamp is the middle of the
    /// exposure.
    pub exposure_ms: f64,
    /// Electrons a pixel holds before it saturates.
    pub full_well_electrons: f64,
    /// Read noise, electrons RMS.
    pub read_noise_electrons: f64,
    /// Fraction of the full well reached by the renderer's typical radiance
    /// at the nominal exposure (sets the sensor's sensitivity).
    pub typical_fill: f64,
    /// Display gamma applied when quantising (1 = linear, as a machine
    /// vision camera).
    pub gamma: f64,
    /// Relative darkening at the image corners: `1 - vignetting * (r /
    /// r_corner)^2`.
    pub vignetting: f64,
    /// Whether to render motion blur: sub-frames across the exposure
    /// window. Off, each image is one render at the middle of the exposure.
    pub motion_blur: bool,
    /// Most sub-frames averaged for motion blur.
    pub max_blur_subframes: usize,
    /// Image-plane motion (px) per sub-frame when motion blur is rendered.
    pub blur_step_px: f64,
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            enabled: true,
            resolution: [376, 240],
            intrinsics: [229.327, 228.648, 183.3575, 123.9375],
            distortion: None,
            baseline_m: 0.11,
            rate_hz: 20.0,
            body_from_cam0_translation_m: [0.08, 0.055, 0.0],
            body_from_cam0_rotation_rpy_deg: [-90.0, 0.0, -90.0],
            exposure_ms: 4.0,
            full_well_electrons: 10_000.0,
            read_noise_electrons: 6.0,
            typical_fill: 0.35,
            gamma: 1.0,
            vignetting: 0.25,
            motion_blur: true,
            max_blur_subframes: 16,
            blur_step_px: 1.0,
        }
    }
}

/// Errors in camera parameters.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    /// A value is out of its range.
    #[error("camera.{field} = {value} is invalid: expected {expected}")]
    Invalid {
        /// The field's name under `[camera]`, e.g. `exposure_ms`.
        field: &'static str,
        /// The value given, as `{:?}` prints it.
        value: String,
        /// What the field must be.
        expected: &'static str,
    },
}

impl CameraSpec {
    /// Checks ranges; names the field at fault.
    pub fn validate(&self) -> Result<(), CameraError> {
        let invalid = |field, value: &dyn std::fmt::Debug, expected| CameraError::Invalid {
            field,
            value: format!("{value:?}"),
            expected,
        };
        if self.resolution.iter().any(|&v| v == 0 || v > 4096) {
            return Err(invalid(
                "resolution",
                &self.resolution,
                "two sizes in 1..=4096 px",
            ));
        }
        let [fx, fy, cx, cy] = self.intrinsics;
        if !(fx > 0.0 && fy > 0.0 && cx.is_finite() && cy.is_finite()) {
            return Err(invalid(
                "intrinsics",
                &self.intrinsics,
                "fx, fy > 0 and finite cx, cy (px)",
            ));
        }
        if let Some(d) = self.distortion
            && !d.iter().all(|v| v.is_finite() && v.abs() < 2.0)
        {
            return Err(invalid(
                "distortion",
                &d,
                "four finite radial-tangential coefficients",
            ));
        }
        let positive = [
            ("baseline_m", self.baseline_m),
            ("rate_hz", self.rate_hz),
            ("exposure_ms", self.exposure_ms),
            ("full_well_electrons", self.full_well_electrons),
            ("typical_fill", self.typical_fill),
            ("gamma", self.gamma),
            ("blur_step_px", self.blur_step_px),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(invalid(field, &value, "a finite number > 0"));
            }
        }
        if self.exposure_ms >= 1000.0 / self.rate_hz {
            return Err(invalid(
                "exposure_ms",
                &self.exposure_ms,
                "shorter than the frame period",
            ));
        }
        if !(self.read_noise_electrons.is_finite() && self.read_noise_electrons >= 0.0) {
            return Err(invalid(
                "read_noise_electrons",
                &self.read_noise_electrons,
                "a finite number >= 0",
            ));
        }
        if !(0.0..1.0).contains(&self.vignetting) {
            return Err(invalid(
                "vignetting",
                &self.vignetting,
                "a fraction in [0, 1)",
            ));
        }
        if self.max_blur_subframes == 0 || self.max_blur_subframes > 64 {
            return Err(invalid(
                "max_blur_subframes",
                &self.max_blur_subframes,
                "1..=64",
            ));
        }
        Ok(())
    }

    /// The model of either camera as built (the pair is rectified): what
    /// the images are rendered through. The simulated rig is built as its
    /// calibration says, so this is also the model the VIO reads back from
    /// [`Self::calibration`].
    pub fn camera_model(&self) -> CameraModel {
        CameraModel::from_calibration(&self.calibration())
    }

    /// `body_from_cam0`.
    pub fn body_from_cam0(&self) -> SE3 {
        let [roll, pitch, yaw] = self.body_from_cam0_rotation_rpy_deg.map(f64::to_radians);
        SE3::from_parts(
            Vector3::from(self.body_from_cam0_translation_m).into(),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        )
    }

    /// `cam0_from_cam1`: the right camera `baseline_m` along cam0's x.
    pub fn cam0_from_cam1(&self) -> SE3 {
        SE3::translation(self.baseline_m, 0.0, 0.0)
    }

    /// `body_from_cam1`.
    pub fn body_from_cam1(&self) -> SE3 {
        self.body_from_cam0() * self.cam0_from_cam1()
    }

    /// The calibration written to each camera's `sensor.yaml`.
    pub fn calibration(&self) -> CameraCalibration {
        CameraCalibration {
            resolution: self.resolution,
            intrinsics: self.intrinsics,
            distortion: self.distortion,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_cameras_look_forward_and_the_right_eye_is_to_the_right() {
        let spec = CameraSpec::default();
        spec.validate().unwrap();
        let axis = spec.body_from_cam0().rotation * Vector3::z();
        assert!((axis - Vector3::x()).norm() < 1e-12, "optical axis {axis}");
        let down = spec.body_from_cam0().rotation * Vector3::y();
        assert!((down + Vector3::z()).norm() < 1e-12, "image down {down}");
        let offset =
            spec.body_from_cam1().translation.vector - spec.body_from_cam0().translation.vector;
        assert!(
            (offset - Vector3::new(0.0, -0.11, 0.0)).norm() < 1e-12,
            "{offset}"
        );
    }

    #[test]
    fn default_intrinsics_are_half_of_euroc_cam0() {
        let [fx, fy, cx, cy] = CameraSpec::default().intrinsics;
        assert_eq!([fx * 2.0, fy * 2.0], [458.654, 457.296]);
        assert!(((cx + 0.5) * 2.0 - 0.5 - 367.215).abs() < 1e-9);
        assert!(((cy + 0.5) * 2.0 - 0.5 - 248.375).abs() < 1e-9);
    }

    #[test]
    fn invalid_parameters_name_the_field() {
        let spec = CameraSpec {
            exposure_ms: 60.0,
            ..CameraSpec::default()
        };
        let message = spec.validate().unwrap_err().to_string();
        assert!(message.contains("camera.exposure_ms"), "{message}");
        let spec = CameraSpec {
            resolution: [0, 240],
            ..CameraSpec::default()
        };
        assert!(
            spec.validate()
                .unwrap_err()
                .to_string()
                .contains("camera.resolution")
        );
    }
}
