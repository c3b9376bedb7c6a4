//! MUSE against its baselines on 100-frame overlapping chunks (paper
//! section IV-B): every chunk is a window re-anchored at its first frame,
//! chunks start every [`CHUNK_STRIDE`] = 50 frames, and each method's
//! Gaussian is scored on every frame but the anchor (whose error is zero by
//! construction, so its likelihood would only measure the covariance floor).
//!
//! Methods:
//! - `raw VIO + filter covariance`: no correction; the VIO's covariance as
//!   it reports it ([`Window::vio_covariance_absolute`]), as the paper uses
//!   MSCKF's.
//! - `raw VIO + filter covariance growth`: the same with the covariance
//!   grown since the window start ([`Window::vio_covariance`]).
//! - `empirical covariance`: no correction; a zero-mean Gaussian fitted per
//!   frame index over the training chunks (the paper's empirical baseline).
//! - `MUSE`: the model's mean and covariance.

use nalgebra::Matrix6;
use serde::{Deserialize, Serialize};

use super::flight::FlightRecord;
#[cfg(doc)]
use super::model::Normalisation;
use super::predict::MuseEstimator;
use super::window::{StreamInputs, WINDOW_FRAMES, Window, cut_window};
use crate::metrics::nees::POSE_DOF;
use crate::metrics::uncertainty::{
    CHUNK_STRIDE, EmpiricalGaussians, EmpiricalMean, FrameOutcome, Gaussian6, UncertaintyError,
    UncertaintyMetrics, chunk_starts,
};

/// The empirical baseline as stored beside a model (`empirical.json`): one
/// zero-mean covariance per frame index, row-major 6x6.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EmpiricalCovariances {
    /// `covariances[k]` is the covariance of the error at frame `k` of a
    /// chunk, 36 values, m^2 / m rad / rad^2.
    pub covariances: Vec<Vec<f64>>,
}

impl EmpiricalCovariances {
    /// Fits the zero-mean per-index Gaussians to the errors of `windows`.
    pub fn fit(windows: &[Window]) -> Result<Self, UncertaintyError> {
        let chunks: Vec<&[nalgebra::Vector6<f64>]> =
            windows.iter().map(|w| w.errors.as_slice()).collect();
        let fitted = EmpiricalGaussians::fit(&chunks, EmpiricalMean::Zero)?;
        let covariances = (0..fitted.frames_per_chunk())
            .filter_map(|k| fitted.prediction(k))
            .map(|g| g.covariance.transpose().as_slice().to_vec())
            .collect();
        Ok(Self { covariances })
    }

    /// The Gaussian at frame `k` of a chunk (the last index's beyond the
    /// fitted length).
    pub fn prediction(&self, k: usize) -> Gaussian6 {
        let values = &self.covariances[k.min(self.covariances.len().saturating_sub(1))];
        Gaussian6::zero_mean(Matrix6::from_row_slice(values))
    }
}

/// One method's scores.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodScore {
    /// The method's name.
    pub method: &'static str,
    /// Its metrics over all chunks.
    pub metrics: UncertaintyMetrics,
}

/// The chunks (windows every 50 frames) of `flights`, with the image and
/// IMU inputs `inputs` chooses.
pub fn evaluation_chunks(flights: &[&FlightRecord], inputs: StreamInputs) -> Vec<Window> {
    flights
        .iter()
        .flat_map(|flight| {
            chunk_starts(flight.frames.len(), WINDOW_FRAMES, CHUNK_STRIDE)
                .into_iter()
                .map(|start| cut_window(flight, start, WINDOW_FRAMES, inputs))
        })
        .collect()
}

/// The scored frames of one chunk under per-frame predictions.
fn outcomes(window: &Window, predictions: impl Fn(usize) -> Gaussian6) -> Vec<FrameOutcome> {
    (1..window.len())
        .map(|i| FrameOutcome {
            world_from_body_true: window.anchor_from_body_true[i],
            world_from_body_estimate: window.anchor_from_body_vio[i],
            prediction: predictions(i),
        })
        .collect()
}

