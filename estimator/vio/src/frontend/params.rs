//! The front end's settings, as a `[frontend]` table of a scenario file.

use serde::{Deserialize, Serialize};

use super::FrontendError;
use crate::camera_model::TriangulationParams;

/// How each left feature finds its match in the right image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StereoMatcher {
    /// Pyramidal Lucas-Kanade from left to right, started on the epipolar
    /// line at the feature's previous depth (or a mid disparity for a new
    /// feature). Works on any rig.
    Lk,
    /// Zero-mean normalised cross-correlation along the same row over the
    /// whole disparity range, refined to sub-pixel by a parabola through
    /// the peak. Rectified rigs only; other rigs fall back to [`Self::Lk`].
    RowNcc,
}

/// Settings of the [`super::Frontend`]. In a scenario file this is a
/// `[frontend]` table whose keys are the field names; a missing key takes
/// its default and an unknown key is an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrontendParams {
    /// Detection grid columns: new corners are spread over `grid_cols x
    /// grid_rows` cells of the left image.
    pub grid_cols: u32,
    /// Detection grid rows.
    pub grid_rows: u32,
    /// Most features kept at once. Each grid cell is topped up to its share
    /// `ceil(max_features / (grid_cols * grid_rows))`.
    pub max_features: usize,
    /// FAST-9 intensity threshold on a 0..1 scale (20/255 means 20 grey
    /// levels of an 8-bit image).
    pub fast_threshold: f32,
    /// No new corner closer than this to another feature, pixels.
    pub min_distance_px: f64,
    /// Features closer than this to the image edge (from the centres of the
    /// border pixels) are dropped and not detected, pixels. Half of
    /// Lucas-Kanade's 21 px window keeps its patch inside the image.
    pub border_px: f64,
    /// Coarsest Lucas-Kanade pyramid level (0 = full resolution only; each
    /// level halves the image). Temporal tracking and stereo LK share it.
    pub lk_max_level: usize,
    /// Most Gauss-Newton iterations per pyramid level.
    pub lk_max_iterations: usize,
    /// Iterations stop once the update is shorter than this, pixels of the
    /// current level.
    pub lk_epsilon_px: f32,
    /// A patch is not tracked when the smaller eigenvalue of its gradient
    /// structure tensor, per pixel, is below this (intensities on a 0..1
    /// scale, gradients per pixel).
    pub lk_min_eigenvalue: f32,
    /// A track survives only if tracking it back to the previous frame lands
    /// within this of where it started, pixels.
    pub forward_backward_threshold_px: f64,
    /// How features are matched into the right image.
    pub stereo_matcher: StereoMatcher,
    /// Half side of the [`StereoMatcher::RowNcc`] patch, pixels (4 gives a
    /// 9 x 9 patch).
    pub ncc_half_window_px: usize,
    /// Weakest accepted [`StereoMatcher::RowNcc`] correlation peak, in
    /// `[-1, 1]`.
    pub ncc_min_score: f32,
    /// Largest accepted distance of the right match from the epipolar line,
    /// pixels (rectified rig: `|v_left - v_right|`).
    pub epipolar_tolerance_px: f64,
    /// Largest accepted disparity `u_left - u_right` on a rectified rig,
    /// pixels; the search range of [`StereoMatcher::RowNcc`]. With the
    /// simulator's rig (fx = 229 px, b = 0.11 m), 64 px is a depth of 0.39 m.
    pub max_disparity_px: f64,
    /// Pixel noise standard deviation on each coordinate of both
    /// observations, pixels; sets the triangulated points' covariance.
    pub pixel_sigma_px: f64,
    /// Triangulated points deeper than this are rejected, metres.
    pub max_depth_m: f64,
}

