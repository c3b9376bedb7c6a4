//! The hand-built image encoder MUSE keeps as an ablation: a fixed vector
//! of [`IMAGE_STATISTICS_DIM`] cheap statistics per stereo frame, from the
//! two images and from the VIO's own track statistics of the frame.
//!
//! Layout of [`image_statistics`] (`IMAGE_STATISTICS_NAMES` in order):
//!
//! | index | name | value |
//! | --- | --- | --- |
//! | 0, 5 | `{left,right}_mean` | mean intensity / 255, in `[0, 1]` |
//! | 1, 6 | `{left,right}_std` | intensity standard deviation / 255, in `[0, 0.5]` |
//! | 2, 7 | `{left,right}_sharpness` | `ln(1 + var(L)) / 10`, `L` the 4-neighbour Laplacian in grey levels over the interior pixels; a flat image gives 0, sharp texture about 0.5 to 0.9 |
//! | 3, 8 | `{left,right}_gradient_energy` | `ln(1 + mean(gx^2 + gy^2)) / 10`, central differences `gx = (I[u+1] - I[u-1]) / 2` in grey levels per pixel over the interior |
//! | 4, 9 | `{left,right}_clipped_fraction` | fraction of pixels `<= 5` or `>= 250` (black or saturated), in `[0, 1]` |
//! | 10 | `features` | features in the frame / 100 (the front end keeps at most 150 by default) |
//! | 11 | `tracked_ratio` | [`TrackStats::tracked_ratio`], in `[0, 1]` |
//! | 12 | `triangulated_ratio` | triangulated / features, in `[0, 1]` (0 without features) |
//! | 13 | `track_length` | `ln(1 + mean track length in frames) / 4` |
//! | 14 | `motion_inlier_ratio` | the VIO's motion-check inlier ratio, in `[0, 1]` (0 off keyframes) |
//! | 15 | `keyframe` | 1 when the filter updated at this frame, else 0 |
//!
//! The stereo-matched ratio is left out to fit 16 values: every
//! triangulated feature is stereo-matched, and the triangulated ratio is
//! the one the filter's update depends on. The keyframe flag tells a
//! motion inlier ratio of 0 off keyframes from a failed motion check.
//!
//! Every value is finite and of order 1 for any image, a black or a 1 x 1
//! one included (statistics over an empty interior are 0).

use muse_core::data::GrayImage;
use muse_vio::frontend::TrackStats;

use crate::records::flight::IMAGE_STATISTICS_DIM;

/// Values per camera in [`image_statistics`].
pub const CAMERA_STATISTICS_DIM: usize = 5;

/// Names of the [`image_statistics`] values, in order (see the module
/// docs for their meaning and scale).
pub const IMAGE_STATISTICS_NAMES: [&str; IMAGE_STATISTICS_DIM] = [
    "left_mean",
    "left_std",
    "left_sharpness",
    "left_gradient_energy",
    "left_clipped_fraction",
    "right_mean",
    "right_std",
    "right_sharpness",
    "right_gradient_energy",
    "right_clipped_fraction",
    "features",
    "tracked_ratio",
    "triangulated_ratio",
    "track_length",
    "motion_inlier_ratio",
    "keyframe",
];

/// Intensities at or below this are counted as black, grey levels.
const DARK_LEVEL: u8 = 5;
/// Intensities at or above this are counted as saturated, grey levels.
const SATURATED_LEVEL: u8 = 250;
/// Divides the `ln(1 + x)` of the sharpness and gradient energy.
const LOG_SCALE: f64 = 10.0;
/// Divides the feature count.
const FEATURES_SCALE: f64 = 100.0;
/// Divides `ln(1 + mean track length)`.
const TRACK_LENGTH_LOG_SCALE: f64 = 4.0;

/// The per-camera part of [`image_statistics`] for one image, in the
/// module's layout (mean, std, sharpness, gradient energy, clipped
/// fraction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraStatistics(pub [f32; CAMERA_STATISTICS_DIM]);

impl CameraStatistics {
    /// The statistics of `image` (see the module docs).
    pub fn of(image: &GrayImage) -> Self {
        let (mean, std, clipped) = intensity_moments(&image.pixels);
        let (laplacian_variance, gradient_energy) = interior_derivatives(image);
        Self([
            (mean / 255.0) as f32,
            (std / 255.0) as f32,
            (laplacian_variance.ln_1p() / LOG_SCALE) as f32,
            (gradient_energy.ln_1p() / LOG_SCALE) as f32,
            clipped as f32,
        ])
    }
}

