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
//!
//! The same chunks of validation flights fit a model's covariance
//! recalibration ([`fit_recalibration`]); the tables here print the
//! metrics, the NEES by block and the ENCE bins.

use nalgebra::Matrix6;
use serde::{Deserialize, Serialize};

use crate::inference::predict::MuseEstimator;
use crate::network::model::{Recalibration, floored_cholesky};
use crate::records::flight::FlightRecord;
use crate::records::window::{StreamInputs, WINDOW_FRAMES, Window, cut_window};
use muse_core::metrics::nees::POSE_DOF;
use muse_core::metrics::uncertainty::{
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

    /// The covariance base of a [`crate::network::model::CovarianceBase::Empirical`]
    /// model: each index's covariance as its floored Cholesky factor,
    /// row-major. The anchor's errors are zero by construction, so index 0
    /// takes index 1's factor rather than the floor's, which would whiten
    /// any mean the network predicts there into a huge residual.
    pub fn cholesky_factors(&self) -> Vec<Vec<f64>> {
        (0..self.covariances.len())
            .map(|k| {
                let values = &self.covariances[k.max(1).min(self.covariances.len() - 1)];
                let factor = floored_cholesky(&Matrix6::from_row_slice(values));
                factor.transpose().as_slice().to_vec()
            })
            .collect()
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
        metrics: UncertaintyMetrics::evaluate(&muse_outcomes(
            estimator,
            chunks,
            estimator.config().normalisation.recalibration,
        ))?,
    });
    Ok(scores)
}

/// MUSE's scored frames of each chunk, its covariances recalibrated by
/// `recalibration`.
fn muse_outcomes(
    estimator: &MuseEstimator,
    chunks: &[Window],
    recalibration: Recalibration,
) -> Vec<Vec<FrameOutcome>> {
    recalibrated_outcomes(
        chunks,
        &network_predictions(estimator, chunks),
        recalibration,
    )
}

/// The scored frames of each chunk under the network's Gaussians `network`
/// recalibrated by `recalibration`.
fn recalibrated_outcomes(
    chunks: &[Window],
    network: &[Vec<Gaussian6>],
    recalibration: Recalibration,
) -> Vec<Vec<FrameOutcome>> {
    chunks
        .iter()
        .zip(network)
        .map(|(window, predictions)| outcomes(window, |i| recalibration.applied(predictions[i])))
        .collect()
}

/// MUSE's Gaussians for each chunk before any recalibration, predicted 32
/// chunks at a time.
fn network_predictions(estimator: &MuseEstimator, chunks: &[Window]) -> Vec<Vec<Gaussian6>> {
    chunks
        .chunks(32)
        .flat_map(|group| {
            let refs: Vec<&Window> = group.iter().collect();
            estimator.predict_batch_with(&refs, Recalibration::NONE)
        })
        .collect()
}

/// Which parts of a [`Recalibration`] [`fit_recalibration`] fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecalibrationFit {
    /// The cross-covariance factor `c` only (scale 1).
    CrossCovariance,
    /// `c` and the scale `s`.
    CrossCovarianceAndScale,
}

/// A fitted recalibration and what it did on the chunks it was fitted on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FittedRecalibration {
    /// The fit.
    pub recalibration: Recalibration,
    /// MUSE's mean log-likelihood on the chunks, without and with it.
    pub log_likelihood: [f64; 2],
    /// MUSE's mean NEES on the chunks, without and with it.
    pub mean_nees: [f64; 2],
}

/// Width of the interval of `c` that the search of [`fit_recalibration`]
/// narrows down to.
const CROSS_COVARIANCE_TOLERANCE: f64 = 1e-4;