impl Default for FrontendParams {
    fn default() -> Self {
        Self {
            grid_cols: 8,
            grid_rows: 6,
            max_features: 150,
            fast_threshold: 20.0 / 255.0,
            min_distance_px: 10.0,
            border_px: 10.0,
            lk_max_level: 2,
            lk_max_iterations: 6,
            lk_epsilon_px: 0.02,
            lk_min_eigenvalue: 1e-4,
            forward_backward_threshold_px: 1.0,
            stereo_matcher: StereoMatcher::RowNcc,
            ncc_half_window_px: 4,
            ncc_min_score: 0.8,
            epipolar_tolerance_px: 1.0,
            max_disparity_px: 64.0,
            pixel_sigma_px: 0.3,
            max_depth_m: 40.0,
        }
    }
}

impl FrontendParams {
    /// The triangulation settings these parameters imply.
    pub fn triangulation(&self) -> TriangulationParams {
        TriangulationParams {
            pixel_sigma_px: self.pixel_sigma_px,
            max_depth_m: self.max_depth_m,
        }
    }

    /// Checks every field's range; the error names the first bad field.
    pub fn validate(&self) -> Result<(), FrontendError> {
        let invalid = |field: &'static str, reason: &str| {
            Err(FrontendError::InvalidParameter {
                field,
                reason: reason.to_owned(),
            })
        };
        let positive = |value: f64| value.is_finite() && value > 0.0;
        let non_negative = |value: f64| value.is_finite() && value >= 0.0;
        if self.grid_cols == 0 || self.grid_rows == 0 {
            return invalid("grid_cols/grid_rows", "need at least one cell");
        }
        if self.max_features == 0 {
            return invalid("max_features", "must be at least 1");
        }
        if !(self.fast_threshold > 0.0 && self.fast_threshold < 1.0) {
            return invalid("fast_threshold", "must lie in (0, 1)");
        }
        if !non_negative(self.min_distance_px) {
            return invalid("min_distance_px", "must be finite and >= 0");
        }
        if !non_negative(self.border_px) {
            return invalid("border_px", "must be finite and >= 0");
        }
        if self.lk_max_level > MAX_LK_LEVEL {
            return invalid("lk_max_level", "must be at most 6");
        }
        if self.lk_max_iterations == 0 {
            return invalid("lk_max_iterations", "must be at least 1");
        }
        if !(self.lk_epsilon_px.is_finite() && self.lk_epsilon_px > 0.0) {
            return invalid("lk_epsilon_px", "must be finite and > 0");
        }
        if !(self.lk_min_eigenvalue.is_finite() && self.lk_min_eigenvalue >= 0.0) {
            return invalid("lk_min_eigenvalue", "must be finite and >= 0");
        }
        if !positive(self.forward_backward_threshold_px) {
            return invalid("forward_backward_threshold_px", "must be finite and > 0");
        }
        if self.ncc_half_window_px == 0 || self.ncc_half_window_px > MAX_NCC_HALF_WINDOW {
            return invalid("ncc_half_window_px", "must lie in 1..=10");
        }
        if !(self.ncc_min_score >= -1.0 && self.ncc_min_score <= 1.0) {
            return invalid("ncc_min_score", "must lie in [-1, 1]");
        }
        if !positive(self.epipolar_tolerance_px) {
            return invalid("epipolar_tolerance_px", "must be finite and > 0");
        }
        if !(positive(self.max_disparity_px) && self.max_disparity_px <= MAX_DISPARITY_PX) {
            return invalid("max_disparity_px", "must lie in (0, 1024]");
        }
        if !positive(self.pixel_sigma_px) {
            return invalid("pixel_sigma_px", "must be finite and > 0");
        }
        if !positive(self.max_depth_m) {
            return invalid("max_depth_m", "must be finite and > 0");
        }
        Ok(())
    }
}

/// A 376 x 240 image is 6 x 4 px at level 6; beyond that nothing is left.
const MAX_LK_LEVEL: usize = 6;
/// A 21 x 21 NCC patch, as large as Lucas-Kanade's window.
const MAX_NCC_HALF_WINDOW: usize = 10;
/// Bounds the NCC search's scratch buffers.
const MAX_DISPARITY_PX: f64 = 1024.0;
