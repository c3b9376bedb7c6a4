//! The MUSE network (paper section III-C to III-E): one encoder per input
//! stream, each projected to the Mamba width; the streams' tokens joined
//! along the sequence; four causal Mamba blocks; two per-frame decoders (mean
//! and LDL covariance) read at each frame's odometry token; a skip
//! connection from the raw VIO motion into the mean.
//!
//! Token layouts ([`TokenLayout`]): the paper's `Concatenated` puts all
//! image tokens first, then all IMU tokens, then all odometry tokens
//! (`3T` tokens); the causal Mamba has then seen every frame's images and
//! IMU when it reaches the odometry tokens, where the outputs are read.
//! `Interleaved` orders the tokens frame by frame (image, IMU, odometry),
//! so that frame `i`'s output depends on frames `<= i` only and the model
//! can run as a stream.
//!
//! The network works in normalised units: inputs are standardised with the
//! training set's mean and deviation, and the error `xi` is divided by the
//! training set's per-component deviation `target_scale`; [`Normalisation`]
//! carries both, and [`MuseOutput`] converts back.

use burn::module::Module;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::activation::gelu;
use burn::tensor::{Device, Tensor, s};
use serde::{Deserialize, Serialize};

use nalgebra::{Matrix6, Vector6};

use crate::network::dense::dense;
use crate::network::ldl::{LDL_DIM, covariance_from_ldl};
use crate::network::mamba::{Mamba, MambaConfig};
use crate::records::window::{
    ODOMETRY_FEATURE_DIM, SKIP_FEATURE_DIM, StreamInputs, with_eigenvalues_floored,
};
use muse_core::metrics::uncertainty::Gaussian6;

/// What the network predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MuseMode {
    /// Mean and covariance of `xi`: corrects the VIO and says how sure it is.
    NonZeroMean,
    /// Covariance only, the mean fixed at zero (for an accurate VIO).
    ZeroMean,
}

/// What the predicted covariance is relative to.
///
/// The paper's decoder predicts `Sigma` outright (`Free`): zero-initialised,
/// it starts at the training errors' deviation. `Filter` makes the LDL
/// decoder predict a correction of the VIO's own reported covariance `C`
/// instead, the covariance counterpart of the mean's skip connection:
/// `Sigma = F (L D L^T) F^T` with `F = chol(C)`, so that the
/// zero-initialised decoder starts at the filter's covariance and learns
/// where to widen, narrow or turn it. It needs the VIO's covariance at run
/// time as well as in training. `Empirical` does the same with the
/// empirical baseline's covariance of the frame's index in the window
/// (fitted on the training windows' errors, stored in the model's
/// [`Normalisation::empirical_factors`]): the decoder starts at the
/// empirical baseline, which grows with the frames since the window's
/// anchor as drift does, and learns where the inputs say to depart from
/// it. It needs nothing at run time but the frame's index.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CovarianceBase {
    /// `Sigma` predicted outright (the paper).
    #[default]
    Free,
    /// `Sigma` predicted relative to the VIO's reported covariance.
    Filter,
    /// `Sigma` predicted relative to the training errors' covariance at the
    /// frame's index in the window.
    Empirical,
}

/// How the three streams' tokens are ordered (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TokenLayout {
    /// All image tokens, then all IMU tokens, then all odometry tokens.
    Concatenated,
    /// Image, IMU and odometry token of frame 0, then of frame 1, ...
    Interleaved,
}

/// Which input streams the network sees (the paper's ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Modalities {
    /// Image tokens.
    pub camera: bool,
    /// IMU tokens.
    pub imu: bool,
    /// Odometry tokens (and the skip connection).
    pub odometry: bool,
}

impl Modalities {
    /// All three streams.
    pub const ALL: Self = Self {
        camera: true,
        imu: true,
        odometry: true,
    };

