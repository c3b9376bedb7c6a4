//! MUSE's network in plain `f32` loops on one core: the stream's update,
//! one frame at a time, and a whole window on the CPU.
//!
//! [`PlainMuse`] holds the trained weights (copied out of the burn module
//! once) and runs them in loops compiled for the widest [`muse_core::simd`]
//! level the CPU has. Products accumulate with `mul_add`, one instruction
//! in the FMA builds (a library call on a CPU without FMA, several times
//! slower), and the hot paths are loops, not closures: a closure is
//! compiled on its own, without the caller's AVX2 and FMA. Tokens go
//! through each layer three at a time: a token's projections do not
//! depend on the tokens beside it in the same block, only its
//! convolution and scan do, so each weight is read once for three tokens.
//! The scan state is kept state-major (`[state][inner]`, as the window
//! kernel's forward), so its loops run over the 256 channels and
//! vectorise, as do the activations (built on the scan kernel's
//! `exp_nonpositive`, with no library call).
//!
//! On a window it gives burn's forward pass ([`Muse::forward`]) to float
//! rounding (a test checks 1e-5 in each layout, mode and a choice of
//! modalities), without burn's per-op tensors, and the last block computes
//! only the tokens whose outputs are read: in the concatenated layout the
//! odometry tokens, a third of them. [`crate::inference::predict::MuseEstimator`]
//! runs it for every window on the CPU.

use crate::kernels::scan::kernel::{exp_nonpositive, lane_dot, sigmoid, softplus, transpose};
use crate::network::mamba::{CONV_KERNEL, MambaBlock};
use crate::network::model::{Decoder, Encoder, Muse, TokenLayout};
use crate::records::window::SKIP_FEATURE_DIM;
use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::Tensor;
use muse_core::simd::{Simd, with_simd};
use std::ops::Range;

/// A tensor's values, row-major.
pub(crate) fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor.into_data().try_to_vec::<f32>().unwrap_or_default()
}

fn param_values<const D: usize>(param: &Param<Tensor<D>>) -> Vec<f32> {
    values(param.val())
}

/// The column blocks [`Dense::apply_each`] cuts a layer's outputs into,
/// widest first.
const BLOCK_WIDTHS: [usize; 4] = [64, 16, 8, 1];

/// A linear layer as plain weights: `y = x W + b`.
#[derive(Debug, Clone)]
struct Dense {
    /// `W` (`[input][output]`) packed block by block: for each of the
    /// column blocks [`Self::apply_each`] cuts the outputs into, left to
    /// right, its rows one after another (`[input][width]`). The block of
    /// columns `start..start + width` thus begins at `start * inputs` and
    /// is read front to back, where the rows of `W` would be read a few
    /// hundred bytes each with the whole row's stride between them.
    panels: Vec<f32>,
    bias: Vec<f32>,
    inputs: usize,
    output: usize,
}

impl Dense {
    fn of(linear: &Linear) -> Self {
        let [_, output] = linear.weight.val().dims();
        Self::of_columns(linear, 0..output)
    }

    /// The outputs `columns` of `linear` alone.
    fn of_columns(linear: &Linear, columns: Range<usize>) -> Self {
        let [_, output] = linear.weight.val().dims();
        let bias = linear
            .bias
            .as_ref()
            .map_or_else(|| vec![0.0; output], param_values);
        let weight: Vec<f32> = param_values(&linear.weight)
            .chunks_exact(output)
            .flat_map(|row| &row[columns.clone()])
            .copied()
            .collect();
        Self::new(&weight, bias[columns].to_vec())
    }

    /// The layer of `weight` (`[input][output]`, row-major) and `bias`
    /// (`[output]`).
    fn new(weight: &[f32], bias: Vec<f32>) -> Self {
        let output = bias.len();
        let inputs = weight.len() / output.max(1);
        let mut panels = Vec::with_capacity(weight.len());
        let mut start = 0;
        while start < output {
            let width = BLOCK_WIDTHS
                .into_iter()
                .find(|&width| width <= output - start)
                .unwrap_or(1);
            for row in weight.chunks_exact(output) {
                panels.extend_from_slice(&row[start..start + width]);
            }
            start += width;
        }
        Self {
            panels,
            bias,
            inputs,
            output,
        }
    }

