//! The frozen keypoint encoder's forward pass in plain `f32` loops, for
//! feature extraction (every frame of every flight loaded): burn's CPU
//! convolution runs these small 3x3 layers (1 to 32 channels on a 96 x 64
//! thumbnail) at about 10 GFLOP/s, through a per-element closure, and was
//! a third of `muse dataset`'s time. Here each output plane accumulates the
//! nine taps of each input channel over a zero-padded copy of the input, a
//! loop over the plane's pixels that vectorises, compiled for the widest
//! [`muse_core::simd`] level the CPU has. It computes what
//! [`super::keypoint::KeypointEncoder::encode`] computes (training keeps
//! burn's layers, for autodiff), up to the order of summation.

use muse_core::simd::{Simd, with_simd};

/// One 3x3 convolution (padding 1, stride 1) as plain weights.
#[derive(Debug, Clone)]
pub(super) struct Conv3x3 {
    pub(super) inputs: usize,
    pub(super) outputs: usize,
    /// `[output][input][row][column]`, as burn stores it.
    pub(super) weight: Vec<f32>,
    /// `[output]`.
    pub(super) bias: Vec<f32>,
}

/// The feature map `[channels][height / 8][width / 8]` of one thumbnail
/// `[height][width]`: pairs of ReLU convolutions of `layers`, each pair
/// followed by a 2x2 max-pool, as the encoder's `encode`.
pub(super) fn encode_thumbnail(
    layers: &[Conv3x3],
    thumbnail: &[f32],
    height: usize,
    width: usize,
) -> Vec<f32> {
    with_simd!(Simd::best(), encode_body, (layers: &[Conv3x3], thumbnail: &[f32], height: usize, width: usize) -> Vec<f32>)
}

#[inline(always)]
fn encode_body(layers: &[Conv3x3], thumbnail: &[f32], height: usize, width: usize) -> Vec<f32> {
    let (mut map, mut h, mut w) = (thumbnail.to_vec(), height, width);
    for (index, layer) in layers.iter().enumerate() {
        map = conv_relu(layer, &map, h, w);
        if index % 2 == 1 {
            map = max_pool(&map, layer.outputs, h, w);
            (h, w) = (h / 2, w / 2);
        }
    }
    map
}

/// `ReLU(conv(input))`, `input` `[layer.inputs][height][width]`.
#[inline(always)]
fn conv_relu(layer: &Conv3x3, input: &[f32], height: usize, width: usize) -> Vec<f32> {
    let padded_width = width + 2;
    let plane = (height + 2) * padded_width;
    let mut padded = vec![0.0f32; layer.inputs * plane];
    for (source, target) in input
        .chunks_exact(height * width)
        .zip(padded.chunks_exact_mut(plane))
    {
        for (row, padded_row) in source
            .chunks_exact(width)
            .zip(target.chunks_exact_mut(padded_width).skip(1))
        {
            padded_row[1..=width].copy_from_slice(row);
        }
    }
    // Each output plane is summed at the padded width, so that a tap's
    // loop runs over the whole plane at once (a row of 24 pixels would
    // leave half its vector work to a scalar tail); the two columns past
    // each row's end are junk, dropped when the plane is copied out.
    let span = height * padded_width - 2;
    let mut wide = vec![0.0f32; span];
    let mut output = vec![0.0f32; layer.outputs * height * width];
    for ((out, taps), &bias) in output
        .chunks_exact_mut(height * width)
        .zip(layer.weight.chunks_exact(layer.inputs * 9))
        .zip(&layer.bias)
    {
        wide.fill(bias);
        for (source, taps) in padded.chunks_exact(plane).zip(taps.chunks_exact(9)) {
            for (ky, weights) in taps.chunks_exact(3).enumerate() {
                let line = &source[ky * padded_width..];
                let (w0, w1, w2) = (weights[0], weights[1], weights[2]);
                for (((o, a), b), c) in wide
                    .iter_mut()
                    .zip(&line[..span])
                    .zip(&line[1..=span])
                    .zip(&line[2..span + 2])
                {
                    *o = w2.mul_add(*c, w1.mul_add(*b, w0.mul_add(*a, *o)));
                }
            }
        }
        for (row, sums) in out.chunks_exact_mut(width).zip(wide.chunks(padded_width)) {
            for (o, sum) in row.iter_mut().zip(sums) {
                *o = sum.max(0.0);
            }
        }
    }
    output
}

/// 2x2 max-pool with stride 2 of `[channels][height][width]`.
#[inline(always)]
fn max_pool(input: &[f32], channels: usize, height: usize, width: usize) -> Vec<f32> {
    let (h, w) = (height / 2, width / 2);
    let mut output = vec![0.0f32; channels * h * w];
    for (source, target) in input
        .chunks_exact(height * width)
        .zip(output.chunks_exact_mut(h * w))
    {
        for (y, row) in target.chunks_exact_mut(w).enumerate() {
            let (top, bottom) = (&source[2 * y * width..], &source[(2 * y + 1) * width..]);
            for (x, out) in row.iter_mut().enumerate() {
                *out = top[2 * x]
                    .max(top[2 * x + 1])
                    .max(bottom[2 * x])
                    .max(bottom[2 * x + 1]);
            }
        }
    }
    output
}
