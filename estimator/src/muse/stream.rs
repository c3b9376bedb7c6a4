//! MUSE as a stream: one update per new frame, O(1) in the frames seen.
//!
//! With the interleaved token layout, frame `i`'s output depends on frames
//! `<= i` only, and Mamba is a recurrence: each block keeps its last three
//! convolution inputs and its scan state `h`. [`MuseStream`] holds those
//! states and runs the network token by token in plain `f32` loops over
//! the trained weights (copied out of the burn module once; the blocks are
//! compiled for AVX2 and FMA when the CPU has them), so an update
//! costs three tokens through the network instead of a whole window. It
//! gives the same Gaussians as [`super::predict::MuseEstimator::predict`]
//! on the window of the frames pushed so far.
//!
//! A stream is anchored at its first frame, as a window is; start a new one
//! every [`super::window::WINDOW_FRAMES`] frames (or sooner) to keep the
//! inputs in the range the model was trained on.

use super::flight::FrameRecord;
use super::inputs::standardised;
use super::mamba::{CONV_KERNEL, MambaBlock};
use super::model::{
    CovarianceBase, Decoder, Encoder, Muse, MuseConfig, Normalisation, TokenLayout,
};
use super::scan::kernel::{exp_nonpositive, with_best_simd};
use super::window::{AnchorFrame, SKIP_FEATURE_DIM, StreamInputs};
use crate::metrics::uncertainty::Gaussian6;
use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::Tensor;

/// Why a model cannot stream.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StreamError {
    /// The concatenated layout puts every frame's image token before any
    /// odometry token, so a new frame changes every earlier output.
    #[error(
        "only a model trained with the interleaved token layout can stream (this one is concatenated)"
    )]
    NeedsInterleavedLayout,
}

fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor.into_data().try_to_vec::<f32>().unwrap_or_default()
}

fn param_values<const D: usize>(param: &Param<Tensor<D>>) -> Vec<f32> {
    values(param.val())
}

/// A linear layer as plain weights: `y = x W + b`, `W` `[input][output]`.
#[derive(Debug, Clone)]
struct Dense {
    weight: Vec<f32>,
    bias: Vec<f32>,
    output: usize,
}

impl Dense {
    fn of(linear: &Linear) -> Self {
        let [_, output] = linear.weight.val().dims();
        let bias = linear
            .bias
            .as_ref()
            .map_or_else(|| vec![0.0; output], param_values);
        Self {
            weight: param_values(&linear.weight),
            bias,
            output,
        }
    }

    #[inline(always)]
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let mut y = self.bias.clone();
        for (row, &xi) in self.weight.chunks_exact(self.output).zip(x) {
            y.iter_mut().zip(row).for_each(|(yo, w)| *yo += xi * w);
        }
        y
    }
}

/// GELU as burn computes it, `x Phi(x)` with the exact error function.
fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x / std::f32::consts::SQRT_2))
}

/// The error function, Abramowitz and Stegun 7.1.26 refined: absolute error
/// below 1.5e-7.
fn erf(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    let magnitude = 1.0 - poly * (-x * x).exp();
    magnitude.copysign(x)
}

fn silu(x: f32) -> f32 {
    x / (1.0 + (-x).exp())
}

fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// `Linear -> GELU -> Linear`.
#[derive(Debug, Clone)]
struct Mlp {
    hidden: Dense,
    output: Dense,
}

impl Mlp {
    fn of(decoder: &Decoder) -> Self {
        Self {
            hidden: Dense::of(&decoder.hidden),
            output: Dense::of(&decoder.output),
        }
    }

    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let hidden: Vec<f32> = self.hidden.apply(x).into_iter().map(gelu).collect();
        self.output.apply(&hidden)
    }
}

/// A stream's encoder and projection.
#[derive(Debug, Clone)]
struct TokenEncoder {
    encode: Dense,
    project_hidden: Dense,
    project_output: Dense,
}

impl TokenEncoder {
    fn of(encoder: &Encoder) -> Self {
        Self {
            encode: Dense::of(&encoder.encode),
            project_hidden: Dense::of(&encoder.project_hidden),
            project_output: Dense::of(&encoder.project_output),
        }
    }

    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let encoded: Vec<f32> = self.encode.apply(x).into_iter().map(gelu).collect();
        let hidden: Vec<f32> = self
            .project_hidden
            .apply(&encoded)
            .into_iter()
            .map(gelu)
            .collect();
        self.project_output.apply(&hidden)
    }
}