    #[inline(always)]
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let [y] = self.apply_each([x]);
        y
    }

    /// [`Self::apply`] of each of `N` inputs, reading each weight once for
    /// all of them: the outputs go in column blocks whose `N` running sums
    /// stay in registers down all the rows ([`Self::accumulate_block`]),
    /// so that nothing but the weights and the inputs is loaded in the
    /// inner loop. Blocks of 64 columns (four AVX-512 registers an input,
    /// three inputs' 12 of the 32), then 16 and 8 for what is left (an
    /// AVX-512 and an AVX register), then single columns: the
    /// [`BLOCK_WIDTHS`] the weights are packed in. Each output sums its
    /// bias and then the rows in order, one fused multiply-add each.
    #[inline(always)]
    fn apply_each<const N: usize>(&self, xs: [&[f32]; N]) -> [Vec<f32>; N] {
        let mut ys: [Vec<f32>; N] = std::array::from_fn(|_| self.bias.clone());
        let done = self.accumulate_blocks::<N, { BLOCK_WIDTHS[0] }>(&xs, 0, &mut ys);
        let done = self.accumulate_blocks::<N, { BLOCK_WIDTHS[1] }>(&xs, done, &mut ys);
        let done = self.accumulate_blocks::<N, { BLOCK_WIDTHS[2] }>(&xs, done, &mut ys);
        self.accumulate_blocks::<N, { BLOCK_WIDTHS[3] }>(&xs, done, &mut ys);
        ys
    }

    /// [`Self::accumulate_block`] over as many blocks of `WIDTH` columns as
    /// fit from column `from`; returns the first column left.
    #[inline(always)]
    fn accumulate_blocks<const N: usize, const WIDTH: usize>(
        &self,
        xs: &[&[f32]; N],
        from: usize,
        ys: &mut [Vec<f32>; N],
    ) -> usize {
        let end = from + (self.output - from) / WIDTH * WIDTH;
        for start in (from..end).step_by(WIDTH) {
            self.accumulate_block::<N, WIDTH>(xs, start, ys);
        }
        end
    }

    /// Adds `xs[n] W[:, start..start + WIDTH]` to `ys[n]` over the same
    /// columns, for every input `n`.
    #[inline(always)]
    fn accumulate_block<const N: usize, const WIDTH: usize>(
        &self,
        xs: &[&[f32]; N],
        start: usize,
        ys: &mut [Vec<f32>; N],
    ) {
        let mut sums = [[0.0f32; WIDTH]; N];
        for (sum, y) in sums.iter_mut().zip(ys.iter()) {
            sum.copy_from_slice(&y[start..start + WIDTH]);
        }
        let panel = &self.panels[start * self.inputs..(start + WIDTH) * self.inputs];
        let (rows, _) = panel.as_chunks::<WIDTH>();
        for (k, weights) in rows.iter().enumerate() {
            for (sum, x) in sums.iter_mut().zip(xs) {
                let xk = x[k];
                for (s, w) in sum.iter_mut().zip(weights) {
                    *s = xk.mul_add(*w, *s);
                }
            }
        }
        for (sum, y) in sums.iter().zip(ys.iter_mut()) {
            y[start..start + WIDTH].copy_from_slice(sum);
        }
    }

    /// [`Self::apply`] of each of `xs`, three at a time (each output's
    /// sum is the same whatever the grouping).
    #[inline(always)]
    fn apply_all(&self, xs: &[&[f32]]) -> Vec<Vec<f32>> {
        let mut ys = Vec::with_capacity(xs.len());
        let mut groups = xs.chunks_exact(3);
        for group in &mut groups {
            ys.extend(self.apply_each([group[0], group[1], group[2]]));
        }
        match *groups.remainder() {
            [a] => ys.extend(self.apply_each([a])),
            [a, b] => ys.extend(self.apply_each([a, b])),
            _ => {}
        }
        ys
    }
}

/// [`gelu`] of each value (a loop, not a closure: see [`BlockWeights::step`]).
#[inline(always)]
fn gelu_in_place(values: &mut [f32]) {
    for v in values {
        *v = gelu(*v);
    }
}

/// GELU as burn computes it, `x Phi(x)` with the exact error function.
fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x / std::f32::consts::SQRT_2))
}

/// The error function, Abramowitz and Stegun 7.1.26 refined: absolute error
/// below 1.5e-7.
#[inline(always)]
fn erf(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    let magnitude = 1.0 - poly * exp_nonpositive(-x * x);
    magnitude.copysign(x)
}

