//! The image encoder: a SuperPoint-style convolutional encoder on
//! downscaled grayscale frames, pretrained here on a self-supervised
//! keypoint task and then frozen.
//!
//! SuperPoint (DeTone et al. 2018) began as MagicPoint: a VGG-style encoder
//! (3x3 convolutions, three 2x2 max-pools, so one feature cell per 8 x 8
//! pixels) and a detector head that classifies each cell into one of 65
//! classes, the 64 pixel positions of a keypoint in the cell or a "no
//! keypoint" dustbin, trained where the keypoints are known. Here the
//! labels come from the rendered images themselves: the FAST-9 corners the
//! VIO's front end would detect (its threshold), taken on the full image and
//! mapped onto the thumbnail; in each cell the strongest corner is the
//! label. Blurred, dark or occluded frames have few corners, so the encoder
//! learns to see what makes a frame hard to track, which is what MUSE needs
//! from it.
//!
//! The frozen encoder gives MUSE [`KEYPOINT_FEATURE_DIM`] values per stereo
//! frame: for each eye, the average and the maximum over all cells of each
//! of the encoder's last [`ENCODER_CHANNELS`] channels.

use burn::module::Module;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::tensor::activation::{log_softmax, relu};
use burn::tensor::{Device, Int, Tensor, TensorData};
use kornia_image::{Image, ImageError, ImageSize};
use kornia_imgproc::features::FastDetector;
use rayon::prelude::*;

use super::keypoint_kernel::{Conv3x3, encode_thumbnail};
use muse_core::data::GrayImage;

/// Thumbnail width, pixels: every image is box-filtered onto this grid (a
/// quarter of the default 376-pixel camera, an eighth of EuRoC's 752).
pub const THUMBNAIL_WIDTH: usize = 96;
/// Thumbnail height, pixels.
pub const THUMBNAIL_HEIGHT: usize = 64;
/// Side of a detector cell on the thumbnail, pixels (three 2x2 pools).
pub const CELL: usize = 8;
/// Detector cells across the thumbnail.
pub const CELLS_X: usize = THUMBNAIL_WIDTH / CELL;
/// Detector cells down the thumbnail.
pub const CELLS_Y: usize = THUMBNAIL_HEIGHT / CELL;
/// Detector classes per cell: 64 keypoint positions and the dustbin.
pub const KEYPOINT_CLASSES: usize = CELL * CELL + 1;
/// The "no keypoint in this cell" class.
pub const DUSTBIN: usize = CELL * CELL;
/// Channels of the encoder's last feature map.
pub const ENCODER_CHANNELS: usize = 32;
/// Features of one stereo frame: average and maximum of each last-layer
/// channel, left eye then right eye.
pub const KEYPOINT_FEATURE_DIM: usize = 4 * ENCODER_CHANNELS;

/// Channels of the encoder's six 3x3 convolutions, input first.
const CHANNELS: [usize; 7] = [1, 8, 8, 16, 16, ENCODER_CHANNELS, ENCODER_CHANNELS];

/// FAST-9: nine contiguous ring pixels brighter or darker than the centre.
const FAST_ARC_LENGTH: usize = 9;

/// A grayscale image box-filtered to `THUMBNAIL_WIDTH x THUMBNAIL_HEIGHT`,
/// intensities in `[0, 1]`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Thumbnail(pub Vec<f32>);

/// Column (or row) range of source pixel `k` of `count` over `size`
/// source pixels: `[floor(k size / count), floor((k + 1) size / count))`,
/// at least one pixel wide.
fn source_range(k: usize, count: usize, size: usize) -> std::ops::Range<usize> {
    let start = k * size / count;
    let end = ((k + 1) * size / count).max(start + 1).min(size);
    start.min(size.saturating_sub(1))..end
}

impl Thumbnail {
    /// The thumbnail of `image`: each thumbnail pixel is the mean of the
    /// source pixels it covers (the grid stretched over the whole image); an
    /// empty image gives zeros.
    pub fn of(image: &GrayImage) -> Self {
        let (width, height) = (image.width as usize, image.height as usize);
        let mut pixels = vec![0.0f32; THUMBNAIL_WIDTH * THUMBNAIL_HEIGHT];
        if width == 0 || height == 0 {
            return Self(pixels);
        }
        for ty in 0..THUMBNAIL_HEIGHT {
            let rows = source_range(ty, THUMBNAIL_HEIGHT, height);
            for tx in 0..THUMBNAIL_WIDTH {
                let cols = source_range(tx, THUMBNAIL_WIDTH, width);
                let mut sum = 0u32;
                for row in rows.clone() {
                    let line = &image.pixels[row * width..(row + 1) * width];
                    sum += line[cols.clone()]
                        .iter()
                        .map(|&p| u32::from(p))
                        .sum::<u32>();
                }
                let count = (rows.len() * cols.len()) as f32;
                pixels[ty * THUMBNAIL_WIDTH + tx] = sum as f32 / (255.0 * count);
            }
        }
        Self(pixels)
    }
}

