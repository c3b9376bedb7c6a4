//! Running a trained MUSE: per-window Gaussians in physical units, and a
//! whole corrected trajectory with its covariance.

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use nalgebra::Matrix6;
use rayon::prelude::*;

use crate::compute::ComputeDevice;
use crate::inference::plain::{PlainMuse, PlainOutput, values};
use crate::network::ldl::LDL_DIM;
use crate::network::model::{Muse, MuseConfig, MuseInput, Recalibration};
use crate::records::flight::FlightRecord;
use crate::records::inputs::batch;
use crate::records::window::{WINDOW_FRAMES, Window, cut_window};
use crate::training::train::{ModelDir, TrainError, load_model};
use muse_core::lie::{SE3, se3};
use muse_core::metrics::uncertainty::Gaussian6;

/// A trained model ready to predict, on the device its weights are on.
pub struct MuseEstimator {
    model: Muse,
    config: MuseConfig,
    /// Where the model's weights are, so its inputs go there too.
    device: Device,
    /// The network in plain loops when the weights are on the CPU: a
    /// window runs there without burn's per-op tensors ([`PlainMuse`]),
    /// the windows of a batch spread over the cores.
    plain: Option<PlainMuse>,
}

impl MuseEstimator {
    /// Loads the best weights of a model directory (`config.json` and
    /// `model.safetensors`) onto the CPU.
    pub fn load(dir: &Path) -> Result<Self, TrainError> {
        Self::load_on(dir, ComputeDevice::Cpu)
    }

    /// Loads the best weights of a model directory onto `device`.
    pub fn load_on(dir: &Path, device: ComputeDevice) -> Result<Self, TrainError> {
        let dir = ModelDir::new(dir);
        let (model, config) = load_model(&dir, &dir.best_weights(), &device.device()?)?;
        Ok(Self::new(model, config))
    }

    /// Wraps a model already in memory, on whichever device it is.
    pub fn new(model: Muse, config: MuseConfig) -> Self {
        let device = model
            .devices()
            .into_iter()
            .next()
            .unwrap_or_else(Device::flex);
        let plain = (device == Device::flex()).then(|| PlainMuse::of(&model));
        Self {
            model,
            config,
            device,
            plain,
        }
    }

    /// The model's configuration.
    pub fn config(&self) -> &MuseConfig {
        &self.config
    }

    /// The predicted Gaussian over each frame's error `xi` (`[rho; phi]`,
    /// m and rad, in the window's frame: see [`crate::records::window`]) for each
    /// window.
    ///
    /// # Panics
    /// When `windows` is empty or the windows differ in length.
    pub fn predict_batch(&self, windows: &[&Window]) -> Vec<Vec<Gaussian6>> {
        self.predict_batch_with(windows, self.config.normalisation.recalibration)
    }

    /// [`Self::predict_batch`] with the covariances recalibrated by
    /// `recalibration` instead of the model's own.
    pub fn predict_batch_with(
        &self,
        windows: &[&Window],
        recalibration: Recalibration,
    ) -> Vec<Vec<Gaussian6>> {
        let config = &self.config;
        let input = batch(
            windows,
            &config.normalisation,
            config.spec.covariance_base,
            &self.device,
        )
        .input;
        let frames = windows[0].len();
        let output = match &self.plain {
            Some(plain) => plain_forward(plain, input, windows.len(), frames),
            None => {
                let output = self.model.forward(&input);
                PlainOutput {
                    mean: values(output.mean),
                    ldl: values(output.ldl),
                }
            }
        };
        let (means, ldl) = (output.mean, output.ldl);
        let normalisation = &config.normalisation;
        windows
            .iter()
            .enumerate()
            .map(|(w, window)| {
                window
                    .vio_covariance_absolute
                    .iter()
                    .enumerate()
                    .map(|(i, vio_covariance)| {
                        let at = w * frames + i;
                        recalibration.applied(normalisation.network_gaussian(
                            &means[at * 6..(at + 1) * 6],
                            &ldl[at * LDL_DIM..(at + 1) * LDL_DIM],
                            &normalisation.covariance_factor(
                                config.spec.covariance_base,
                                i,
                                vio_covariance,
                            ),
                        ))
                    })
                    .collect()
            })
            .collect()
    }

