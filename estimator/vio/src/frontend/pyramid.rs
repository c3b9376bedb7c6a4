//! Image pyramids built once per frame and shared by every Lucas-Kanade call
//! that touches the frame (temporal forward, temporal backward, stereo).

use kornia_image::{Image, ImageSize};
use kornia_imgproc::optical_flow_pyr_lk::{
    PyrLKParams, PyrLKPrecomputed, calc_optical_flow_pyr_lk_with_precomputed,
};

use super::FrontendError;
use muse_core::data::GrayImage;

/// Padding of the coarsest level, pixels: one more than Lucas-Kanade's
/// half window, so that the window around any point of the image lies
/// inside the padded level.
const TOP_LEVEL_PAD_PX: usize = 12;

/// The 5-tap binomial kernel `[1, 4, 6, 4, 1] / 16` of the Gaussian
/// pyramid (OpenCV's and kornia's `pyrDown`).
const PYRAMID_KERNEL: [f32; 3] = [6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];

/// A Gaussian pyramid of one image (intensities on a 0..1 scale), with the
/// Scharr gradients of every level when the image is a source of tracking.
///
/// Every level is padded by replicating its edge pixels, level `l` by
/// `pad >> l` pixels, with `pad` a multiple of `2^max_level` so that the
/// padded levels still halve exactly. Sampling the padded level equals
/// sampling the plain level at clamped coordinates (kornia's
/// `BorderMode::Clamp`), but every 21 x 21 window now takes kornia's
/// vectorised interior path; without padding, windows near the edges and on
/// the small coarse levels (47 x 30 px at level 3) fall back to per-pixel
/// clamped sampling, which made tracking ten times slower.
///
/// The buffers are allocated once and refilled frame after frame.
pub(super) struct ImagePyramid {
    pad: usize,
    /// Unpadded `(width, height)` of each level.
    sizes: Vec<(usize, usize)>,
    levels: Vec<Image<f32, 1>>,
    grad_x: Vec<Image<f32, 1>>,
    grad_y: Vec<Image<f32, 1>>,
    /// One row of the vertical filter pass.
    scratch: Vec<f32>,
}

impl ImagePyramid {
    /// Buffers for levels `0..=max_level` of a `width x height` image, and
    /// their gradients when `gradients`.
    pub(super) fn new(
        width: usize,
        height: usize,
        max_level: usize,
        gradients: bool,
    ) -> Result<Self, FrontendError> {
        let pad = TOP_LEVEL_PAD_PX << max_level;
        let mut sizes = Vec::with_capacity(max_level + 1);
        let (mut w, mut h) = (width, height);
        for _ in 0..=max_level {
            sizes.push((w, h));
            (w, h) = (w.div_ceil(2), h.div_ceil(2));
        }
        let blank = |level: usize| {
            let (w, h) = sizes[level];
            let level_pad = pad >> level;
            Image::from_size_val(
                ImageSize {
                    width: w + 2 * level_pad,
                    height: h + 2 * level_pad,
                },
                0.0f32,
            )
        };
        let levels = (0..=max_level).map(blank).collect::<Result<Vec<_>, _>>()?;
        let (grad_x, grad_y) = if gradients {
            (
                (0..=max_level).map(blank).collect::<Result<Vec<_>, _>>()?,
                (0..=max_level).map(blank).collect::<Result<Vec<_>, _>>()?,
            )
        } else {
            (Vec::new(), Vec::new())
        };
        Ok(Self {
            pad,
            sizes,
            levels,
            grad_x,
            grad_y,
            scratch: Vec::new(),
        })
    }

