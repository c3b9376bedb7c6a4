//! Stereo matching along the rows of a rectified pair: zero-mean normalised
//! cross-correlation (ZNCC) over the whole disparity range, then a parabola
//! through the peak for the sub-pixel disparity.

use muse_core::data::GrayImage;

/// Patches with a smaller intensity variance than this per pixel (grey
/// levels squared) have no texture to correlate.
const MIN_PATCH_VARIANCE: f32 = 0.25;

/// ZNCC row matcher; owns its scratch buffers.
pub(super) struct RowNcc {
    half: usize,
    min_score: f32,
    max_disparity_px: f64,
    patch: Vec<f32>,
    correlation: Vec<f32>,
    column_sum: Vec<f32>,
    column_sum_sq: Vec<f32>,
    scores: Vec<f32>,
    strip: Vec<f32>,
}

impl RowNcc {
    /// A matcher with `(2 half + 1)^2` patches, accepting peaks of at least
    /// `min_score` at disparities in `(0, max_disparity_px)`.
    pub(super) fn new(half: usize, min_score: f32, max_disparity_px: f64) -> Self {
        Self {
            half,
            min_score,
            max_disparity_px,
            patch: Vec::new(),
            correlation: Vec::new(),
            column_sum: Vec::new(),
            column_sum_sq: Vec::new(),
            scores: Vec::new(),
            strip: Vec::new(),
        }
    }

    /// The disparity `u_left - u_right` (pixels) of the left feature at
    /// `left_px` in the right image, or `None` when the patch leaves the
    /// image, is flat, the best correlation is weaker than the minimum, the
    /// peak sits at the end of the search range, or the disparity is out of
    /// range. Both images share a size and hold `width * height` pixels
    /// (checked by the caller).
    ///
    /// The left patch is centred on the nearest pixel to `left_px`; the
    /// disparity found for it is the feature's own, as disparity varies
    /// slowly within a pixel.
    pub(super) fn disparity(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        left_px: [f64; 2],
    ) -> Option<f64> {
        let width = left.width as isize;
        let height = left.height as isize;
        let half = self.half as isize;
        let side = 2 * self.half + 1;
        let (u, v) = (left_px[0].round(), left_px[1].round());
        if !(u.is_finite() && v.is_finite()) {
            return None;
        }
        let (u, v) = (u as isize, v as isize);
        if u - half < 0 || u + half >= width || v - half < 0 || v + half >= height {
            return None;
        }

        // The zero-mean left patch.
        self.patch.clear();
        for row in (v - half)..=(v + half) {
            let start = (row * width + u - half) as usize;
            self.patch.extend(
                left.pixels[start..start + side]
                    .iter()
                    .map(|&p| f32::from(p)),
            );
        }
        let count = (side * side) as f32;
        let mean = self.patch.iter().sum::<f32>() / count;
        self.patch.iter_mut().for_each(|p| *p -= mean);
        let left_energy: f32 = self.patch.iter().map(|p| p * p).sum();
        if left_energy < MIN_PATCH_VARIANCE * count {
            return None;
        }

        // Disparities [-1, max + 1], so that a peak anywhere in [0, max]
        // has a neighbour on both sides; clipped to keep the right patch in
        // the image. Right patch centres run from x_lo to x_hi.
        let max_disparity = self.max_disparity_px.ceil() as isize + 1;
        let d_hi = max_disparity.min(u - half);
        let d_lo = (-1isize).max(u + half - (width - 1));
        if d_hi - d_lo < 2 {
            return None;
        }
        let x_lo = u - d_hi;
        let positions = (d_hi - d_lo + 1) as usize;
        let strip = positions + 2 * self.half;
        reset(&mut self.correlation, positions);
        reset(&mut self.column_sum, strip);
        reset(&mut self.column_sum_sq, strip);

        // Correlation with each right patch, position by position, as
        // contiguous sweeps that the compiler vectorises.
        for (r, row) in ((v - half)..=(v + half)).enumerate() {
            let start = (row * width + x_lo - half) as usize;
            self.strip.clear();
            self.strip.extend(
                right.pixels[start..start + strip]
                    .iter()
                    .map(|&p| f32::from(p)),
            );
            let pixels = &self.strip;
            for (k, &weight) in self.patch[r * side..(r + 1) * side].iter().enumerate() {
                for (c, &p) in self.correlation.iter_mut().zip(&pixels[k..k + positions]) {
                    *c += weight * p;
                }
            }
            for ((s, s2), &p) in self
                .column_sum
                .iter_mut()
                .zip(self.column_sum_sq.iter_mut())
                .zip(pixels)
            {
                *s += p;
                *s2 += p * p;
            }
        }

        // Scores from the sliding sums of the column sums.
        self.scores.clear();
        let mut sum: f32 = self.column_sum[..side].iter().sum();
        let mut sum_sq: f32 = self.column_sum_sq[..side].iter().sum();
        for i in 0..positions {
            if i > 0 {
                sum += self.column_sum[i + side - 1] - self.column_sum[i - 1];
                sum_sq += self.column_sum_sq[i + side - 1] - self.column_sum_sq[i - 1];
            }
            let right_energy = sum_sq - sum * sum / count;
            self.scores
                .push(if right_energy > MIN_PATCH_VARIANCE * count {
                    self.correlation[i] / (left_energy * right_energy).sqrt()
                } else {
                    f32::NEG_INFINITY
                });
        }

        let (best, &score) = self
            .scores
            .iter()
            .enumerate()
            .max_by(|(i, a), (j, b)| a.total_cmp(b).then_with(|| j.cmp(i)))?;
        if best == 0 || best + 1 == positions || score.is_nan() || score < self.min_score {
            return None;
        }
        let (before, after) = (self.scores[best - 1], self.scores[best + 1]);
        let curvature = before - 2.0 * score + after;
        let offset = if curvature < 0.0 {
            (0.5 * (before - after) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let right_centre = (x_lo + best as isize) as f64 + f64::from(offset);
        let disparity = u as f64 - right_centre;
        (disparity > 0.0 && disparity < self.max_disparity_px).then_some(disparity)
    }
}

/// Resizes `buffer` to `len` zeros.
fn reset(buffer: &mut Vec<f32>, len: usize) {
    buffer.clear();
    buffer.resize(len, 0.0);
}