    /// The streams in token order, as `(stream, enabled)`.
    fn enabled(&self) -> impl Iterator<Item = Stream> + '_ {
        [
            (Stream::Camera, self.camera),
            (Stream::Imu, self.imu),
            (Stream::Odometry, self.odometry),
        ]
        .into_iter()
        .filter_map(|(stream, on)| on.then_some(stream))
    }

    /// Number of enabled streams.
    pub fn count(&self) -> usize {
        self.enabled().count()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stream {
    Camera,
    Imu,
    Odometry,
}

/// Mean and standard deviation of each input feature and the scale of each
/// error component, from the training set; stored with the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// Image input mean and deviation, [`StreamInputs::image_dim`] each.
    pub image_mean: Vec<f32>,
    /// See `image_mean`.
    pub image_std: Vec<f32>,
    /// IMU input mean and deviation, [`StreamInputs::imu_dim`] each.
    pub imu_mean: Vec<f32>,
    /// See `imu_mean`.
    pub imu_std: Vec<f32>,
    /// Odometry feature mean and deviation, [`ODOMETRY_FEATURE_DIM`] each.
    pub odometry_mean: Vec<f32>,
    /// See `odometry_mean`.
    pub odometry_std: Vec<f32>,
    /// Deviation of each component of `xi` (m for rho, rad for phi); the
    /// network's mean and covariance are in units of it.
    pub target_scale: [f64; 6],
    /// The L_geo weighting `P` (DPC-Net): the inverse covariance of the
    /// normalised training errors, row-major 6x6.
    pub precision: Vec<f64>,
    /// What is done to every predicted covariance after the network
    /// ([`Recalibration::NONE`] until `muse recalibrate`, and for models
    /// saved before it existed).
    #[serde(default)]
    pub recalibration: Recalibration,
    /// For a [`CovarianceBase::Empirical`] model, the Cholesky factor of the
    /// training errors' covariance at each frame index of a window (m,
    /// rad; lower triangular, row-major 6x6, eigenvalues raised to
    /// [`BASE_VARIANCE_FLOOR`] first); empty for the other bases.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub empirical_factors: Vec<Vec<f64>>,
}

/// A recalibration of predicted covariances, fitted on validation flights
/// after training ([`crate::inference::evaluation::fit_recalibration`]):
///
/// ```text
/// Sigma = [S_tt S_tr; S_rt S_rr] -> s [S_tt c S_tr; c S_rt S_rr]
/// ```
///
/// (`t` translation, `r` rotation). `c` in `[0, 1]` weakens the predicted
/// correlation between translation and rotation errors and leaves the
/// marginals, and so the trace the ENCE bins by, as they are; the result
/// is `c Sigma + (1 - c) blockdiag(Sigma)`, positive definite with
/// `Sigma`. `s` is std scaling (Levi et al. 2022).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Recalibration {
    /// `s`, the factor on the whole covariance.
    pub scale: f64,
    /// `c`, the factor on the translation-rotation cross-covariance.
    pub cross_covariance: f64,
}

impl Recalibration {
    /// Covariances as the network gives them.
    pub const NONE: Self = Self {
        scale: 1.0,
        cross_covariance: 1.0,
    };

    /// `gaussian` with its covariance recalibrated (the mean as it is).
    pub fn applied(&self, gaussian: Gaussian6) -> Gaussian6 {
        let mut covariance = gaussian.covariance;
        for t in 0..3 {
            for r in 3..6 {
                covariance[(t, r)] *= self.cross_covariance;
                covariance[(r, t)] *= self.cross_covariance;
            }
        }
        Gaussian6 {
            mean: gaussian.mean,
            covariance: covariance * self.scale,
        }
    }
}

impl Default for Recalibration {
    fn default() -> Self {
        Self::NONE
    }
}

impl Normalisation {
    /// The factor `F` that maps the decoder's LDL covariance to physical
    /// units (m, rad), `Sigma = F (L D L^T) F^T`, for frame `frame` of a
    /// window (0 the anchor): `diag(target_scale)` for a
    /// [`CovarianceBase::Free`] model, the Cholesky factor of the frame's
    /// VIO covariance `vio_covariance` for a [`CovarianceBase::Filter`]
    /// one, and [`Self::empirical_factors`] at `frame` for a
    /// [`CovarianceBase::Empirical`] one (the last index's beyond them).
    pub fn covariance_factor(
        &self,
        base: CovarianceBase,
        frame: usize,
        vio_covariance: &Matrix6<f64>,
    ) -> Matrix6<f64> {
        match base {
            CovarianceBase::Free => Matrix6::from_diagonal(&Vector6::from(self.target_scale)),
            CovarianceBase::Filter => floored_cholesky(vio_covariance),
            CovarianceBase::Empirical => self
                .empirical_factors
                .get(frame.min(self.empirical_factors.len().saturating_sub(1)))
                .map_or_else(floor_factor, |factor| Matrix6::from_row_slice(factor)),
        }
    }