#[inline(always)]
fn silu(x: f32) -> f32 {
    x * sigmoid(x)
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

    #[inline(always)]
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let mut hidden = self.hidden.apply(x);
        gelu_in_place(&mut hidden);
        self.output.apply(&hidden)
    }
}

/// A modality's encoder and projection.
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

    #[inline(always)]
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let mut encoded = self.encode.apply(x);
        gelu_in_place(&mut encoded);
        let mut hidden = self.project_hidden.apply(&encoded);
        gelu_in_place(&mut hidden);
        self.project_output.apply(&hidden)
    }

    /// [`Self::apply`] of each of `xs`, each layer three tokens at a time.
    #[inline(always)]
    fn apply_all(&self, xs: &[&[f32]]) -> Vec<Vec<f32>> {
        let mut encoded = self.encode.apply_all(xs);
        for values in &mut encoded {
            gelu_in_place(values);
        }
        let mut hidden = self.project_hidden.apply_all(&slices(&encoded));
        for values in &mut hidden {
            gelu_in_place(values);
        }
        self.project_output.apply_all(&slices(&hidden))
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
        // In 16 partial sums: one running sum was a chain of 128 dependent
        // additions, 0.2 us a norm and 13 norms an update.
        let sum_of_squares = lane_dot(x, x);
        let scale = 1.0 / (sum_of_squares / x.len() as f32 + self.epsilon).sqrt();
        let mut normed = self.gamma.clone();
        for (n, v) in normed.iter_mut().zip(x) {
            *n *= v * scale;
        }
        normed
    }
}

/// One Mamba block's weights.
#[derive(Debug, Clone)]
struct BlockWeights {
    norm: Norm,
    /// `in_proj`'s outputs for `x` (the first `inner`) and for the gate `z`.
    in_proj_x: Dense,
    in_proj_z: Dense,
    /// `[kernel][inner]`.
    conv_weight: Vec<f32>,
    conv_bias: Vec<f32>,
    x_proj: Dense,
    dt_proj: Dense,
    /// `A = -exp(A_log)`, state-major: `[state][inner]`.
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
            in_proj_x: Dense::of_columns(&block.in_proj, 0..block.inner),
            in_proj_z: Dense::of_columns(&block.in_proj, block.inner..2 * block.inner),
            conv_weight: param_values(&block.conv_weight),
            conv_bias: param_values(&block.conv_bias),
            x_proj: Dense::of(&block.x_proj),
            dt_proj: Dense::of(&block.dt_proj),
            a: transpose(&param_values(&block.a_log), block.state)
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
pub(crate) struct BlockState {
    /// The last `kernel - 1` convolution inputs, oldest first, `[kernel - 1][inner]`.
    conv: Vec<f32>,
    /// The scan state, `[state][inner]`.
    h: Vec<f32>,
}

impl BlockWeights {
    fn initial_state(&self) -> BlockState {
        BlockState {
            conv: vec![0.0; (CONV_KERNEL - 1) * self.inner],
            h: vec![0.0; self.inner * self.state],
        }
    }

    /// `x + mixer(RMSNorm(x))` for each of `tokens`, in order, advancing
    /// `state` over them; keeps the outputs of the tokens from
    /// `first_output` on. The tokens before it only advance the state,
    /// through their `x`, `delta` and `B`: after the last block nothing
    /// reads them, and their gates and output projection would be two
    /// fifths of its products.
    #[inline(always)]
    fn step(&self, state: &mut BlockState, tokens: &mut Vec<Vec<f32>>, first_output: usize) {
        let mut normed = Vec::with_capacity(tokens.len());
        for x in tokens.iter() {
            normed.push(self.norm.apply(x));
        }
        let first_output = first_output.min(tokens.len());
        let projected = self.in_proj_x.apply_all(&slices(&normed));
        let gates = self.in_proj_z.apply_all(&slices(&normed[first_output..]));
        // Loops rather than closures: a closure's fold can be compiled on
        // its own, without the caller's AVX2.
        let mut activated = Vec::with_capacity(tokens.len());
        for p in &projected {
            let mut convolved = self.convolve(state, p);
            for v in &mut convolved {
                *v = silu(*v);
            }
            activated.push(convolved);
        }
        let parameters = self.x_proj.apply_all(&slices(&activated));
        let dts: Vec<&[f32]> = parameters.iter().map(|p| &p[..self.dt_rank]).collect();
        let mut deltas = self.dt_proj.apply_all(&dts);
        for delta in &mut deltas {
            for dt in delta.iter_mut() {
                *dt = softplus(*dt);
            }
        }
        let mut gated = Vec::with_capacity(gates.len());
        for t in 0..tokens.len() {
            let (b, c) = parameters[t][self.dt_rank..].split_at(self.state);
            let mut y = self.scan(state, &deltas[t], &activated[t], b, c);
            if t >= first_output {
                for (y, z) in y.iter_mut().zip(&gates[t - first_output]) {
                    *y *= silu(*z);
                }
                gated.push(y);
            }
        }
        tokens.drain(..first_output);
        for (x, out) in tokens
            .iter_mut()
            .zip(self.out_proj.apply_all(&slices(&gated)))
        {
            for (v, o) in x.iter_mut().zip(out) {
                *v += o;
            }
        }
    }