/// The [`Recalibration`] of the network's covariances (whatever the model
/// holds now) under which MUSE's mean log-likelihood on `chunks` is
/// highest. For a given `c` the best scale is the mean NEES over the 6
/// degrees of freedom (multiplying every covariance by `s` divides each
/// NEES by `s` and adds `6 ln s` to each `-2 ln p`); `c` is found by a
/// golden-section search over `[0, 1]`, both ends included.
pub fn fit_recalibration(
    estimator: &MuseEstimator,
    chunks: &[Window],
    fit: RecalibrationFit,
) -> Result<FittedRecalibration, UncertaintyError> {
    let network = network_predictions(estimator, chunks);
    let evaluate = |recalibration: Recalibration| {
        UncertaintyMetrics::evaluate(&recalibrated_outcomes(chunks, &network, recalibration))
    };
    let best_at = |cross_covariance: f64| {
        let unscaled = Recalibration {
            scale: 1.0,
            cross_covariance,
        };
        let metrics = evaluate(unscaled)?;
        match fit {
            RecalibrationFit::CrossCovariance => Ok((unscaled, metrics)),
            RecalibrationFit::CrossCovarianceAndScale => {
                let scaled = Recalibration {
                    scale: metrics.mean_nees / POSE_DOF as f64,
                    cross_covariance,
                };
                Ok((scaled, evaluate(scaled)?))
            }
        }
    };
    let likelihood = |fitted: &(Recalibration, UncertaintyMetrics)| fitted.1.mean_log_likelihood;
    let golden = (5f64.sqrt() - 1.0) / 2.0;
    let (mut low, mut high) = (0.0, 1.0);
    let mut left = best_at(high - golden * (high - low))?;
    let mut right = best_at(low + golden * (high - low))?;
    while high - low > CROSS_COVARIANCE_TOLERANCE {
        if likelihood(&left) >= likelihood(&right) {
            high = right.0.cross_covariance;
            right = left;
            left = best_at(high - golden * (high - low))?;
        } else {
            low = left.0.cross_covariance;
            left = right;
            right = best_at(low + golden * (high - low))?;
        }
    }
    let mut best = if likelihood(&left) >= likelihood(&right) {
        left
    } else {
        right
    };
    for end in [0.0, 1.0] {
        let candidate = best_at(end)?;
        if likelihood(&candidate) > likelihood(&best) {
            best = candidate;
        }
    }
    let network_metrics = evaluate(Recalibration::NONE)?;
    Ok(FittedRecalibration {
        recalibration: best.0,
        log_likelihood: [
            network_metrics.mean_log_likelihood,
            best.1.mean_log_likelihood,
        ],
        mean_nees: [network_metrics.mean_nees, best.1.mean_nees],
    })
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
    use crate::inference::predict::untrained_estimator;
    use crate::network::model::CovarianceBase;
    use crate::records::synthetic::mis_scaled_flight;

    fn metrics_with(
        estimator: &MuseEstimator,
        chunks: &[Window],
        recalibration: Recalibration,
    ) -> UncertaintyMetrics {
        UncertaintyMetrics::evaluate(&muse_outcomes(estimator, chunks, recalibration))
            .expect("scored")
    }

    #[test]
    fn the_fitted_scale_maximises_the_likelihood_and_makes_the_nees_six() {
        // An untrained free-base model predicts the training errors' second
        // moment at every frame (no cross-covariance, so `c` does nothing),
        // too narrow for a flight of larger errors.
        let inputs = StreamInputs::PRETRAINED;
        let training = mis_scaled_flight("training", 300, 0.05, 0.002, 4);
        let held_out = mis_scaled_flight("held out", 300, 0.08, 0.002, 5);
        let estimator = untrained_estimator(
            &evaluation_chunks(&[&training], inputs),
            CovarianceBase::Free,
        );
        let chunks = evaluation_chunks(&[&held_out], inputs);
        let unscaled = metrics_with(&estimator, &chunks, Recalibration::NONE);
        let fitted = fit_recalibration(
            &estimator,
            &chunks,
            RecalibrationFit::CrossCovarianceAndScale,
        )
        .expect("fitted");
        let scale = fitted.recalibration.scale;
        assert!(
            (scale - unscaled.mean_nees / 6.0).abs() < 1e-9 * scale && (scale - 1.0).abs() > 0.5,
            "scale {scale}, NEES {}",
            unscaled.mean_nees
        );
        assert_eq!(fitted.log_likelihood[0], unscaled.mean_log_likelihood);
        assert!((fitted.mean_nees[1] - 6.0).abs() < 1e-9, "{fitted:?}");
        for k in [0.8, 1.25, 1.0 / scale] {
            let other = Recalibration {
                scale: k * scale,
                ..fitted.recalibration
            };
            let likelihood = metrics_with(&estimator, &chunks, other).mean_log_likelihood;
            assert!(
                likelihood < fitted.log_likelihood[1],
                "{likelihood} at {other:?}, {fitted:?}"
            );
        }
        let only_cross = fit_recalibration(&estimator, &chunks, RecalibrationFit::CrossCovariance)
            .expect("fitted");
        assert_eq!(only_cross.recalibration.scale, 1.0);
    }

    #[test]
    fn a_too_strong_predicted_correlation_is_weakened_and_the_marginals_kept() {
        // The VIO reports translation and rotation errors 0.95-correlated
        // (axis by axis); the errors are independent. An untrained
        // filter-base model predicts the VIO's covariance.
        let inputs = StreamInputs::PRETRAINED;
        let mut flight = mis_scaled_flight("correlated", 300, 0.0, 0.004, 6);
        let (sigma_t, sigma_r) = (0.004, 0.0004);
        let mut covariance = Matrix6::zeros();
        for k in 0..3 {
            covariance[(k, k)] = sigma_t * sigma_t;
            covariance[(k + 3, k + 3)] = sigma_r * sigma_r;
            covariance[(k, k + 3)] = 0.95 * sigma_t * sigma_r;
            covariance[(k + 3, k)] = 0.95 * sigma_t * sigma_r;
        }
        for frame in &mut flight.frames {
            frame.vio_covariance = covariance;
        }
        let chunks = evaluation_chunks(&[&flight], inputs);
        let estimator = untrained_estimator(&chunks, CovarianceBase::Filter);
        let fitted = fit_recalibration(&estimator, &chunks, RecalibrationFit::CrossCovariance)
            .expect("fitted");
        let c = fitted.recalibration.cross_covariance;
        assert!(c < 0.5, "{fitted:?}");
        assert!(
            fitted.log_likelihood[1] > fitted.log_likelihood[0] + 1.0,
            "{fitted:?}"
        );
        let before = metrics_with(&estimator, &chunks, Recalibration::NONE);
        let after = metrics_with(&estimator, &chunks, fitted.recalibration);
        assert_eq!(after.mean_log_likelihood, fitted.log_likelihood[1]);
        assert!(
            after.mean_nees < before.mean_nees,
            "{} {}",
            after.mean_nees,
            before.mean_nees
        );
        assert_eq!(after.ence, before.ence, "the trace is untouched");
        for block in 0..2 {
            let change = after.mean_block_nees[block] - before.mean_block_nees[block];
            assert!(change.abs() < 1e-9, "block {block} moved by {change}");
        }
        for step in [-0.05, 0.05] {
            let near = Recalibration {
                cross_covariance: (c + step).clamp(0.0, 1.0),
                ..fitted.recalibration
            };
            let likelihood = metrics_with(&estimator, &chunks, near).mean_log_likelihood;
            assert!(
                likelihood <= fitted.log_likelihood[1],
                "{likelihood} at {near:?}, {fitted:?}"
            );
        }
    }
}