    /// The Gaussian over `xi` in physical units (m, rad) of one frame's
    /// network outputs: the normalised mean (6) and LDL parameters (21),
    /// with the covariance factor `factor` ([`Self::covariance_factor`]),
    /// recalibrated by [`Self::recalibration`].
    pub fn physical_gaussian(&self, mean: &[f32], ldl: &[f32], factor: &Matrix6<f64>) -> Gaussian6 {
        self.recalibration
            .applied(self.network_gaussian(mean, ldl, factor))
    }

    /// [`Self::physical_gaussian`] before the recalibration.
    pub fn network_gaussian(&self, mean: &[f32], ldl: &[f32], factor: &Matrix6<f64>) -> Gaussian6 {
        let scale = Vector6::from(self.target_scale);
        let covariance = factor * covariance_from_ldl(ldl) * factor.transpose();
        Gaussian6 {
            mean: Vector6::from_fn(|k, _| f64::from(mean[k]) * scale[k]),
            covariance: (covariance + covariance.transpose()) * 0.5,
        }
    }
}

/// Smallest eigenvalue of a covariance used as a covariance base, m^2 or
/// rad^2 (a filter's first frames can report a near-singular one, and the
/// errors at a window's anchor are zero).
pub const BASE_VARIANCE_FLOOR: f64 = 1e-10;

/// The Cholesky factor of `covariance` with its eigenvalues raised to
/// [`BASE_VARIANCE_FLOOR`], so that any covariance gives a factor.
pub(crate) fn floored_cholesky(covariance: &Matrix6<f64>) -> Matrix6<f64> {
    with_eigenvalues_floored(covariance, BASE_VARIANCE_FLOOR)
        .cholesky()
        .map_or_else(floor_factor, |c| c.l())
}

/// The factor of the floor's covariance, `sqrt(BASE_VARIANCE_FLOOR) I`:
/// the base where there is no covariance to factor.
fn floor_factor() -> Matrix6<f64> {
    Matrix6::identity() * BASE_VARIANCE_FLOOR.sqrt()
}

/// What a model is: its switches (the sizes are the paper's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelSpec {
    /// Mean and covariance, or covariance only.
    pub mode: MuseMode,
    /// Token order.
    pub layout: TokenLayout,
    /// Streams seen.
    pub modalities: Modalities,
    /// What feeds the image and IMU tokens.
    pub inputs: StreamInputs,
    /// What the covariance is predicted relative to (`free` for trainings
    /// saved before the switch existed).
    #[serde(default)]
    pub covariance_base: CovarianceBase,
}

/// The model format this build writes and reads: 2 since the errors are
/// taken in the window's frame ([`crate::records::window`]); format 1 (no `format`
/// key) took them in the VIO's world, and its weights would be read in the
/// wrong frame.
pub const MODEL_FORMAT: u32 = 2;

fn first_model_format() -> u32 {
    1
}

/// The network's sizes and switches, saved beside its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MuseConfig {
    /// [`MODEL_FORMAT`] when written by this build.
    #[serde(default = "first_model_format")]
    pub format: u32,
    /// The switches, stored at the top level of `config.json`.
    #[serde(flatten)]
    pub spec: ModelSpec,
    /// Identity of the frozen encoders whose features the model was trained
    /// on ([`crate::network::encoders::FeatureEncoders::identity`]).
    pub encoders: String,
    /// Image encoder output width (`d_image`, 256 in the paper).
    pub image_dim: usize,
    /// IMU encoder output width (`d_imu`, 128).
    pub imu_dim: usize,
    /// Odometry encoder output width (`d_odom`, 128).
    pub odometry_dim: usize,
    /// The Mamba stack.
    pub mamba: MambaConfig,
    /// Input and target scaling from the training set.
    pub normalisation: Normalisation,
}