/// The detector target of one thumbnail: per cell (row-major), the class of
/// its strongest keypoint or [`DUSTBIN`].
pub type KeypointLabels = [u8; CELLS_X * CELLS_Y];

/// FAST-9 corners of full images, as keypoint labels of their thumbnails.
pub struct KeypointLabeller {
    threshold: f32,
    border_px: usize,
}

/// Why FAST could not label an image: kornia refused the image or the
/// detector's settings.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// The pixels do not fill an image of the stated size.
    #[error("image for FAST: {0}")]
    Image(#[source] ImageError),
    /// The detector refused its settings for this image size.
    #[error("FAST detector: {0}")]
    Detector(#[source] ImageError),
}

impl KeypointLabeller {
    /// Corners at `threshold` (kornia's 0-1 intensity scale; the VIO front
    /// end's default is 20/255), none within `border_px` of the edge.
    pub fn new(threshold: f32, border_px: usize) -> Self {
        Self {
            threshold,
            border_px,
        }
    }

    /// The labels of `image`'s thumbnail: each corner at full-image pixel
    /// `(col, row)` falls on thumbnail pixel `(col * 96 / width, row * 64 /
    /// height)`; a cell takes its strongest corner's position (ties: the
    /// first in row-major order), or the dustbin.
    pub fn labels(&self, image: &GrayImage) -> Result<KeypointLabels, LabelError> {
        let mut labels = [DUSTBIN as u8; CELLS_X * CELLS_Y];
        let (width, height) = (image.width as usize, image.height as usize);
        if width <= 2 * self.border_px + 6 || height <= 2 * self.border_px + 6 {
            return Ok(labels);
        }
        let size = ImageSize { width, height };
        let kornia =
            Image::<u8, 1>::from_size_slice(size, &image.pixels).map_err(LabelError::Image)?;
        let fast = FastDetector::new(size, self.threshold, FAST_ARC_LENGTH, 1)
            .map_err(LabelError::Detector)?;
        let mut strongest = [f32::NEG_INFINITY; CELLS_X * CELLS_Y];
        let mut corners = fast.detect_direct_u8(&kornia, self.border_px);
        corners.sort_unstable_by_key(|&([row, col], _)| (row, col));
        for ([row, col], response) in corners {
            let tx = col * THUMBNAIL_WIDTH / width;
            let ty = row * THUMBNAIL_HEIGHT / height;
            let cell = (ty / CELL) * CELLS_X + tx / CELL;
            if response > strongest[cell] {
                strongest[cell] = response;
                labels[cell] = ((ty % CELL) * CELL + tx % CELL) as u8;
            }
        }
        Ok(labels)
    }
}

/// The SuperPoint-style encoder and its detector head.
#[derive(Module, Debug)]
pub struct KeypointEncoder {
    convs: Vec<Conv2d>,
    pool: MaxPool2d,
    detector_hidden: Conv2d,
    detector_output: Conv2d,
}

fn conv3x3(input: usize, output: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([input, output], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

impl KeypointEncoder {
    /// A randomly initialised encoder on `device`.
    pub fn new(device: &Device) -> Self {
        Self {
            convs: CHANNELS
                .windows(2)
                .map(|pair| conv3x3(pair[0], pair[1], device))
                .collect(),
            pool: MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init(),
            detector_hidden: conv3x3(ENCODER_CHANNELS, 2 * ENCODER_CHANNELS, device),
            detector_output: Conv2dConfig::new([2 * ENCODER_CHANNELS, KEYPOINT_CLASSES], [1, 1])
                .init(device),
        }
    }

    /// Thumbnails `[batch, 1, 64, 96]` to the last feature map `[batch,
    /// 32, 8, 12]`: pairs of ReLU convolutions, each pair followed by a
    /// 2x2 max-pool.
    pub fn encode(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = images;
        for (index, conv) in self.convs.iter().enumerate() {
            x = relu(conv.forward(x));
            if index % 2 == 1 {
                x = self.pool.forward(x);
            }
        }
        x
    }

    /// Detector logits `[batch, 65, 8, 12]` of a feature map.
    pub fn detect(&self, features: Tensor<4>) -> Tensor<4> {
        self.detector_output
            .forward(relu(self.detector_hidden.forward(features)))
    }

    /// Mean cross-entropy of the detector over every cell of `thumbnails`
    /// against `labels`.
    pub fn loss(&self, samples: &[&(Thumbnail, KeypointLabels)], device: &Device) -> Tensor<1> {
        let images = thumbnails_tensor(samples.iter().map(|s| &s.0), device);
        let logits = self.detect(self.encode(images));
        let cells = samples.len() * CELLS_X * CELLS_Y;
        let per_cell = logits
            .permute([0, 2, 3, 1])
            .reshape([cells, KEYPOINT_CLASSES]);
        let targets: Vec<i64> = samples
            .iter()
            .flat_map(|s| s.1.iter().map(|&c| i64::from(c)))
            .collect();
        let targets = Tensor::<1, Int>::from_data(TensorData::new(targets, [cells]), device);
        let picked = log_softmax(per_cell, 1).gather(1, targets.reshape([cells, 1]));
        picked.mean().neg().reshape([1])
    }

    /// The [`KEYPOINT_FEATURE_DIM`] features of each stereo pair (left,
    /// right thumbnails): per eye, each last-layer channel's mean over the
    /// cells, then its maximum.
    ///
    /// Runs [`Self::encode`] through the private `keypoint_kernel` module (the same
    /// values up to the order of summation, several times faster), the
    /// pairs spread over rayon's threads.
    pub fn stereo_features(
        &self,
        pairs: &[(Thumbnail, Thumbnail)],
    ) -> Vec<[f32; KEYPOINT_FEATURE_DIM]> {
        let layers: Vec<Conv3x3> = self.convs.iter().map(Conv3x3::of).collect();
        pairs
            .par_iter()
            .map(|(left, right)| {
                let mut features = [0.0f32; KEYPOINT_FEATURE_DIM];
                for (eye, thumbnail) in features
                    .chunks_exact_mut(2 * ENCODER_CHANNELS)
                    .zip([left, right])
                {
                    let map =
                        encode_thumbnail(&layers, &thumbnail.0, THUMBNAIL_HEIGHT, THUMBNAIL_WIDTH);
                    let (means, maxima) = eye.split_at_mut(ENCODER_CHANNELS);
                    for ((mean, max), channel) in means
                        .iter_mut()
                        .zip(maxima)
                        .zip(map.chunks_exact(CELLS_X * CELLS_Y))
                    {
                        *mean = channel.iter().sum::<f32>() / channel.len() as f32;
                        *max = channel.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    }
                }
                features
            })
            .collect()
    }
}

impl Conv3x3 {
    /// The weights of one of the encoder's 3x3 convolutions.
    fn of(conv: &Conv2d) -> Self {
        let [outputs, inputs, rows, columns] = conv.weight.val().dims();
        debug_assert_eq!([rows, columns], [3, 3], "a 3x3 convolution");
        let values = |tensor: Tensor<1>| tensor.into_data().try_to_vec::<f32>().unwrap_or_default();
        Self {
            inputs,
            outputs,
            weight: values(conv.weight.val().reshape([outputs * inputs * 9])),
            bias: conv
                .bias
                .as_ref()
                .map_or_else(|| vec![0.0; outputs], |bias| values(bias.val())),
        }
    }
}

/// Thumbnails stacked into `[n, 1, 64, 96]`.
fn thumbnails_tensor<'a>(
    thumbnails: impl Iterator<Item = &'a Thumbnail>,
    device: &Device,
) -> Tensor<4> {
    let values: Vec<f32> = thumbnails.flat_map(|t| t.0.iter().copied()).collect();
    let count = values.len() / (THUMBNAIL_WIDTH * THUMBNAIL_HEIGHT);
    Tensor::from_data(
        TensorData::new(values, [count, 1, THUMBNAIL_HEIGHT, THUMBNAIL_WIDTH]),
        device,
    )
}

/// The cross-entropy of predicting every cell by the class frequencies of
/// `fitted`'s labels (with add-one smoothing), on `evaluated`'s: the bar a
/// detector that looks at the image has to beat.
pub fn prior_cross_entropy(
    fitted: &[(Thumbnail, KeypointLabels)],
    evaluated: &[(Thumbnail, KeypointLabels)],
) -> f64 {
    let mut counts = [1.0f64; KEYPOINT_CLASSES];
    for (_, labels) in fitted {
        for &class in labels {
            counts[usize::from(class)] += 1.0;
        }
    }
    let total: f64 = counts.iter().sum();
    let cells = evaluated.len() * CELLS_X * CELLS_Y;
    let sum: f64 = evaluated
        .iter()
        .flat_map(|(_, labels)| labels)
        .map(|&class| -(counts[usize::from(class)] / total).ln())
        .sum();
    sum / cells.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compute::{assert_drawn_as_at_first_use, seeded};
    use crate::network::encoders::pretrain::fit_briefly;

    fn image(width: u32, height: u32, pixel: impl Fn(u32, u32) -> u8) -> GrayImage {
        GrayImage {
            width,
            height,
            pixels: (0..height)
                .flat_map(|y| (0..width).map(move |x| (x, y)))
                .map(|(x, y)| pixel(x, y))
                .collect(),
        }
    }

    #[test]
    fn thumbnail_averages_the_pixels_each_cell_covers() {
        // 4 x 4 blocks of 376 x 240 would not tile 96 x 64 exactly; 384 x
        // 256 does, so each thumbnail pixel is one 4 x 4 block.
        let source = image(
            384,
            256,
            |x, y| if (x / 4 + y / 4) % 2 == 0 { 255 } else { 0 },
        );
        let thumbnail = Thumbnail::of(&source);
        assert_eq!(thumbnail.0[0], 1.0);
        assert_eq!(thumbnail.0[1], 0.0);
        assert_eq!(thumbnail.0[THUMBNAIL_WIDTH], 0.0);
        let half = image(376, 240, |x, _| if x % 2 == 0 { 200 } else { 100 });
        for value in Thumbnail::of(&half).0 {
            assert!((value - 150.0 / 255.0).abs() < 0.07, "{value}");
        }
        assert!(
            Thumbnail::of(&image(0, 0, |_, _| 0))
                .0
                .iter()
                .all(|&v| v == 0.0)
        );
    }

    #[test]
    fn a_bright_square_labels_the_cells_of_its_corners_and_nothing_else() {
        // A bright square from (100, 60) to (200, 140) on a dark 376 x 240
        // image: FAST fires near its four corners only.
        let source = image(376, 240, |x, y| {
            if (100..200).contains(&x) && (60..140).contains(&y) {
                220
            } else {
                30
            }
        });
        let labels = KeypointLabeller::new(20.0 / 255.0, 10)
            .labels(&source)
            .expect("labels");
        let cell_of = |x: usize, y: usize| {
            ((y * THUMBNAIL_HEIGHT / 240) / CELL) * CELLS_X + (x * THUMBNAIL_WIDTH / 376) / CELL
        };
        let corners = [
            cell_of(100, 60),
            cell_of(199, 60),
            cell_of(100, 139),
            cell_of(199, 139),
        ];
        for (cell, &label) in labels.iter().enumerate() {
            let near_corner = corners.iter().any(|&c| {
                let (cx, cy) = (c % CELLS_X, c / CELLS_X);
                let (x, y) = (cell % CELLS_X, cell / CELLS_X);
                cx.abs_diff(x) <= 1 && cy.abs_diff(y) <= 1
            });
            if !near_corner {
                assert_eq!(
                    usize::from(label),
                    DUSTBIN,
                    "cell {cell} far from the corners"
                );
            }
        }
        for corner in corners {
            let (cx, cy) = (corner % CELLS_X, corner / CELLS_X);
            let labelled = (0..labels.len()).any(|cell| {
                usize::from(labels[cell]) != DUSTBIN
                    && (cell % CELLS_X).abs_diff(cx) <= 1
                    && (cell / CELLS_X).abs_diff(cy) <= 1
            });
            assert!(labelled, "no keypoint near corner cell {corner}");
        }
        let flat = image(376, 240, |_, _| 128);
        let labels = KeypointLabeller::new(20.0 / 255.0, 10)
            .labels(&flat)
            .expect("labels");
        assert!(labels.iter().all(|&l| usize::from(l) == DUSTBIN));
    }

    /// Six random rectangles of random grey levels on a dark background
    /// (a corner in about a quarter of the cells), with their labels.
    fn rectangles(count: usize, seed: u64) -> Vec<(Thumbnail, KeypointLabels)> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let labeller = KeypointLabeller::new(20.0 / 255.0, 4);
        (0..count)
            .map(|_| {
                let boxes: Vec<(u32, u32, u32, u32, u8)> = (0..6)
                    .map(|_| {
                        let (x0, y0) = (rng.random_range(4..170u32), rng.random_range(4..110u32));
                        let (w, h) = (rng.random_range(12..60u32), rng.random_range(12..50u32));
                        (x0, y0, w, h, rng.random_range(90..250u8))
                    })
                    .collect();
                let source = image(192, 128, |x, y| {
                    boxes
                        .iter()
                        .rev()
                        .find(|(x0, y0, w, h, _)| {
                            (*x0..x0 + w).contains(&x) && (*y0..y0 + h).contains(&y)
                        })
                        .map_or(20, |b| b.4)
                });
                let labels = labeller.labels(&source).expect("labels");
                (Thumbnail::of(&source), labels)
            })
            .collect()
    }

    #[test]
    fn pretraining_beats_the_class_prior_on_unseen_images() {
        let training = rectangles(160, 1);
        let validation = rectangles(32, 2);
        let loss =
            |m: &KeypointEncoder, s: &[&(Thumbnail, KeypointLabels)], d: &Device| m.loss(s, d);
        let (trained, history) = fit_briefly(KeypointEncoder::new, &training, &validation, 3, loss);
        let prior = prior_cross_entropy(&training, &validation);
        println!("prior {prior}, trained {trained}, {history:?}");
        assert!(
            history[0].training_loss > history[7].training_loss,
            "{history:?}"
        );
        assert!(trained < 0.9 * prior, "trained {trained}, prior {prior}");
    }

    #[test]
    fn stereo_features_are_per_eye_means_then_maxima() {
        let device = Device::flex();
        let encoder = seeded(&device, 5, KeypointEncoder::new);
        let dark = Thumbnail(vec![0.1; THUMBNAIL_WIDTH * THUMBNAIL_HEIGHT]);
        let textured = Thumbnail(
            (0..THUMBNAIL_WIDTH * THUMBNAIL_HEIGHT)
                .map(|k| ((k * 37 % 11) as f32) / 10.0)
                .collect(),
        );
        let features = encoder.stereo_features(&[
            (dark.clone(), textured.clone()),
            (textured.clone(), dark.clone()),
        ]);
        assert_eq!(features.len(), 2);
        let c = ENCODER_CHANNELS;
        // The halves swap with the eyes.
        assert_eq!(features[0][..2 * c], features[1][2 * c..]);
        for eye in features[0].chunks_exact(2 * c) {
            for k in 0..c {
                assert!(eye[k] <= eye[c + k] + 1e-6, "mean above max");
                assert!(eye[k] >= 0.0, "ReLU features are non-negative");
            }
        }
        assert!(encoder.stereo_features(&[]).is_empty());
    }

    #[test]
    fn stereo_features_are_the_burn_encoders_means_and_maxima() {
        let device = Device::flex();
        let encoder = seeded(&device, 11, KeypointEncoder::new);
        let thumbnails: Vec<Thumbnail> = (0..4)
            .map(|seed| {
                Thumbnail(
                    (0..THUMBNAIL_WIDTH * THUMBNAIL_HEIGHT)
                        .map(|k| ((k * (31 + 6 * seed) % 97) as f32) / 96.0)
                        .collect(),
                )
            })
            .collect();
        let pairs = [
            (thumbnails[0].clone(), thumbnails[1].clone()),
            (thumbnails[2].clone(), thumbnails[3].clone()),
        ];
        let map = encoder.encode(thumbnails_tensor(thumbnails.iter(), &device));
        let [eyes, channels, rows, cols] = map.dims();
        let flat = map.reshape([eyes, channels, rows * cols]);
        let mean = flat.clone().mean_dim(2).reshape([eyes, channels]);
        let max = flat.max_dim(2).reshape([eyes, channels]);
        let expected = Tensor::cat(vec![mean, max], 1)
            .reshape([pairs.len() * KEYPOINT_FEATURE_DIM])
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 features");
        let features: Vec<f32> = encoder.stereo_features(&pairs).concat();
        assert_eq!(features.len(), expected.len());
        let largest = expected.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(largest > 0.01, "features all near zero: {largest}");
        for (k, (got, want)) in features.iter().zip(&expected).enumerate() {
            assert!(
                (got - want).abs() <= 1e-5 * largest.max(1.0),
                "feature {k}: {got} against burn's {want}"
            );
        }
    }

    #[test]
    fn initial_weights_are_the_ones_a_first_loss_draws() {
        let samples = rectangles(4, 1);
        let refs: Vec<_> = samples.iter().collect();
        assert_drawn_as_at_first_use(KeypointEncoder::new, |encoder, device| {
            encoder.loss(&refs, device);
        });
    }
}