/// RMSNorm weights.
#[derive(Debug, Clone)]
struct Norm {
    gamma: Vec<f32>,
    epsilon: f32,
}

impl Norm {
    fn of(norm: &burn::nn::RmsNorm) -> Self {
        Self {
            gamma: param_values(&norm.gamma),
            epsilon: norm.epsilon as f32,
        }
    }

    #[inline(always)]
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let mean_square = x.iter().map(|v| v * v).sum::<f32>() / x.len() as f32;
        let scale = 1.0 / (mean_square + self.epsilon).sqrt();
        x.iter()
            .zip(&self.gamma)
            .map(|(v, g)| v * scale * g)
            .collect()
    }
}

/// One Mamba block's weights.
#[derive(Debug, Clone)]
struct BlockWeights {
    norm: Norm,
    in_proj: Dense,
    /// `[kernel][inner]`.
    conv_weight: Vec<f32>,
    conv_bias: Vec<f32>,
    x_proj: Dense,
    dt_proj: Dense,
    /// `A = -exp(A_log)`, `[inner][state]`.
    a: Vec<f32>,
    d: Vec<f32>,
    out_proj: Dense,
    inner: usize,
    dt_rank: usize,
    state: usize,
}

impl BlockWeights {
    fn of(block: &MambaBlock) -> Self {
        Self {
            norm: Norm::of(&block.norm),
            in_proj: Dense::of(&block.in_proj),
            conv_weight: param_values(&block.conv_weight),
            conv_bias: param_values(&block.conv_bias),
            x_proj: Dense::of(&block.x_proj),
            dt_proj: Dense::of(&block.dt_proj),
            a: param_values(&block.a_log)
                .into_iter()
                .map(|v| -v.exp())
                .collect(),
            d: param_values(&block.d),
            out_proj: Dense::of(&block.out_proj),
            inner: block.inner,
            dt_rank: block.dt_rank,
            state: block.state,
        }
    }
}

/// One block's recurrent state.
#[derive(Debug, Clone)]
struct BlockState {
    /// The last `kernel - 1` convolution inputs, oldest first, `[kernel - 1][inner]`.
    conv: Vec<f32>,
    /// The scan state, `[inner][state]`.
    h: Vec<f32>,
}

impl BlockWeights {
    fn initial_state(&self) -> BlockState {
        BlockState {
            conv: vec![0.0; (CONV_KERNEL - 1) * self.inner],
            h: vec![0.0; self.inner * self.state],
        }
    }

    /// `x + mixer(RMSNorm(x))` for one token, advancing `state`.
    #[inline(always)]
    fn step(&self, state: &mut BlockState, x: &mut [f32]) {
        let inner = self.inner;
        let projected = self.in_proj.apply(&self.norm.apply(x));
        let (input, gate) = projected.split_at(inner);
        let mut convolved = self.conv_bias.clone();
        for (tap, weights) in self.conv_weight.chunks_exact(inner).enumerate() {
            let source = if tap + 1 == CONV_KERNEL {
                input
            } else {
                &state.conv[tap * inner..(tap + 1) * inner]
            };
            convolved
                .iter_mut()
                .zip(weights.iter().zip(source))
                .for_each(|(c, (w, v))| *c += w * v);
        }
        state.conv.copy_within(inner.., 0);
        let newest = (CONV_KERNEL - 2) * inner;
        state.conv[newest..].copy_from_slice(input);
        let activated: Vec<f32> = convolved.into_iter().map(silu).collect();
        let parameters = self.x_proj.apply(&activated);
        let (dt, rest) = parameters.split_at(self.dt_rank);
        let (b, c) = rest.split_at(self.state);
        let delta: Vec<f32> = self.dt_proj.apply(dt).into_iter().map(softplus).collect();
        let mut y = vec![0.0f32; inner];
        for channel in 0..inner {
            let h = &mut state.h[channel * self.state..(channel + 1) * self.state];
            let a = &self.a[channel * self.state..(channel + 1) * self.state];
            let (dt, u) = (delta[channel], activated[channel]);
            for n in 0..self.state {
                h[n] = exp_nonpositive(dt * a[n]) * h[n] + dt * b[n] * u;
            }
            let out = self.d[channel] * u + h.iter().zip(c).map(|(h, c)| h * c).sum::<f32>();
            y[channel] = out * silu(gate[channel]);
        }
        self.out_proj
            .apply(&y)
            .iter()
            .zip(x.iter_mut())
            .for_each(|(o, v)| *v += o);
    }
}