/// The frame's feature vector: both cameras' statistics, then the VIO's
/// track statistics of the frame, in the module's layout.
pub fn image_statistics(
    left: &CameraStatistics,
    right: &CameraStatistics,
    tracks: &TrackStats,
    motion_inlier_ratio: f64,
    keyframe: bool,
) -> [f32; IMAGE_STATISTICS_DIM] {
    let mut values = [0.0; IMAGE_STATISTICS_DIM];
    values[..CAMERA_STATISTICS_DIM].copy_from_slice(&left.0);
    values[CAMERA_STATISTICS_DIM..2 * CAMERA_STATISTICS_DIM].copy_from_slice(&right.0);
    let tracked = [
        tracks.features as f64 / FEATURES_SCALE,
        tracks.tracked_ratio,
        ratio(tracks.triangulated, tracks.features),
        tracks.mean_track_length.max(0.0).ln_1p() / TRACK_LENGTH_LOG_SCALE,
        motion_inlier_ratio,
        if keyframe { 1.0 } else { 0.0 },
    ];
    for (slot, value) in values[2 * CAMERA_STATISTICS_DIM..].iter_mut().zip(tracked) {
        *slot = value as f32;
    }
    values
}

/// `part / whole`, 0 when `whole` is 0.
fn ratio(part: usize, whole: usize) -> f64 {
    if whole == 0 {
        0.0
    } else {
        part as f64 / whole as f64
    }
}

/// Mean and standard deviation of the intensities (grey levels) and the
/// fraction of black or saturated pixels; all 0 for no pixels.
fn intensity_moments(pixels: &[u8]) -> (f64, f64, f64) {
    if pixels.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    let mut histogram = [0u64; 256];
    for &p in pixels {
        histogram[p as usize] += 1;
    }
    let n = pixels.len() as f64;
    let (mut sum, mut sum_sq, mut clipped) = (0.0, 0.0, 0u64);
    for (level, &count) in histogram.iter().enumerate() {
        let (value, count_f) = (level as f64, count as f64);
        sum += value * count_f;
        sum_sq += value * value * count_f;
        if level <= DARK_LEVEL as usize || level >= SATURATED_LEVEL as usize {
            clipped += count;
        }
    }
    let mean = sum / n;
    let variance = (sum_sq / n - mean * mean).max(0.0);
    (mean, variance.sqrt(), clipped as f64 / n)
}