/// Scores MUSE and the baselines on `chunks`; `empirical` may be absent (a
/// model directory without `empirical.json`).
pub fn score_methods(
    estimator: &MuseEstimator,
    empirical: Option<&EmpiricalCovariances>,
    chunks: &[Window],
) -> Result<Vec<MethodScore>, UncertaintyError> {
    let mut scores = Vec::new();
    let filter: Vec<Vec<FrameOutcome>> = chunks
        .iter()
        .map(|w| outcomes(w, |i| Gaussian6::zero_mean(w.vio_covariance_absolute[i])))
        .collect();
    scores.push(MethodScore {
        method: "raw VIO + filter covariance",
        metrics: UncertaintyMetrics::evaluate(&filter)?,
    });
    let growth: Vec<Vec<FrameOutcome>> = chunks
        .iter()
        .map(|w| outcomes(w, |i| Gaussian6::zero_mean(w.vio_covariance[i])))
        .collect();
    scores.push(MethodScore {
        method: "raw VIO + filter covariance growth",
        metrics: UncertaintyMetrics::evaluate(&growth)?,
    });
    if let Some(empirical) = empirical {
        let fitted: Vec<Vec<FrameOutcome>> = chunks
            .iter()
            .map(|w| outcomes(w, |i| empirical.prediction(i)))
            .collect();
        scores.push(MethodScore {
            method: "empirical covariance",
            metrics: UncertaintyMetrics::evaluate(&fitted)?,
        });
    }
    scores.push(MethodScore {
        method: "MUSE",
        metrics: UncertaintyMetrics::evaluate(&muse_outcomes(estimator, chunks))?,
    });
    Ok(scores)
}

/// MUSE's scored frames of each chunk, predicted 32 chunks at a time.
fn muse_outcomes(estimator: &MuseEstimator, chunks: &[Window]) -> Vec<Vec<FrameOutcome>> {
    let mut muse = Vec::with_capacity(chunks.len());
    for group in chunks.chunks(32) {
        let refs: Vec<&Window> = group.iter().collect();
        for (window, predictions) in group.iter().zip(estimator.predict_batch(&refs)) {
            muse.push(outcomes(window, |i| predictions[i]));
        }
    }
    muse
}

/// The covariance scale ([`Normalisation::covariance_scale`]) under which
/// MUSE's mean log-likelihood on `chunks` is highest: std scaling (Levi et
/// al. 2022, who propose it to bring the ENCE down). Multiplying every
/// covariance by `k` divides each NEES by `k` and adds `6 ln k` to each
/// `-2 ln p`, so the best `k` is the mean NEES over the 6 degrees of
/// freedom; the result is the estimator's current scale times that `k`
/// (so fitting again on the same chunks returns it unchanged).
pub fn fit_covariance_scale(
    estimator: &MuseEstimator,
    chunks: &[Window],
) -> Result<f64, UncertaintyError> {
    let metrics = UncertaintyMetrics::evaluate(&muse_outcomes(estimator, chunks))?;
    Ok(estimator.config().normalisation.covariance_scale * metrics.mean_nees / POSE_DOF as f64)
}

/// A Markdown table of `scores`: RMSE (m), GEO (rad), LL, ENCE, mean NEES
/// and the 1/2/3-sigma coverage.
pub fn markdown_table(scores: &[MethodScore]) -> String {
    let mut text = String::from(
        "| method | RMSE [m] | GEO [rad] | LL | ENCE | NEES | in 1/2/3 sigma |\n| --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for score in scores {
        let m = &score.metrics;
        text.push_str(&format!(
            "| {} | {:.4} | {:.4} | {:.2} | {:.3} | {:.2} | {:.2} / {:.2} / {:.2} |\n",
            score.method,
            m.translation_rmse_m,
            m.mean_rotation_geodesic_rad,
            m.mean_log_likelihood,
            m.ence,
            m.mean_nees,
            m.coverage.one_sigma,
            m.coverage.two_sigma,
            m.coverage.three_sigma
        ));
    }
    text
}

/// A Markdown table of each method's mean NEES over all 6 degrees of
/// freedom and over the translation and the rotation alone, under their
/// marginals (6, 3 and 3 when calibrated): with the blocks near 3 and the
/// whole well above 6, the method's predicted translation-rotation
/// correlation is too strong.
pub fn nees_table(scores: &[MethodScore]) -> String {
    let mut text = String::from(
        "| method | NEES (6 DoF) | translation NEES (3 DoF) | rotation NEES (3 DoF) |\n| --- | --- | --- | --- |\n",
    );
    for score in scores {
        let m = &score.metrics;
        text.push_str(&format!(
            "| {} | {:.2} | {:.2} | {:.2} |\n",
            score.method, m.mean_nees, m.mean_block_nees[0], m.mean_block_nees[1]
        ));
    }
    text
}