    /// Refills every level (and gradient) from `image`, which must have the
    /// size the pyramid was made for.
    pub(super) fn fill(&mut self, image: &GrayImage) {
        let (width, height) = self.sizes[0];
        let pad = self.pad;
        let padded_width = width + 2 * pad;
        let scale = 1.0 / 255.0;
        let base = self.levels[0].as_slice_mut();
        for row in 0..height {
            let source = &image.pixels[row * width..(row + 1) * width];
            let line = &mut base[(row + pad) * padded_width..(row + pad + 1) * padded_width];
            for (out, &p) in line[pad..pad + width].iter_mut().zip(source) {
                *out = f32::from(p) * scale;
            }
        }
        pad_edges(base, padded_width, width, height, pad);

        for level in 1..self.levels.len() {
            let (lower, upper) = self.levels.split_at_mut(level);
            downsample(
                lower[level - 1].as_slice(),
                self.sizes[level - 1],
                pad >> (level - 1),
                upper[0].as_slice_mut(),
                self.sizes[level],
                pad >> level,
                &mut self.scratch,
            );
        }
        for ((level, gx), gy) in self
            .levels
            .iter()
            .zip(&mut self.grad_x)
            .zip(&mut self.grad_y)
        {
            scharr_gradients(
                level.as_slice(),
                level.width(),
                gx.as_slice_mut(),
                gy.as_slice_mut(),
            );
        }
    }
}

/// Replicates the edge pixels of the `width x height` image stored at
/// offset `(pad, pad)` of the row-major `data` (rows of `stride` values)
/// into its `pad`-pixel border.
fn pad_edges(data: &mut [f32], stride: usize, width: usize, height: usize, pad: usize) {
    for row in pad..pad + height {
        let line = &mut data[row * stride..(row + 1) * stride];
        let (first, last) = (line[pad], line[pad + width - 1]);
        line[..pad].fill(first);
        line[pad + width..].fill(last);
    }
    for row in 0..pad {
        data.copy_within(pad * stride..(pad + 1) * stride, row * stride);
        let last = pad + height - 1;
        data.copy_within(
            last * stride..(last + 1) * stride,
            (last + 1 + row) * stride,
        );
    }
}

/// One pyramid step: blurs the padded `source` level with the binomial
/// kernel and keeps every other pixel, into the padded `target` level.
/// The source's padding (at least 2 px) stands in for its border.
fn downsample(
    source: &[f32],
    (source_width, _): (usize, usize),
    source_pad: usize,
    target: &mut [f32],
    (target_width, target_height): (usize, usize),
    target_pad: usize,
    scratch: &mut Vec<f32>,
) {
    let [k0, k1, k2] = PYRAMID_KERNEL;
    let source_stride = source_width + 2 * source_pad;
    let target_stride = target_width + 2 * target_pad;
    // Source columns the horizontal taps reach: 2 either side of the
    // centres source_pad + 2 j.
    let (first, last) = (source_pad - 2, source_pad + 2 * (target_width - 1) + 2);
    scratch.clear();
    scratch.resize(last - first + 1, 0.0);
    for i in 0..target_height {
        let centre = source_pad + 2 * i;
        let row = |offset: usize| {
            let r = centre + offset - 2;
            &source[r * source_stride + first..=r * source_stride + last]
        };
        let (r0, r1, r2, r3, r4) = (row(0), row(1), row(2), row(3), row(4));
        for (out, ((((a, b), c), d), e)) in scratch
            .iter_mut()
            .zip(r0.iter().zip(r1).zip(r2).zip(r3).zip(r4))
        {
            *out = k2 * (a + e) + k1 * (b + d) + k0 * c;
        }
        let line =
            &mut target[(i + target_pad) * target_stride..(i + target_pad + 1) * target_stride];
        for (j, out) in line[target_pad..target_pad + target_width]
            .iter_mut()
            .enumerate()
        {
            let c = 2 * j + 2;
            *out = k2 * (scratch[c - 2] + scratch[c + 2])
                + k1 * (scratch[c - 1] + scratch[c + 1])
                + k0 * scratch[c];
        }
    }
    pad_edges(
        target,
        target_stride,
        target_width,
        target_height,
        target_pad,
    );
}