impl MuseConfig {
    /// The paper's sizes: `d_image = 256`, `d_imu = 128`, `d_odom = 128`, a
    /// Mamba of width 128 with `N = 4` blocks; `encoders` the identity of
    /// the frozen encoders behind the dataset's features.
    pub fn paper(spec: ModelSpec, normalisation: Normalisation, encoders: String) -> Self {
        Self {
            format: MODEL_FORMAT,
            spec,
            encoders,
            image_dim: 256,
            imu_dim: 128,
            odometry_dim: 128,
            mamba: MambaConfig::paper(128),
            normalisation,
        }
    }

    /// A network with random encoders and Mamba and zero-initialised final
    /// decoder layers and skip connection (paper III-F), so that it starts
    /// at `mu = 0` and `Sigma = F F^T` ([`Normalisation::covariance_factor`]:
    /// `diag(target_scale^2)`, or the VIO's covariance).
    pub fn init(&self, device: &Device) -> Muse {
        let width = self.mamba.width;
        let zero_mean = self.spec.mode == MuseMode::ZeroMean;
        Muse {
            image: self
                .spec
                .modalities
                .camera
                .then(|| Encoder::new(self.spec.inputs.image_dim(), self.image_dim, width, device)),
            imu: self
                .spec
                .modalities
                .imu
                .then(|| Encoder::new(self.spec.inputs.imu_dim(), self.imu_dim, width, device)),
            odometry: self
                .spec
                .modalities
                .odometry
                .then(|| Encoder::new(ODOMETRY_FEATURE_DIM, self.odometry_dim, width, device)),
            mamba: self.mamba.init(device),
            mean_head: (!zero_mean)
                .then(|| MeanHead::new(width, self.spec.modalities.odometry, device)),
            covariance_head: Decoder::new(width, width, LDL_DIM, device),
            layout: self.spec.layout,
        }
    }
}

/// `Linear -> GELU -> Linear`.
#[derive(Module, Debug)]
pub struct Decoder {
    pub(crate) hidden: Linear,
    pub(crate) output: Linear,
}

impl Decoder {
    /// With the output layer zero-initialised.
    fn new(input: usize, hidden: usize, output: usize, device: &Device) -> Self {
        Self {
            hidden: LinearConfig::new(input, hidden).init(device),
            output: LinearConfig::new(hidden, output)
                .with_initializer(Initializer::Zeros)
                .init(device),
        }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        dense(&self.output, gelu(dense(&self.hidden, x)))
    }
}

/// A stream's encoder (one fully connected layer with GELU to the
/// encoder width, on the frozen encoders' features or the hand-built
/// inputs) and its projection MLP to the Mamba width.
#[derive(Module, Debug)]
pub struct Encoder {
    pub(crate) encode: Linear,
    pub(crate) project_hidden: Linear,
    pub(crate) project_output: Linear,
}

impl Encoder {
    fn new(input: usize, encoded: usize, width: usize, device: &Device) -> Self {
        Self {
            encode: LinearConfig::new(input, encoded).init(device),
            project_hidden: LinearConfig::new(encoded, width).init(device),
            project_output: LinearConfig::new(width, width).init(device),
        }
    }

    /// `[batch, frames, input]` to tokens `[batch, frames, width]`.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let encoded = gelu(dense(&self.encode, x));
        dense(
            &self.project_output,
            gelu(dense(&self.project_hidden, encoded)),
        )
    }
}

/// The mean decoder and the skip connection from the raw VIO motion
/// (a shallow 6-wide MLP, zero-initialised, added to the mean).
#[derive(Module, Debug)]
pub struct MeanHead {
    pub(crate) decoder: Decoder,
    pub(crate) skip: Option<Decoder>,
}

impl MeanHead {
    fn new(width: usize, with_skip: bool, device: &Device) -> Self {
        Self {
            decoder: Decoder::new(width, width, 6, device),
            skip: with_skip.then(|| Decoder::new(SKIP_FEATURE_DIM, SKIP_FEATURE_DIM, 6, device)),
        }
    }

    fn forward(&self, features: Tensor<3>, odometry: &Tensor<3>) -> Tensor<3> {
        let mean = self.decoder.forward(features);
        match &self.skip {
            Some(skip) => {
                mean + skip.forward(odometry.clone().slice(s![.., .., 0..SKIP_FEATURE_DIM]))
            }
            None => mean,
        }
    }
}