/// A Markdown table of each method's ENCE bins (the numbers behind a
/// reliability diagram): per bin, in increasing predicted uncertainty, the
/// RMV and RMSE (m plus rad) and their ratio, above 1 where the method is
/// over-confident.
pub fn calibration_table(scores: &[MethodScore]) -> String {
    let mut text = String::from("| ENCE bin |");
    for score in scores {
        text.push_str(&format!(" {} RMV / RMSE (ratio) |", score.method));
    }
    text.push_str("\n| --- |");
    text.push_str(&" --- |".repeat(scores.len()));
    text.push('\n');
    let bins = scores
        .iter()
        .map(|s| s.metrics.calibration_bins.len())
        .max()
        .unwrap_or(0);
    for bin in 0..bins {
        text.push_str(&format!("| {} |", bin + 1));
        for score in scores {
            match score.metrics.calibration_bins.get(bin) {
                Some(b) => text.push_str(&format!(
                    " {:.4} / {:.4} ({:.2}) |",
                    b.rmv,
                    b.rmse,
                    b.rmse / b.rmv
                )),
                None => text.push_str(" |"),
            }
        }
        text.push('\n');
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::muse::inputs::fit_normalisation;
    use crate::muse::model::{
        CovarianceBase, Modalities, ModelSpec, MuseConfig, MuseMode, TokenLayout,
    };
    use crate::muse::synthetic::mis_scaled_flight;
    use burn::tensor::Device;

    #[test]
    fn the_fitted_covariance_scale_maximises_the_likelihood_and_makes_the_nees_six() {
        // An untrained free-base model predicts the training errors' second
        // moment at every frame: too wide early in a chunk, too narrow late.
        let inputs = StreamInputs::PRETRAINED;
        let training = mis_scaled_flight("training", 300, 0.05, 0.002, 4);
        let held_out = mis_scaled_flight("held out", 300, 0.08, 0.002, 5);
        let windows = evaluation_chunks(&[&training], inputs);
        let chunks = evaluation_chunks(&[&held_out], inputs);
        let spec = ModelSpec {
            mode: MuseMode::NonZeroMean,
            layout: TokenLayout::Concatenated,
            modalities: Modalities::ALL,
            inputs,
            covariance_base: CovarianceBase::Free,
        };
        let config = MuseConfig::paper(spec, fit_normalisation(&windows, inputs), "test".into());
        let mut estimator = MuseEstimator::new(config.init(&Device::flex()), config);
        let metrics = |estimator: &MuseEstimator| {
            UncertaintyMetrics::evaluate(&muse_outcomes(estimator, &chunks)).expect("scored")
        };
        let unscaled = metrics(&estimator);
        let scale = fit_covariance_scale(&estimator, &chunks).expect("fitted");
        assert!(
            (scale - unscaled.mean_nees / 6.0).abs() < 1e-12 && (scale - 1.0).abs() > 0.5,
            "scale {scale}, NEES {}",
            unscaled.mean_nees
        );
        let likelihood_at = |estimator: &mut MuseEstimator, k: f64| {
            estimator.set_covariance_scale(k);
            metrics(estimator).mean_log_likelihood
        };
        let best = likelihood_at(&mut estimator, scale);
        for k in [0.8 * scale, 1.25 * scale, 1.0] {
            let other = likelihood_at(&mut estimator, k);
            assert!(best > other, "LL {best} at {scale}, {other} at {k}");
        }
        estimator.set_covariance_scale(scale);
        let fitted = metrics(&estimator);
        assert!(
            (fitted.mean_nees - 6.0).abs() < 1e-9,
            "NEES {}",
            fitted.mean_nees
        );
        let refitted = fit_covariance_scale(&estimator, &chunks).expect("refitted");
        assert!(
            (refitted - scale).abs() < 1e-9 * scale,
            "{refitted} against {scale}"
        );
    }
}
