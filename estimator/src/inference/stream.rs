//! MUSE as a stream: one update per new frame, O(1) in the frames seen.
//!
//! With the interleaved token layout, frame `i`'s output depends on frames
//! `<= i` only, and Mamba is a recurrence: each block keeps its last three
//! convolution inputs and its scan state `h`. [`MuseStream`] holds those
//! states and runs a frame's three tokens through the network in plain
//! `f32` loops ([`crate::inference::plain`]), so an update costs three tokens instead
//! of a whole window. It gives the same Gaussians as
//! [`crate::inference::predict::MuseEstimator::predict`] on the window of the frames
//! pushed so far.
//!
//! A stream is anchored at its first frame, as a window is; start a new one
//! every [`crate::records::window::WINDOW_FRAMES`] frames (or sooner) to keep the
//! inputs in the range the model was trained on.

use crate::inference::plain::{BlockState, PlainMuse};
use crate::network::model::{CovarianceBase, Muse, MuseConfig, Normalisation, TokenLayout};
use crate::records::flight::FrameRecord;
use crate::records::inputs::standardised;
use crate::records::window::{AnchorFrame, StreamInputs};
use muse_core::metrics::uncertainty::Gaussian6;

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

/// A MUSE model stepping frame by frame (module doc).
#[derive(Debug, Clone)]
pub struct MuseStream {
    network: PlainMuse,
    normalisation: Normalisation,
    inputs: StreamInputs,
    covariance_base: CovarianceBase,
    states: Vec<BlockState>,
    anchor: Option<AnchorFrame>,
    /// Frames pushed since the anchor (the anchor included).
    frames: usize,
}

impl MuseStream {
    /// A stream of `model`, which must use the interleaved layout.
    pub fn new(model: &Muse, config: &MuseConfig) -> Result<Self, StreamError> {
        if model.layout != TokenLayout::Interleaved {
            return Err(StreamError::NeedsInterleavedLayout);
        }
        let network = PlainMuse::of(model);
        Ok(Self {
            states: network.initial_states(),
            network,
            normalisation: config.normalisation.clone(),
            inputs: config.spec.inputs,
            covariance_base: config.spec.covariance_base,
            anchor: None,
            frames: 0,
        })
    }

    /// Forgets every frame: the next frame pushed is the new anchor.
    pub fn reset(&mut self) {
        self.states = self.network.initial_states();
        self.anchor = None;
        self.frames = 0;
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
        let mut image_values = Vec::with_capacity(n.image_mean.len());
        self.inputs.push_image(frame, &mut image_values);
        let mut imu_values = Vec::with_capacity(n.imu_mean.len());
        self.inputs.push_imu(frame, &mut imu_values);
        let inputs = [
            standardised(&image_values, &n.image_mean, &n.image_std),
            standardised(&imu_values, &n.imu_mean, &n.imu_std),
            standardised(&vio.odometry_features(), &n.odometry_mean, &n.odometry_std),
        ];
        let output = self.network.frame(&mut self.states, &inputs);
        let frame = self.frames;
        self.frames += 1;
        let n = &self.normalisation;
        n.physical_gaussian(
            &output.mean,
            &output.ldl,
            &n.covariance_factor(self.covariance_base, frame, &vio.covariance),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::evaluation::EmpiricalCovariances;
    use crate::inference::predict::MuseEstimator;
    use crate::network::mamba::MambaConfig;
    use crate::network::model::{Modalities, ModelSpec, MuseMode, randomise_final_layers};
    use crate::records::inputs::fit_normalisation_for;
    use crate::records::synthetic::mis_scaled_flight;
    use crate::records::window::{Window, cut_window};

    const INPUTS: StreamInputs = StreamInputs::PRETRAINED;

    fn config(mode: MuseMode, layout: TokenLayout, window: &Window) -> MuseConfig {
        let spec = ModelSpec {
            mode,
            layout,
            modalities: Modalities::ALL,
            inputs: INPUTS,
            covariance_base: CovarianceBase::Free,
        };
        let windows = std::slice::from_ref(window);
        let empirical = EmpiricalCovariances::fit(windows).expect("fitted");
        // With the empirical base's factors, which the other bases ignore.
        let normalisation =
            fit_normalisation_for(windows, INPUTS, CovarianceBase::Empirical, &empirical);
        MuseConfig::paper(spec, normalisation, "test".into())
    }
    use crate::compute::seeded;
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
        let mut model = seeded(&device, 9, |device| config.init(device));
        randomise_final_layers(&mut model, &device, 0);
        for base in [
            CovarianceBase::Free,
            CovarianceBase::Filter,
            CovarianceBase::Empirical,
        ] {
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
        let model = seeded(&Device::flex(), 0, |device| config.init(device));
        assert_eq!(
            MuseStream::new(&model, &config).err(),
            Some(StreamError::NeedsInterleavedLayout)
        );
    }
}