/// A MUSE model stepping frame by frame (module doc).
#[derive(Debug, Clone)]
pub struct MuseStream {
    image: Option<TokenEncoder>,
    imu: Option<TokenEncoder>,
    odometry: Option<TokenEncoder>,
    blocks: Vec<BlockWeights>,
    final_norm: Norm,
    mean: Option<(Mlp, Option<Mlp>)>,
    covariance: Mlp,
    normalisation: Normalisation,
    inputs: StreamInputs,
    covariance_base: CovarianceBase,
    states: Vec<BlockState>,
    anchor: Option<AnchorFrame>,
}

/// Runs one token through every block, advancing their states.
fn run_token(blocks: &[BlockWeights], states: &mut [BlockState], token: Vec<f32>) -> Vec<f32> {
    with_best_simd!(run_token_avx2, run_token_body, (blocks: &[BlockWeights], states: &mut [BlockState], token: Vec<f32>) -> Vec<f32>)
}

#[inline(always)]
fn run_token_body(blocks: &[BlockWeights], states: &mut [BlockState], token: Vec<f32>) -> Vec<f32> {
    let mut x = token;
    for (block, state) in blocks.iter().zip(states.iter_mut()) {
        block.step(state, &mut x);
    }
    x
}

impl MuseStream {
    /// A stream of `model`, which must use the interleaved layout.
    pub fn new(model: &Muse, config: &MuseConfig) -> Result<Self, StreamError> {
        if model.layout != TokenLayout::Interleaved {
            return Err(StreamError::NeedsInterleavedLayout);
        }
        let blocks: Vec<BlockWeights> = model.mamba.blocks.iter().map(BlockWeights::of).collect();
        Ok(Self {
            image: model.image.as_ref().map(TokenEncoder::of),
            imu: model.imu.as_ref().map(TokenEncoder::of),
            odometry: model.odometry.as_ref().map(TokenEncoder::of),
            states: blocks.iter().map(BlockWeights::initial_state).collect(),
            blocks,
            final_norm: Norm::of(&model.mamba.norm),
            mean: model
                .mean_head
                .as_ref()
                .map(|head| (Mlp::of(&head.decoder), head.skip.as_ref().map(Mlp::of))),
            covariance: Mlp::of(&model.covariance_head),
            normalisation: config.normalisation.clone(),
            inputs: config.spec.inputs,
            covariance_base: config.spec.covariance_base,
            anchor: None,
        })
    }

    /// Forgets every frame: the next frame pushed is the new anchor.
    pub fn reset(&mut self) {
        self.states = self
            .blocks
            .iter()
            .map(BlockWeights::initial_state)
            .collect();
        self.anchor = None;
    }