/// The x and y Scharr derivatives of the row-major `image` (rows of
/// `width` values) in kornia's normalisation (weights 3, 10, 3 over 32:
/// intensity per pixel), zero on the outermost ring. kornia's own
/// `scharr_spatial_gradient_float` tests the image bounds at every pixel;
/// these contiguous row sweeps vectorise.
fn scharr_gradients(image: &[f32], width: usize, gx: &mut [f32], gy: &mut [f32]) {
    let height = image.len() / width;
    if width < 3 || height < 3 {
        return;
    }
    let inner = width - 2;
    for y in 1..height - 1 {
        let up = &image[(y - 1) * width..y * width];
        let mid = &image[y * width..(y + 1) * width];
        let down = &image[(y + 1) * width..(y + 2) * width];
        let out_x = &mut gx[y * width + 1..y * width + 1 + inner];
        let out_y = &mut gy[y * width + 1..y * width + 1 + inner];
        let columns = up[..inner]
            .iter()
            .zip(&up[1..=inner])
            .zip(&up[2..])
            .zip(mid[..inner].iter().zip(&mid[2..]))
            .zip(down[..inner].iter().zip(&down[1..=inner]).zip(&down[2..]));
        for ((out_x, out_y), ((((ul, uc), ur), (ml, mr)), ((dl, dc), dr))) in
            out_x.iter_mut().zip(out_y.iter_mut()).zip(columns)
        {
            *out_x = (3.0 * ((ur - ul) + (dr - dl)) + 10.0 * (mr - ml)) * (1.0 / 32.0);
            *out_y = (3.0 * ((dl - ul) + (dr - ur)) + 10.0 * (dc - uc)) * (1.0 / 32.0);
        }
    }
}

/// Tracks `points` (`[x, y]` pixels of the unpadded image `from`) into `to`
/// with pyramidal Lucas-Kanade over levels `0..=params.max_level`, starting
/// at `guesses` (`params.use_initial_flow` must be set). `from` must carry
/// gradients and both pyramids at least `params.max_level + 1` levels.
/// Returns the tracked position of each point, `None` where LK gave up.
///
/// Both pyramids are lent to kornia's `PyrLKPrecomputed` by moving their
/// level vectors in and back out: no image is copied or rebuilt.
pub(super) fn track(
    from: &mut ImagePyramid,
    to: &mut ImagePyramid,
    points: &[[f32; 2]],
    guesses: &[[f32; 2]],
    params: &PyrLKParams,
) -> Result<Vec<Option<[f32; 2]>>, FrontendError> {
    if points.is_empty() {
        return Ok(Vec::new());
    }
    debug_assert_eq!(from.pad, to.pad, "pyramids of different depth");
    let pad = from.pad as f32;
    let shift = |points: &[[f32; 2]]| -> Vec<[f32; 2]> {
        points.iter().map(|p| [p[0] + pad, p[1] + pad]).collect()
    };
    let (points, guesses) = (shift(points), shift(guesses));
    let used = params.max_level + 1;
    let mut precomputed = PyrLKPrecomputed {
        prev_pyr: std::mem::take(&mut from.levels),
        next_pyr: std::mem::take(&mut to.levels),
        grad_x_pyr: std::mem::take(&mut from.grad_x),
        grad_y_pyr: std::mem::take(&mut from.grad_y),
    };
    let spare = [
        split_levels(&mut precomputed.prev_pyr, used),
        split_levels(&mut precomputed.next_pyr, used),
        split_levels(&mut precomputed.grad_x_pyr, used),
        split_levels(&mut precomputed.grad_y_pyr, used),
    ];
    let result =
        calc_optical_flow_pyr_lk_with_precomputed(&precomputed, &points, Some(&guesses), params);
    let [mut prev_spare, mut next_spare, mut gx_spare, mut gy_spare] = spare;
    precomputed.prev_pyr.append(&mut prev_spare);
    precomputed.next_pyr.append(&mut next_spare);
    precomputed.grad_x_pyr.append(&mut gx_spare);
    precomputed.grad_y_pyr.append(&mut gy_spare);
    from.levels = precomputed.prev_pyr;
    to.levels = precomputed.next_pyr;
    from.grad_x = precomputed.grad_x_pyr;
    from.grad_y = precomputed.grad_y_pyr;

    let result = result?;
    Ok(result
        .next_pts
        .iter()
        .zip(&result.status)
        .map(|(point, &status)| (status == 1).then_some([point[0] - pad, point[1] - pad]))
        .collect())
}

/// Splits off the levels beyond the first `used`, to be appended back.
fn split_levels(levels: &mut Vec<Image<f32, 1>>, used: usize) -> Vec<Image<f32, 1>> {
    if levels.len() > used {
        levels.split_off(used)
    } else {
        Vec::new()
    }
}