/// A batch of windows, normalised: `[batch, frames, feature]` each.
#[derive(Debug, Clone)]
pub struct MuseInput {
    /// Image inputs.
    pub image: Tensor<3>,
    /// IMU inputs.
    pub imu: Tensor<3>,
    /// Odometry features (their first six feed the skip connection).
    pub odometry: Tensor<3>,
}

/// The network's output per frame, in normalised units.
#[derive(Debug, Clone)]
pub struct MuseOutput {
    /// Mean of the normalised `xi`, `[batch, frames, 6]` (zeros in
    /// zero-mean mode).
    pub mean: Tensor<3>,
    /// LDL parameters of the normalised covariance, `[batch, frames, 21]`.
    pub ldl: Tensor<3>,
}

/// The MUSE network.
#[derive(Module, Debug)]
pub struct Muse {
    pub(crate) image: Option<Encoder>,
    pub(crate) imu: Option<Encoder>,
    pub(crate) odometry: Option<Encoder>,
    pub(crate) mamba: Mamba,
    /// The mean decoder and skip connection; `None` in zero-mean mode. Kept
    /// apart so that it can have its own learning rate.
    pub mean_head: Option<MeanHead>,
    pub(crate) covariance_head: Decoder,
    #[module(skip)]
    pub(crate) layout: TokenLayout,
}

impl Muse {
    /// Runs the network on a batch of windows.
    pub fn forward(&self, input: &MuseInput) -> MuseOutput {
        let [batch, frames, _] = input.odometry.dims();
        let streams: Vec<Tensor<3>> = [
            self.image.as_ref().map(|e| e.forward(input.image.clone())),
            self.imu.as_ref().map(|e| e.forward(input.imu.clone())),
            self.odometry
                .as_ref()
                .map(|e| e.forward(input.odometry.clone())),
        ]
        .into_iter()
        .flatten()
        .collect();
        let count = streams.len();
        let width = streams[0].dims()[2];
        let tokens = match self.layout {
            TokenLayout::Concatenated => Tensor::cat(streams, 1),
            TokenLayout::Interleaved => {
                Tensor::stack::<4>(streams, 2).reshape([batch, frames * count, width])
            }
        };
        let hidden = self.mamba.forward(tokens);
        // Each frame's output is read at its last token: the odometry token
        // when odometry is on.
        let per_frame = match self.layout {
            TokenLayout::Concatenated => {
                hidden.slice(s![.., (count - 1) * frames..count * frames, ..])
            }
            TokenLayout::Interleaved => hidden
                .reshape([batch, frames, count, width])
                .slice(s![.., .., count - 1..count, ..])
                .reshape([batch, frames, width]),
        };
        let mean = match &self.mean_head {
            Some(head) => head.forward(per_frame.clone(), &input.odometry),
            None => Tensor::zeros([batch, frames, 6], &per_frame.device()),
        };
        MuseOutput {
            mean,
            ldl: self.covariance_head.forward(per_frame),
        }
    }
}

/// Test support: gives `model`'s zero-initialised final layers (the
/// covariance head's, the mean head's and the skip connection's) random
/// N(0, 0.3^2) weights, each layer seeded by `seed` plus its input times
/// output size, so that a check of the outputs is not of zeros.
#[cfg(test)]
pub(crate) fn randomise_final_layers(model: &mut Muse, device: &Device, seed: u64) {
    use crate::compute::seeded;
    let width = model.covariance_head.hidden.weight.val().dims()[1];
    let random = |input: usize, output: usize| {
        seeded(device, seed + (input * output) as u64, |device| {
            LinearConfig::new(input, output)
                .with_initializer(Initializer::Normal {
                    mean: 0.0,
                    std: 0.3,
                })
                .init(device)
        })
    };
    model.covariance_head.output = random(width, LDL_DIM);
    if let Some(head) = model.mean_head.as_mut() {
        head.decoder.output = random(width, 6);
        if let Some(skip) = head.skip.as_mut() {
            skip.output = random(SKIP_FEATURE_DIM, 6);
        }
    }
}