    /// The causal depthwise convolution of the next input, which it pushes
    /// into `state`.
    #[inline(always)]
    fn convolve(&self, state: &mut BlockState, input: &[f32]) -> Vec<f32> {
        let inner = self.inner;
        let mut convolved = self.conv_bias.clone();
        for (tap, weights) in self.conv_weight.chunks_exact(inner).enumerate() {
            let source = if tap + 1 == CONV_KERNEL {
                input
            } else {
                &state.conv[tap * inner..(tap + 1) * inner]
            };
            for (c, (w, v)) in convolved.iter_mut().zip(weights.iter().zip(source)) {
                *c = w.mul_add(*v, *c);
            }
        }
        state.conv.copy_within(inner.., 0);
        let newest = (CONV_KERNEL - 2) * inner;
        state.conv[newest..].copy_from_slice(input);
        convolved
    }

    /// One scan step, `h = exp(delta A) h + delta B u`, `y = C h + D u`
    /// (before the gate), advancing `state`.
    #[inline(always)]
    fn scan(
        &self,
        state: &mut BlockState,
        delta: &[f32],
        u: &[f32],
        b: &[f32],
        c: &[f32],
    ) -> Vec<f32> {
        let inner = self.inner;
        let mut y = self.d.clone();
        let mut delta_u = delta.to_vec();
        for ((y, du), u) in y.iter_mut().zip(delta_u.iter_mut()).zip(u) {
            *y *= u;
            *du *= u;
        }
        let rows = state
            .h
            .chunks_exact_mut(inner)
            .zip(self.a.chunks_exact(inner));
        for ((h, a), (&b, &c)) in rows.zip(b.iter().zip(c)) {
            for (((h, a), (dt, du)), y) in h
                .iter_mut()
                .zip(a)
                .zip(delta.iter().zip(&delta_u))
                .zip(y.iter_mut())
            {
                *h = exp_nonpositive(dt * a).mul_add(*h, b * du);
                *y = c.mul_add(*h, *y);
            }
        }
        y
    }
}

fn slices(vectors: &[Vec<f32>]) -> Vec<&[f32]> {
    vectors.iter().map(Vec::as_slice).collect()
}

/// MUSE's network as plain weights (module doc).
#[derive(Debug, Clone)]
pub struct PlainMuse {
    image: Option<TokenEncoder>,
    imu: Option<TokenEncoder>,
    odometry: Option<TokenEncoder>,
    blocks: Vec<BlockWeights>,
    final_norm: Norm,
    mean: Option<(Mlp, Option<Mlp>)>,
    covariance: Mlp,
    layout: TokenLayout,
}

/// The network's outputs in standardised units, frame after frame: the
/// mean, `[frames][6]` (zeros in zero-mean mode), and the LDL values,
/// `[frames][LDL_DIM]`, as [`crate::network::model::MuseOutput`] holds them.
#[derive(Debug, Clone, PartialEq)]
pub struct PlainOutput {
    /// `[frames][6]`.
    pub mean: Vec<f32>,
    /// `[frames][LDL_DIM]`.
    pub ldl: Vec<f32>,
}

impl PlainMuse {
    /// The weights of `model`, copied out.
    pub fn of(model: &Muse) -> Self {
        Self {
            image: model.image.as_ref().map(TokenEncoder::of),
            imu: model.imu.as_ref().map(TokenEncoder::of),
            odometry: model.odometry.as_ref().map(TokenEncoder::of),
            blocks: model.mamba.blocks.iter().map(BlockWeights::of).collect(),
            final_norm: Norm::of(&model.mamba.norm),
            mean: model
                .mean_head
                .as_ref()
                .map(|head| (Mlp::of(&head.decoder), head.skip.as_ref().map(Mlp::of))),
            covariance: Mlp::of(&model.covariance_head),
            layout: model.layout,
        }
    }