    /// [`Self::predict_batch`] of one window.
    pub fn predict(&self, window: &Window) -> Vec<Gaussian6> {
        self.predict_batch(&[window]).remove(0)
    }
}

/// [`PlainMuse::window`] of each of a batch's `windows` windows of `frames`
/// frames, on every core, in the batch's order.
fn plain_forward(
    plain: &PlainMuse,
    input: MuseInput,
    windows: usize,
    frames: usize,
) -> PlainOutput {
    let [image, imu, odometry] = [input.image, input.imu, input.odometry].map(values);
    let outputs: Vec<PlainOutput> = (0..windows)
        .into_par_iter()
        .map(|w| {
            plain.window(
                element(&image, windows, w),
                element(&imu, windows, w),
                element(&odometry, windows, w),
                frames,
            )
        })
        .collect();
    PlainOutput {
        mean: outputs
            .iter()
            .flat_map(|o| o.mean.iter().copied())
            .collect(),
        ldl: outputs.iter().flat_map(|o| o.ldl.iter().copied()).collect(),
    }
}

/// Element `w` of a batch of `windows` equal elements, flattened.
fn element(values: &[f32], windows: usize, w: usize) -> &[f32] {
    let size = values.len() / windows;
    &values[w * size..(w + 1) * size]
}

/// A corrected pose and its covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrectedPose {
    /// Frame time, ns.
    pub timestamp_ns: i64,
    /// `world_from_body`, the VIO's world.
    pub world_from_body: SE3,
    /// Covariance of its error (left, world frame, `[rho; phi]`), grown
    /// from the flight's first frame.
    pub covariance: Matrix6<f64>,
}

/// Start frames of the windows that tile a flight of `frames` frames for a
/// whole-trajectory correction: each window starts on the last frame of the
/// one before (where it is anchored), and a last window is aligned to the
/// end when the tiling does not reach it.
pub fn tiling_starts(frames: usize) -> Vec<usize> {
    if frames < WINDOW_FRAMES {
        return Vec::new();
    }
    let last = frames - WINDOW_FRAMES;
    let mut starts: Vec<usize> = (0..=last).step_by(WINDOW_FRAMES - 1).collect();
    if starts.last() != Some(&last) {
        starts.push(last);
    }
    starts
}

/// The whole flight corrected by MUSE: windows tile the flight
/// ([`tiling_starts`]); frame `i` of a window anchored at frame `s` becomes
/// `C_s exp(mu_i) T_hat_s^-1 T_hat_i`, with `C_s` the corrected anchor (the
/// window's prediction, made in its frame, put on the corrected anchor),
/// and its covariance `Sigma_s + Ad(C_s) Sigma_i Ad(C_s)^T` (the anchor's
/// left error carries over unchanged; the window's error is moved into the
/// corrected world). The first frame is kept as the VIO has it, with zero
/// covariance. Empty when the flight is shorter than one window.
pub fn correct_flight(estimator: &MuseEstimator, flight: &FlightRecord) -> Vec<CorrectedPose> {
    let mut corrected: Vec<CorrectedPose> = Vec::with_capacity(flight.frames.len());
    for start in tiling_starts(flight.frames.len()) {
        let window = cut_window(flight, start, WINDOW_FRAMES, estimator.config.spec.inputs);
        let predictions = estimator.predict(&window);
        if corrected.is_empty() {
            let first = &flight.frames[0];
            corrected.push(CorrectedPose {
                timestamp_ns: first.timestamp_ns,
                world_from_body: first.world_from_body_vio,
                covariance: Matrix6::zeros(),
            });
        }
        let anchor = corrected[start].clone();
        let adjoint = se3::adjoint(&anchor.world_from_body);
        for (i, prediction) in predictions.iter().enumerate().skip(corrected.len() - start) {
            corrected.push(CorrectedPose {
                timestamp_ns: window.timestamps_ns[i],
                world_from_body: anchor.world_from_body
                    * se3::exp(&prediction.mean)
                    * window.anchor_from_body_vio[i],
                covariance: anchor.covariance
                    + adjoint * prediction.covariance * adjoint.transpose(),
            });
        }
    }
    corrected
}