    /// Takes the next frame and returns the Gaussian over its error `xi`
    /// (`[rho; phi]`, m and rad, in the frame of the stream's first frame,
    /// as a window's).
    pub fn push(&mut self, frame: &FrameRecord) -> Gaussian6 {
        let vio = self
            .anchor
            .get_or_insert_with(|| AnchorFrame::of(frame))
            .vio(frame);
        let n = &self.normalisation;
        let odometry = standardised(&vio.odometry_features(), &n.odometry_mean, &n.odometry_std);
        let mut image_values = Vec::with_capacity(n.image_mean.len());
        self.inputs.push_image(frame, &mut image_values);
        let mut imu_values = Vec::with_capacity(n.imu_mean.len());
        self.inputs.push_imu(frame, &mut imu_values);
        let inputs = [
            (
                &self.image,
                standardised(&image_values, &n.image_mean, &n.image_std),
            ),
            (
                &self.imu,
                standardised(&imu_values, &n.imu_mean, &n.imu_std),
            ),
            (&self.odometry, odometry.clone()),
        ];
        let mut hidden = Vec::new();
        for (encoder, input) in inputs {
            if let Some(encoder) = encoder {
                hidden = run_token(&self.blocks, &mut self.states, encoder.apply(&input));
            }
        }
        let features = self.final_norm.apply(&hidden);
        let mean = match &self.mean {
            Some((decoder, skip)) => {
                let mut mean = decoder.apply(&features);
                if let Some(skip) = skip {
                    mean.iter_mut()
                        .zip(skip.apply(&odometry[..SKIP_FEATURE_DIM]))
                        .for_each(|(m, s)| *m += s);
                }
                mean
            }
            None => vec![0.0; 6],
        };
        n.physical_gaussian(
            &mean,
            &self.covariance.apply(&features),
            &n.covariance_factor(self.covariance_base, &vio.covariance),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::muse::inputs::fit_normalisation;
    use crate::muse::ldl::LDL_DIM;
    use crate::muse::mamba::MambaConfig;
    use crate::muse::model::{Modalities, ModelSpec, MuseMode};
    use crate::muse::predict::MuseEstimator;
    use crate::muse::synthetic::mis_scaled_flight;
    use crate::muse::window::{Window, cut_window};
    use burn::nn::Initializer;

    const INPUTS: StreamInputs = StreamInputs::PRETRAINED;

    fn config(mode: MuseMode, layout: TokenLayout, window: &Window) -> MuseConfig {
        let spec = ModelSpec {
            mode,
            layout,
            modalities: Modalities::ALL,
            inputs: INPUTS,
            covariance_base: CovarianceBase::Free,
        };
        let normalisation = fit_normalisation(std::slice::from_ref(window), INPUTS);
        MuseConfig::paper(spec, normalisation, "test".into())
    }
    use burn::tensor::Device;

    #[test]
    fn streaming_gives_the_window_prediction_frame_by_frame() {
        let flight = mis_scaled_flight("stream", 60, 0.05, 0.002, 3);
        let window = cut_window(&flight, 5, 40, INPUTS);
        let mut config = config(MuseMode::NonZeroMean, TokenLayout::Interleaved, &window);
        config.mamba = MambaConfig {
            width: 32,
            blocks: 2,
            state: 8,
            expand: 2,
        };
        config.image_dim = 24;
        config.imu_dim = 24;
        config.odometry_dim = 24;
        let device = Device::flex();
        device.seed(9);
        let mut model = config.init(&device);
        // Random final layers, so that the check is not of zeros.
        let random = |input: usize, output: usize| {
            burn::nn::LinearConfig::new(input, output)
                .with_initializer(Initializer::Normal {
                    mean: 0.0,
                    std: 0.3,
                })
                .init(&device)
        };
        model.covariance_head.output = random(32, LDL_DIM);
        if let Some(head) = model.mean_head.as_mut() {
            head.decoder.output = random(32, 6);
            if let Some(skip) = head.skip.as_mut() {
                skip.output = random(6, 6);
            }
        }
        for base in [CovarianceBase::Free, CovarianceBase::Filter] {
            config.spec.covariance_base = base;
            let mut stream = MuseStream::new(&model, &config).expect("interleaved");
            let estimator = MuseEstimator::new(model.clone(), config.clone());
            let batch = estimator.predict(&window);
            let mut worst = 0.0f64;
            for (i, expected) in batch.iter().enumerate() {
                let streamed = stream.push(&flight.frames[5 + i]);
                let mean_error =
                    (streamed.mean - expected.mean).norm() / expected.mean.norm().max(1e-9);
                let covariance_error =
                    (streamed.covariance - expected.covariance).norm() / expected.covariance.norm();
                worst = worst.max(mean_error).max(covariance_error);
            }
            assert!(batch.len() == 40 && batch[10].mean.norm() > 0.0);
            assert!(
                worst < 1e-3,
                "{base:?}: worst relative difference stream vs window {worst:e}"
            );
        }
    }

    #[test]
    fn concatenated_layout_cannot_stream() {
        let flight = mis_scaled_flight("stream", 20, 0.05, 0.002, 3);
        let window = cut_window(&flight, 0, 10, INPUTS);
        let config = config(MuseMode::ZeroMean, TokenLayout::Concatenated, &window);
        let model = config.init(&Device::flex());
        assert_eq!(
            MuseStream::new(&model, &config).err(),
            Some(StreamError::NeedsInterleavedLayout)
        );
    }
}