    /// Every block's state before the first token.
    pub(crate) fn initial_states(&self) -> Vec<BlockState> {
        self.blocks
            .iter()
            .map(BlockWeights::initial_state)
            .collect()
    }

    /// The network on one frame's standardised inputs (image, IMU,
    /// odometry; those of a modality the model does not use are ignored),
    /// advancing `states`: the interleaved layout's step.
    pub(crate) fn frame(&self, states: &mut [BlockState], inputs: &[Vec<f32>; 3]) -> PlainOutput {
        let network = self;
        with_simd!(Simd::best(), frame_body, (network: &PlainMuse, states: &mut [BlockState], inputs: &[Vec<f32>; 3]) -> PlainOutput)
    }

    /// The network on a window of `frames` frames of standardised inputs,
    /// each frame-major (`[frames][dim]`, as the rows of a
    /// [`crate::network::model::MuseInput`] element), in the model's layout.
    ///
    /// # Panics
    /// When an input used by the model is shorter than `frames` rows.
    pub fn window(
        &self,
        image: &[f32],
        imu: &[f32],
        odometry: &[f32],
        frames: usize,
    ) -> PlainOutput {
        let network = self;
        with_simd!(Simd::best(), window_body, (network: &PlainMuse, image: &[f32], imu: &[f32], odometry: &[f32], frames: usize) -> PlainOutput)
    }

    /// The heads on the last block's outputs, one a frame, each with its
    /// frame's standardised odometry features (for the skip connection).
    #[inline(always)]
    fn decode<'a>(
        &self,
        hidden: &[Vec<f32>],
        odometry: impl Iterator<Item = &'a [f32]>,
    ) -> PlainOutput {
        let mut output = PlainOutput {
            mean: Vec::with_capacity(6 * hidden.len()),
            ldl: Vec::new(),
        };
        for (hidden, odometry) in hidden.iter().zip(odometry) {
            let features = self.final_norm.apply(hidden);
            match &self.mean {
                Some((decoder, skip)) => {
                    let mut mean = decoder.apply(&features);
                    if let Some(skip) = skip {
                        for (m, s) in mean
                            .iter_mut()
                            .zip(skip.apply(&odometry[..SKIP_FEATURE_DIM]))
                        {
                            *m += s;
                        }
                    }
                    output.mean.extend(mean);
                }
                None => output.mean.extend([0.0; 6]),
            }
            output.ldl.extend(self.covariance.apply(&features));
        }
        output
    }
}

#[inline(always)]
fn frame_body(
    network: &PlainMuse,
    states: &mut [BlockState],
    inputs: &[Vec<f32>; 3],
) -> PlainOutput {
    let encoders = [&network.image, &network.imu, &network.odometry];
    let mut tokens = Vec::with_capacity(encoders.len());
    for (encoder, input) in encoders.into_iter().zip(inputs) {
        if let Some(encoder) = encoder {
            tokens.push(encoder.apply(input));
        }
    }
    let last = tokens.len().saturating_sub(1);
    let hidden = run_tokens(&network.blocks, states, tokens, last);
    network.decode(&hidden, std::iter::once(inputs[2].as_slice()))
}

#[inline(always)]
fn window_body(
    network: &PlainMuse,
    image: &[f32],
    imu: &[f32],
    odometry: &[f32],
    frames: usize,
) -> PlainOutput {
    let odometry_rows = rows(odometry, frames);
    let mut streams = Vec::with_capacity(3);
    for (encoder, input) in [
        (&network.image, image),
        (&network.imu, imu),
        (&network.odometry, odometry),
    ] {
        if let Some(encoder) = encoder {
            streams.push(encoder.apply_all(&rows(input, frames)));
        }
    }
    let count = streams.len();
    // Each frame's output is read at its last token, as burn's forward
    // reads it: in the concatenated layout the last stream's tokens, which
    // come last, so the last block computes those only.
    let (tokens, first_output) = match network.layout {
        TokenLayout::Concatenated => (
            streams.into_iter().flatten().collect(),
            (count - 1) * frames,
        ),
        TokenLayout::Interleaved => {
            let mut tokens = Vec::with_capacity(count * frames);
            let mut streams: Vec<_> = streams.into_iter().map(Vec::into_iter).collect();
            for _ in 0..frames {
                for stream in &mut streams {
                    tokens.extend(stream.next());
                }
            }
            (tokens, 0)
        }
    };
    let mut states = network.initial_states();
    let hidden = run_tokens(&network.blocks, &mut states, tokens, first_output);
    let per_frame: Vec<Vec<f32>> = match network.layout {
        TokenLayout::Concatenated => hidden,
        TokenLayout::Interleaved => hidden.into_iter().skip(count - 1).step_by(count).collect(),
    };
    network.decode(&per_frame, odometry_rows.into_iter())
}