/// A freshly initialised model (zero decoders: it predicts its covariance
/// base and a zero mean) of the paper's sizes and switches, on the
/// covariance base `base`, normalised on `windows`.
#[cfg(test)]
pub(crate) fn untrained_estimator(
    windows: &[Window],
    base: crate::network::model::CovarianceBase,
) -> MuseEstimator {
    use crate::compute::seeded;
    use crate::network::model::{Modalities, ModelSpec, MuseMode, TokenLayout};
    use crate::records::window::StreamInputs;
    let inputs = StreamInputs::PRETRAINED;
    let spec = ModelSpec {
        mode: MuseMode::NonZeroMean,
        layout: TokenLayout::Concatenated,
        modalities: Modalities::ALL,
        inputs,
        covariance_base: base,
    };
    let empirical = crate::inference::evaluation::EmpiricalCovariances::fit(windows)
        .expect("windows of one length");
    let normalisation =
        crate::records::inputs::fit_normalisation_for(windows, inputs, base, &empirical);
    let config = MuseConfig::paper(spec, normalisation, "test".into());
    let model = seeded(&Device::flex(), 0, |device| config.init(device));
    MuseEstimator::new(model, config)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::evaluation::EmpiricalCovariances;
    use crate::network::model::{BASE_VARIANCE_FLOOR, CovarianceBase};
    use crate::records::synthetic::mis_scaled_flight;
    use crate::records::window::{StreamInputs, with_eigenvalues_floored};
    use nalgebra::Vector6;

    #[test]
    fn an_untrained_model_starts_at_its_covariance_base() {
        let mut flight = mis_scaled_flight("base", 30, 0.05, 0.002, 4);
        // Correlated VIO covariances, one of them singular.
        for (i, frame) in flight.frames.iter_mut().enumerate() {
            let spread = Matrix6::from_fn(|r, c| ((r * 7 + c * 3 + i) % 5) as f64 * 1e-3);
            frame.vio_covariance = spread * spread.transpose();
        }
        flight.frames[3].vio_covariance = Matrix6::zeros();
        let inputs = StreamInputs::PRETRAINED;
        let windows = [
            cut_window(&flight, 0, 20, inputs),
            cut_window(&flight, 7, 20, inputs),
        ];
        let window = &windows[0];
        let empirical = EmpiricalCovariances::fit(&windows).expect("fitted");
        for base in [
            CovarianceBase::Free,
            CovarianceBase::Filter,
            CovarianceBase::Empirical,
        ] {
            let estimator = untrained_estimator(&windows, base);
            let scale = Vector6::from(estimator.config().normalisation.target_scale);
            for (i, (prediction, vio)) in estimator
                .predict(window)
                .iter()
                .zip(&window.vio_covariance_absolute)
                .enumerate()
            {
                let expected = match base {
                    CovarianceBase::Free => Matrix6::from_diagonal(&scale.component_mul(&scale)),
                    CovarianceBase::Filter => with_eigenvalues_floored(vio, BASE_VARIANCE_FLOOR),
                    // The anchor (frame 0) takes frame 1's.
                    CovarianceBase::Empirical => with_eigenvalues_floored(
                        &empirical.prediction(i.max(1)).covariance,
                        BASE_VARIANCE_FLOOR,
                    ),
                };
                let difference = (prediction.covariance - expected).norm() / expected.norm();
                assert!(
                    difference < 1e-9,
                    "{base:?}: relative difference {difference:e}"
                );
                assert_eq!(prediction.mean, Vector6::zeros());
            }
        }
    }

    #[test]
    fn tiling_covers_every_frame_once_with_shared_anchors() {
        assert!(tiling_starts(99).is_empty());
        assert_eq!(tiling_starts(100), vec![0]);
        assert_eq!(tiling_starts(199), vec![0, 99]);
        assert_eq!(tiling_starts(250), vec![0, 99, 150]);
    }
}
