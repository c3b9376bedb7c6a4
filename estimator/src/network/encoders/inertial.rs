//! The IMU encoder: a RoNIN-style ResNet1D (Herath et al. 2020), pretrained
//! here to regress the body's velocity from a window of IMU samples, then
//! frozen. RoNIN's weights cannot be downloaded (and were trained on people
//! walking with phones), so the network is trained on generated flights.
//!
//! Input: the [`INERTIAL_WINDOW_SAMPLES`] samples of the last
//! [`INERTIAL_WINDOW_NS`] before a time (resampled like `resample_imu` of
//! [`crate::records::flight`], gaps as zeros with validity 0), channels
//! gyro / [`GYRO_SCALE`], accelerometer / [`ACCEL_SCALE`] and validity.
//! Network: a stride-2 7-tap stem, three basic residual blocks (32, 64, 128
//! channels; the last two halve the length), each convolution followed by
//! group normalisation (in place of RoNIN's batch norm, so that training
//! and inference compute the same function), global average pooling to
//! [`INERTIAL_FEATURE_DIM`] features, and a linear velocity head. Target:
//! `v_body = R_wb^T v_world` at the window's end, m/s. MUSE takes the
//! pooled features of the frozen network.

use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

use crate::records::flight::IMU_CHANNELS;

/// Samples per window (1 s at 200 Hz, as RoNIN's windows).
pub const INERTIAL_WINDOW_SAMPLES: usize = 200;
/// Span of a window, ns.
pub const INERTIAL_WINDOW_NS: i64 = 1_000_000_000;
/// Features the frozen encoder gives MUSE per frame.
pub const INERTIAL_FEATURE_DIM: usize = 128;
/// Gyro input scale, rad/s.
pub const GYRO_SCALE: f32 = 1.0;
/// Accelerometer input scale, m/s^2 (one g).
pub const ACCEL_SCALE: f32 = 9.81;

/// One window of IMU samples, `[INERTIAL_WINDOW_SAMPLES][IMU_CHANNELS]`
/// (gyro rad/s, accelerometer m/s^2, validity), unscaled.
pub type ImuWindow = Vec<[f32; IMU_CHANNELS]>;

/// A pretraining sample: a window and the body velocity at its end, m/s.
pub type VelocitySample = (ImuWindow, [f32; 3]);

/// Group-normalisation groups of every layer.
const GROUPS: usize = 8;

/// `conv -> GN -> ReLU -> conv -> GN`, plus the input (through a strided
/// 1x1 convolution when the shape changes), then ReLU.
#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv1d,
    norm1: GroupNorm,
    conv2: Conv1d,
    norm2: GroupNorm,
    shortcut: Option<Conv1d>,
}

fn conv(input: usize, output: usize, kernel: usize, stride: usize, device: &Device) -> Conv1d {
    Conv1dConfig::new(input, output, kernel)
        .with_stride(stride)
        .with_padding(PaddingConfig1d::Explicit(kernel / 2, kernel / 2))
        .init(device)
}

fn norm(channels: usize, device: &Device) -> GroupNorm {
    GroupNormConfig::new(GROUPS, channels).init(device)
}

impl BasicBlock {
    fn new(input: usize, output: usize, stride: usize, device: &Device) -> Self {
        Self {
            conv1: conv(input, output, 3, stride, device),
            norm1: norm(output, device),
            conv2: conv(output, output, 3, 1, device),
            norm2: norm(output, device),
            shortcut: (input != output || stride != 1)
                .then(|| conv(input, output, 1, stride, device)),
        }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let y = relu(self.norm1.forward(self.conv1.forward(x.clone())));
        let y = self.norm2.forward(self.conv2.forward(y));
        let identity = match &self.shortcut {
            Some(shortcut) => shortcut.forward(x),
            None => x,
        };
        relu(y + identity)
    }
}

/// The ResNet1D and its velocity head.
#[derive(Module, Debug)]
pub struct InertialEncoder {
    stem: Conv1d,
    stem_norm: GroupNorm,
    blocks: Vec<BasicBlock>,
    velocity: Linear,
}

impl InertialEncoder {
    /// A randomly initialised network on `device`.
    pub fn new(device: &Device) -> Self {
        Self {
            stem: conv(IMU_CHANNELS, 32, 7, 2, device),
            stem_norm: norm(32, device),
            blocks: vec![
                BasicBlock::new(32, 32, 1, device),
                BasicBlock::new(32, 64, 2, device),
                BasicBlock::new(64, INERTIAL_FEATURE_DIM, 2, device),
            ],
            velocity: LinearConfig::new(INERTIAL_FEATURE_DIM, 3).init(device),
        }
    }

    /// Pooled features `[batch, 128]` of windows `[batch, 7, 200]` (scaled).
    pub fn encode(&self, windows: Tensor<3>) -> Tensor<2> {
        let mut x = relu(self.stem_norm.forward(self.stem.forward(windows)));
        for block in &self.blocks {
            x = block.forward(x);
        }
        let [batch, channels, _] = x.dims();
        x.mean_dim(2).reshape([batch, channels])
    }