/// The first `frames` rows of a frame-major input, `[frames][dim]`.
fn rows(input: &[f32], frames: usize) -> Vec<&[f32]> {
    let dim = (input.len() / frames.max(1)).max(1);
    input.chunks_exact(dim).take(frames).collect()
}

/// Runs `tokens`, in order, through every block, advancing their states;
/// returns the outputs of the tokens from `first_output` on (the last
/// block computes only those).
#[inline(always)]
fn run_tokens(
    blocks: &[BlockWeights],
    states: &mut [BlockState],
    mut tokens: Vec<Vec<f32>>,
    first_output: usize,
) -> Vec<Vec<f32>> {
    for (k, (block, state)) in blocks.iter().zip(states.iter_mut()).enumerate() {
        let first = if k + 1 == blocks.len() {
            first_output
        } else {
            0
        };
        block.step(state, &mut tokens, first);
    }
    tokens
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compute::seeded;
    use crate::kernels::scan::kernel::worst_activation_errors;
    use crate::network::mamba::MambaConfig;
    use crate::network::model::{
        CovarianceBase, Modalities, ModelSpec, MuseConfig, MuseMode, randomise_final_layers,
    };
    use crate::records::inputs::{batch, fit_normalisation};
    use crate::records::synthetic::mis_scaled_flight;
    use crate::records::window::{StreamInputs, cut_window};
    use burn::tensor::Device;

    /// The largest difference between `a` and `b` relative to `b`'s
    /// largest value.
    fn worst_relative(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
        a.iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    #[test]
    fn a_window_gives_burns_forward_pass_in_each_layout_mode_and_modality_set() {
        let inputs = StreamInputs::PRETRAINED;
        let flight = mis_scaled_flight("plain", 60, 0.05, 0.002, 3);
        let window = cut_window(&flight, 5, 40, inputs);
        let normalisation = fit_normalisation(std::slice::from_ref(&window), inputs);
        let device = Device::flex();
        let imu_and_odometry = Modalities {
            camera: false,
            ..Modalities::ALL
        };
        let camera_and_imu = Modalities {
            odometry: false,
            ..Modalities::ALL
        };
        let cases = [
            (
                TokenLayout::Concatenated,
                MuseMode::NonZeroMean,
                Modalities::ALL,
            ),
            (
                TokenLayout::Interleaved,
                MuseMode::NonZeroMean,
                Modalities::ALL,
            ),
            (
                TokenLayout::Concatenated,
                MuseMode::ZeroMean,
                Modalities::ALL,
            ),
            (
                TokenLayout::Concatenated,
                MuseMode::NonZeroMean,
                imu_and_odometry,
            ),
            (
                TokenLayout::Interleaved,
                MuseMode::NonZeroMean,
                camera_and_imu,
            ),
        ];
        for (k, (layout, mode, modalities)) in cases.into_iter().enumerate() {
            let spec = ModelSpec {
                mode,
                layout,
                modalities,
                inputs,
                covariance_base: CovarianceBase::Free,
            };
            let mut config = MuseConfig::paper(spec, normalisation.clone(), "test".into());
            config.mamba = MambaConfig {
                width: 32,
                blocks: 2,
                state: 8,
                expand: 2,
            };
            (config.image_dim, config.imu_dim, config.odometry_dim) = (24, 24, 24);
            let mut model = seeded(&device, k as u64, |device| config.init(device));
            randomise_final_layers(&mut model, &device, 1000 * k as u64);
            let input = batch(&[&window], &normalisation, spec.covariance_base, &device).input;
            let expected = model.forward(&input);
            let (expected_mean, expected_ldl) = (values(expected.mean), values(expected.ldl));
            let plain = PlainMuse::of(&model).window(
                &values(input.image),
                &values(input.imu),
                &values(input.odometry),
                window.len(),
            );
            let (mean_error, ldl_error) = (
                worst_relative(&plain.mean, &expected_mean),
                worst_relative(&plain.ldl, &expected_ldl),
            );
            assert!(
                expected_ldl.iter().any(|v| v.abs() > 0.1),
                "case {k}: the LDL values are not all near zero"
            );
            assert!(
                mean_error < 1e-5 && ldl_error < 1e-5,
                "case {k} ({layout:?}, {mode:?}, {modalities:?}): mean {mean_error:e}, LDL {ldl_error:e}"
            );
        }
    }

    #[test]
    fn a_last_block_gives_the_last_token_and_the_state_a_full_block_gives() {
        let mamba = MambaConfig {
            width: 24,
            blocks: 1,
            state: 8,
            expand: 2,
        };
        let block =
            BlockWeights::of(&seeded(&Device::flex(), 4, |device| mamba.init(device)).blocks[0]);
        let value = |k: usize| ((k * 37 % 101) as f32 - 50.0) / 40.0;
        let mut full_state = block.initial_state();
        let mut last_state = block.initial_state();
        for frame in 0..5 {
            let tokens: Vec<Vec<f32>> = (0..3)
                .map(|t| (0..24).map(|k| value(100 * frame + 30 * t + k)).collect())
                .collect();
            let mut full = tokens.clone();
            block.step(&mut full_state, &mut full, 0);
            let mut last = tokens;
            block.step(&mut last_state, &mut last, 2);
            assert_eq!(last.len(), 1, "frame {frame}");
            assert_eq!(last[0], full[2], "frame {frame}");
            assert_eq!(last_state.h, full_state.h, "frame {frame}");
            assert_eq!(last_state.conv, full_state.conv, "frame {frame}");
        }
    }

    /// `erf(x) = 2 / sqrt(pi) * int_0^x exp(-t^2) dt` by Simpson's rule (the
    /// integrand is below 1e-27 past 8).
    fn erf_by_simpson(x: f64) -> f64 {
        let end = x.abs().min(8.0);
        let steps = 400;
        let h = end / steps as f64;
        let f = |k: usize| (-(k as f64 * h).powi(2)).exp();
        let inner: f64 = (1..steps)
            .map(|k| if k % 2 == 1 { 4.0 } else { 2.0 } * f(k))
            .sum();
        let integral = h / 3.0 * (f(0) + inner + f(steps));
        (2.0 / std::f64::consts::PI.sqrt() * integral).copysign(x)
    }

    #[test]
    fn dense_layers_sum_bias_then_rows_in_order_in_every_block_width() {
        // 91 columns: a block of 64, one of 16, one of 8 and three single
        // columns; 7 rows.
        let (rows, output) = (7, 91);
        let value = |k: usize| ((k * 37 % 101) as f32 - 50.0) / 17.0;
        let weight: Vec<f32> = (0..rows * output).map(value).collect();
        let dense = Dense::new(&weight, (0..output).map(|j| value(j + 5)).collect());
        let xs: Vec<Vec<f32>> = (0..3)
            .map(|n| (0..rows).map(|k| value(11 * n + k + 3)).collect())
            .collect();
        let expected: Vec<Vec<f32>> = xs
            .iter()
            .map(|x| {
                (0..output)
                    .map(|j| {
                        (0..rows).fold(dense.bias[j], |y, k| {
                            x[k].mul_add(weight[k * output + j], y)
                        })
                    })
                    .collect()
            })
            .collect();
        for count in 1..=3 {
            let inputs = slices(&xs[..count]);
            assert_eq!(
                dense.apply_all(&inputs),
                expected[..count],
                "{count} inputs"
            );
        }
    }

    #[test]
    fn activations_match_their_definitions_in_f64() {
        let worst = worst_activation_errors(
            [silu, gelu],
            [
                |v| v / (1.0 + (-v).exp()),
                |v| 0.5 * v * (1.0 + erf_by_simpson(v / std::f64::consts::SQRT_2)),
            ],
        );
        assert!(
            worst.iter().all(|&e| e < 1e-6),
            "worst error relative to max(|f|, 1) of silu, gelu: {worst:?}"
        );
    }
}