/// Variance of the 4-neighbour Laplacian and mean squared central-difference
/// gradient over the interior pixels (grey levels); both 0 for an image
/// without interior (narrower or shorter than 3 pixels).
fn interior_derivatives(image: &GrayImage) -> (f64, f64) {
    let (w, h) = (image.width as usize, image.height as usize);
    if w < 3 || h < 3 || image.pixels.len() != w * h {
        return (0.0, 0.0);
    }
    let at = |u: usize, v: usize| image.pixels[v * w + u] as f64;
    let (mut lap_sum, mut lap_sum_sq, mut gradient_sum) = (0.0, 0.0, 0.0);
    for v in 1..h - 1 {
        for u in 1..w - 1 {
            let (left, right) = (at(u - 1, v), at(u + 1, v));
            let (up, down) = (at(u, v - 1), at(u, v + 1));
            let laplacian = left + right + up + down - 4.0 * at(u, v);
            lap_sum += laplacian;
            lap_sum_sq += laplacian * laplacian;
            let (gx, gy) = (0.5 * (right - left), 0.5 * (down - up));
            gradient_sum += gx * gx + gy * gy;
        }
    }
    let n = ((w - 2) * (h - 2)) as f64;
    let lap_mean = lap_sum / n;
    let lap_variance = (lap_sum_sq / n - lap_mean * lap_mean).max(0.0);
    (lap_variance, gradient_sum / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(width: u32, height: u32, pixel: impl Fn(u32, u32) -> u8) -> GrayImage {
        let pixels = (0..height)
            .flat_map(|v| (0..width).map(move |u| (u, v)))
            .map(|(u, v)| pixel(u, v))
            .collect();
        GrayImage {
            width,
            height,
            pixels,
        }
    }

    fn checkerboard(square_px: u32) -> GrayImage {
        image(64, 48, |u, v| {
            if (u / square_px + v / square_px).is_multiple_of(2) {
                40
            } else {
                200
            }
        })
    }

    const SHARPNESS: usize = 2;
    const GRADIENT: usize = 3;
    const CLIPPED: usize = 4;

    #[test]
    fn flat_image_has_zero_sharpness_and_gradient() {
        let stats = CameraStatistics::of(&image(40, 30, |_, _| 128)).0;
        assert_eq!(stats[0], 128.0 / 255.0);
        assert_eq!(stats[1], 0.0);
        assert_eq!(stats[SHARPNESS], 0.0);
        assert_eq!(stats[GRADIENT], 0.0);
        assert_eq!(stats[CLIPPED], 0.0);
    }

    #[test]
    fn checkerboard_is_sharper_than_its_blurred_copy_and_than_flat() {
        let sharp = checkerboard(8);
        // A 3-pixel horizontal box blur softens every vertical edge.
        let blurred = image(64, 48, |u, v| {
            let at = |u: u32| sharp.pixels[(v * 64 + u.min(63)) as usize] as u32;
            ((at(u.saturating_sub(1)) + at(u) + at(u + 1)) / 3) as u8
        });
        let sharp_stats = CameraStatistics::of(&sharp).0;
        let blurred_stats = CameraStatistics::of(&blurred).0;
        assert!(sharp_stats[SHARPNESS] > 0.5, "{sharp_stats:?}");
        assert!(sharp_stats[GRADIENT] > 0.3, "{sharp_stats:?}");
        assert!(blurred_stats[SHARPNESS] < sharp_stats[SHARPNESS]);
        assert!(blurred_stats[SHARPNESS] > 0.0);
        // Mean (40 + 200) / 2 and std 80 grey levels, exactly.
        assert!((sharp_stats[0] - 120.0 / 255.0).abs() < 1e-6);
        assert!((sharp_stats[1] - 80.0 / 255.0).abs() < 1e-6);
    }

    #[test]
    fn black_and_tiny_images_give_finite_values() {
        let black = CameraStatistics::of(&image(32, 24, |_, _| 0)).0;
        assert_eq!(black, [0.0, 0.0, 0.0, 0.0, 1.0]);
        let tiny = CameraStatistics::of(&image(1, 1, |_, _| 255)).0;
        assert_eq!(tiny, [1.0, 0.0, 0.0, 0.0, 1.0]);
        let empty = CameraStatistics::of(&image(0, 0, |_, _| 0)).0;
        assert_eq!(empty, [0.0; CAMERA_STATISTICS_DIM]);
        let black = CameraStatistics(black);
        let values = image_statistics(&black, &black, &TrackStats::default(), 0.0, false);
        assert!(values.iter().all(|v| v.is_finite()), "{values:?}");
    }

    #[test]
    fn clipped_fraction_counts_black_and_saturated_pixels() {
        // One column in four black, one saturated, two mid-grey.
        let stats = CameraStatistics::of(&image(40, 10, |u, _| match u % 4 {
            0 => 5,
            1 => 250,
            _ => 128,
        }))
        .0;
        assert!((stats[CLIPPED] - 0.5).abs() < 1e-6, "{stats:?}");
    }

    #[test]
    fn track_part_follows_the_documented_layout() {
        let camera = CameraStatistics([0.1, 0.2, 0.3, 0.4, 0.5]);
        let other = CameraStatistics([0.6, 0.7, 0.8, 0.9, 1.0]);
        let tracks = TrackStats {
            features: 120,
            tracked: 90,
            stereo_matched: 100,
            triangulated: 60,
            mean_track_length: std::f64::consts::E - 1.0,
            tracked_ratio: 0.75,
            ..TrackStats::default()
        };
        let values = image_statistics(&camera, &other, &tracks, 0.8, true);
        assert_eq!(values[..5], camera.0);
        assert_eq!(values[5..10], other.0);
        let expected = [1.2, 0.75, 0.5, 0.25, 0.8, 1.0];
        for (name, (value, want)) in IMAGE_STATISTICS_NAMES[10..]
            .iter()
            .zip(values[10..].iter().zip(expected))
        {
            assert!(
                (*value as f64 - want).abs() < 1e-6,
                "{name}: {value} != {want}"
            );
        }
    }
}