    /// Mean squared velocity error, (m/s)^2 per component, of `samples`.
    pub fn loss(&self, samples: &[&VelocitySample], device: &Device) -> Tensor<1> {
        let windows = windows_tensor(samples.iter().map(|s| &s.0), device);
        let predicted = self.velocity.forward(self.encode(windows));
        let targets: Vec<f32> = samples.iter().flat_map(|s| s.1).collect();
        let targets = Tensor::<2>::from_data(TensorData::new(targets, [samples.len(), 3]), device);
        (predicted - targets).powi_scalar(2).mean().reshape([1])
    }

    /// The frozen encoder's [`INERTIAL_FEATURE_DIM`] features of each window.
    pub fn features(
        &self,
        windows: &[ImuWindow],
        device: &Device,
    ) -> Vec<[f32; INERTIAL_FEATURE_DIM]> {
        if windows.is_empty() {
            return Vec::new();
        }
        let values = self
            .encode(windows_tensor(windows.iter(), device))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        values
            .chunks_exact(INERTIAL_FEATURE_DIM)
            .map(|row| std::array::from_fn(|k| row[k]))
            .collect()
    }
}

/// Windows as the network input `[n, 7, 200]`: channel-major, scaled.
fn windows_tensor<'a>(windows: impl Iterator<Item = &'a ImuWindow>, device: &Device) -> Tensor<3> {
    let scales = [
        GYRO_SCALE,
        GYRO_SCALE,
        GYRO_SCALE,
        ACCEL_SCALE,
        ACCEL_SCALE,
        ACCEL_SCALE,
        1.0,
    ];
    let mut values = Vec::new();
    let mut count = 0;
    for window in windows {
        for (channel, scale) in scales.iter().enumerate() {
            values.extend(window.iter().map(|sample| sample[channel] / scale));
        }
        count += 1;
    }
    Tensor::from_data(
        TensorData::new(values, [count, IMU_CHANNELS, INERTIAL_WINDOW_SAMPLES]),
        device,
    )
}

/// The mean squared error of predicting `evaluated`'s velocities by the mean
/// velocity of `fitted`, (m/s)^2 per component: the bar a network that reads
/// the IMU has to beat.
pub fn mean_velocity_error(fitted: &[VelocitySample], evaluated: &[VelocitySample]) -> f64 {
    let n = fitted.len().max(1) as f64;
    let mean: [f64; 3] =
        std::array::from_fn(|k| fitted.iter().map(|s| f64::from(s.1[k])).sum::<f64>() / n);
    let sum: f64 = evaluated
        .iter()
        .map(|s| {
            (0..3)
                .map(|k| (f64::from(s.1[k]) - mean[k]).powi(2))
                .sum::<f64>()
        })
        .sum();
    sum / (3 * evaluated.len()).max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compute::{assert_drawn_as_at_first_use, seeded};
    use crate::network::encoders::pretrain::fit_briefly;
    use rand::{RngExt, SeedableRng};

    /// Windows whose accelerometer x channel ramps with slope `a` (m/s^2
    /// per window) and a target velocity `2 a`: learnable from the input.
    fn ramps(count: usize, seed: u64) -> Vec<VelocitySample> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                let a: f32 = rng.random_range(-2.0..2.0);
                let window = (0..INERTIAL_WINDOW_SAMPLES)
                    .map(|k| {
                        let s = k as f32 / INERTIAL_WINDOW_SAMPLES as f32;
                        let noise: f32 = rng.random_range(-0.1..0.1);
                        [0.0, 0.0, noise, a * s * 5.0, 0.0, 9.81, 1.0]
                    })
                    .collect();
                (window, [2.0 * a, 0.0, 0.0])
            })
            .collect()
    }

    #[test]
    fn pretraining_regresses_velocity_better_than_the_mean() {
        let training = ramps(128, 1);
        let validation = ramps(32, 2);
        let loss = |m: &InertialEncoder, s: &[&VelocitySample], d: &Device| m.loss(s, d);
        let (trained, _) = fit_briefly(InertialEncoder::new, &training, &validation, 4, loss);
        let baseline = mean_velocity_error(&training, &validation);
        assert!(
            trained < 0.2 * baseline,
            "trained {trained}, mean {baseline}"
        );
    }

    #[test]
    fn features_are_one_row_per_window_and_deterministic() {
        let device = Device::flex();
        let encoder = seeded(&device, 6, InertialEncoder::new);
        let windows: Vec<ImuWindow> = ramps(3, 9).into_iter().map(|s| s.0).collect();
        let first = encoder.features(&windows, &device);
        let one = encoder.features(&windows[1..2], &device);
        assert_eq!(first.len(), 3);
        for (a, b) in first[1].iter().zip(&one[0]) {
            assert!(
                (a - b).abs() < 1e-5,
                "batching changed a feature: {a} vs {b}"
            );
        }
        assert!(first[0] != first[2], "different windows, same features");
        assert!(encoder.features(&[], &device).is_empty());
    }

    #[test]
    fn initial_weights_are_the_ones_a_first_loss_draws() {
        let samples = ramps(4, 1);
        let refs: Vec<_> = samples.iter().collect();
        assert_drawn_as_at_first_use(InertialEncoder::new, |encoder, device| {
            encoder.loss(&refs, device);
        });
    }
}
