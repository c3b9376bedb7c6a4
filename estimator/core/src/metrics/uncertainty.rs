//! The MUSE paper's evaluation of a predicted Gaussian over SE(3) pose
//! errors: accuracy of the corrected poses, likelihood, consistency (NEES,
//! sigma coverage) and calibration (ENCE), on overlapping chunks of
//! [`CHUNK_FRAMES`] frames, and the empirical-covariance baseline it is
//! compared with ([`EmpiricalGaussians`]).
//!
//! # Conventions (the MUSE paper's, as in [`super::nees`])
//!
//! - The error of an estimate is `xi = log(T_gt * T_hat^-1) = [rho; phi]`
//!   (rho in m, phi in rad, translation first; [`pose_error`]), a left
//!   perturbation in the world frame: `T_gt = exp(xi) * T_hat`.
//! - A prediction is a [`Gaussian6`] `N(mu, Sigma)` over `xi` (`Sigma` in
//!   m^2, m rad, rad^2). The corrected pose is `T' = exp(mu) * T_hat`, which
//!   is the truth when `mu = xi`.
//! - A chunk is a `&[FrameOutcome]`: consecutive frames whose true and
//!   estimated poses are both re-anchored at the chunk's first frame, so
//!   that errors grow from zero within each chunk. [`chunk_starts`] says
//!   where chunks begin.
//!
//! # Metrics
//!
//! Per chunk ([`ChunkMetrics`]): the translation RMSE and the mean geodesic
//! rotation error (GEO) of the corrected poses, the mean log-likelihood
//! (LL) of `xi` under the prediction, the mean NEES and whether it lies in
//! the 95 % band of a consistent estimator, the mean NEES of the
//! translation and of the rotation under their marginals, and the fraction
//! of frames inside the 1, 2 and 3-sigma ellipsoids. Over all chunks
//! ([`UncertaintyMetrics`]): the mean of each per-chunk value, the coverage
//! over all frames, and the ENCE of Levi et al. over all frames ([`ence`])
//! with its bins ([`calibration_bins`], a reliability diagram's points).
//!
//! References: the MUSE paper (eq. 1-3 for the error convention, its
//! evaluation section for the metrics and the empirical baseline);
//! D. Levi, L. Gispan, N. Giladi and E. Fetaya, "Evaluating and Calibrating
//! Uncertainty Prediction in Regression Tasks", *Sensors* 22 (2022), for
//! the ENCE.

use std::f64::consts::TAU;

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use super::nees::{
    CovarianceProblem, POSE_DOF, chi_square_quantile, factorise, mean_nees_band, pose_error,
};
use super::trajectory::ErrorStats;
use crate::lie::{SE3, se3};

/// Frames in one evaluation chunk, the MUSE paper's 100.
pub const CHUNK_FRAMES: usize = 100;

/// Frames between the starts of successive chunks, the MUSE paper's 50
/// (chunks overlap by half).
pub const CHUNK_STRIDE: usize = 50;

/// Bins of the ENCE in [`UncertaintyMetrics::evaluate`].
pub const ENCE_BINS: usize = 10;

/// The probability mass within 1, 2 and 3 standard deviations of a 1-D
/// normal, `erf(k / sqrt(2))`: the coverage of the k-sigma ellipsoids that
/// [`SigmaCoverage`] measures, and what a calibrated prediction attains.
pub const SIGMA_PROBABILITIES: [f64; 3] = [
    0.682_689_492_137_085_9,
    0.954_499_736_103_641_6,
    0.997_300_203_936_739_8,
];

/// What [`EmpiricalGaussians::fit`] adds to each diagonal entry of a fitted
/// covariance, in m^2 for the translation rows and rad^2 for the rotation
/// rows (a standard deviation of 10 um and 10 urad): far below any VIO
/// error, yet enough to keep positive definite a frame index where every
/// chunk has the same error, such as the anchor frame where `xi = 0`.
pub const EMPIRICAL_VARIANCE_FLOOR: f64 = 1e-10;

/// Confidence of the band a chunk's mean NEES is judged against.
const NEES_BAND_CONFIDENCE: f64 = 0.95;

/// Why an uncertainty evaluation or fit could not be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UncertaintyError {
    /// No chunks were given.
    #[error("no chunks to evaluate")]
    NoChunks,
    /// A chunk has no frames.
    #[error("the chunk has no frames")]
    EmptyChunk,
    /// Something is wrong inside one chunk of several.
    #[error("chunk {chunk}: {problem}")]
    InChunk {
        /// 0-based index of the chunk.
        chunk: usize,
        /// What is wrong with it.
        problem: Box<UncertaintyError>,
    },
    /// A covariance cannot be used as a Gaussian's.
    #[error("the covariance of frame {frame} {problem}")]
    BadCovariance {
        /// 0-based index of the frame within its chunk.
        frame: usize,
        /// What is wrong with it.
        problem: CovarianceProblem,
    },
    /// The ENCE was asked for zero bins.
    #[error("the ENCE needs at least one bin")]
    ZeroBins,
    /// There are fewer frames than ENCE bins.
    #[error("{frames} frames cannot fill {bins} ENCE bins; give at least one frame per bin")]
    TooFewFramesForBins {
        /// Frames given.
        frames: usize,
        /// Bins asked for.
        bins: usize,
    },
    /// An ENCE bin's root mean variance is zero or not finite, so its
    /// relative calibration error is undefined.
    #[error("ENCE bin {bin} has a root mean predicted variance of {rmv}, not a positive number")]
    DegenerateBin {
        /// 0-based index of the bin, in order of increasing uncertainty.
        bin: usize,
        /// Its root mean variance.
        rmv: f64,
    },
    /// The chunks to fit have different lengths.
    #[error(
        "chunk {chunk} has {frames} frames but chunk 0 has {expected}; fit chunks of one length"
    )]
    ChunkLengthMismatch {
        /// 0-based index of the first chunk of another length.
        chunk: usize,
        /// Its frames.
        frames: usize,
        /// The frames of chunk 0.
        expected: usize,
    },
    /// Too few chunks to estimate a covariance.
    #[error("fitting needs at least {needed} chunks, got {chunks}")]
    TooFewChunks {
        /// Chunks given.
        chunks: usize,
        /// Chunks needed.
        needed: usize,
    },
}

impl UncertaintyError {
    /// This error, said of chunk `chunk`.
    fn in_chunk(self, chunk: usize) -> Self {
        Self::InChunk {
            chunk,
            problem: Box::new(self),
        }
    }
}

/// A Gaussian over the pose error `xi = [rho; phi]`: the MUSE estimator's
/// output for one frame, or a baseline's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian6 {
    /// The predicted error `mu`, `[rho; phi]` (m, rad).
    pub mean: Vector6<f64>,
    /// The covariance `Sigma` of the error about `mu` (m^2, m rad, rad^2).
    pub covariance: Matrix6<f64>,
}

impl Gaussian6 {
    /// A Gaussian with mean zero, as a filter's own covariance is.
    pub fn zero_mean(covariance: Matrix6<f64>) -> Self {
        Self {
            mean: Vector6::zeros(),
            covariance,
        }
    }

    /// The log of the multivariate normal density at `error`,
    /// `-0.5 ((xi - mu)^T Sigma^-1 (xi - mu) + ln det Sigma + 6 ln 2 pi)`, by a
    /// Cholesky factorisation. Its value depends on the units (m, rad) of
    /// the density.
    pub fn log_likelihood(&self, error: &Vector6<f64>) -> Result<f64, CovarianceProblem> {
        self.density_terms(error)
            .map(|terms| terms.log_likelihood())
    }

    /// The NEES of `error` under this Gaussian, the squared Mahalanobis
    /// distance `(xi - mu)^T Sigma^-1 (xi - mu)`: chi-square with 6 degrees
    /// of freedom when `error` is drawn from this Gaussian.
    pub fn nees(&self, error: &Vector6<f64>) -> Result<f64, CovarianceProblem> {
        self.density_terms(error)
            .map(|terms| terms.mahalanobis_squared)
    }

    /// The NEES of the translation and of the rotation part of `error`
    /// under their marginals, `(x - m)^T S^-1 (x - m)` with `S` the 3x3
    /// block of `Sigma`: each chi-square with 3 degrees of freedom when
    /// `error` is drawn from this Gaussian. Both near 3 while the 6-DoF
    /// NEES is well above 6 means the predicted correlation between
    /// translation and rotation errors is stronger than the errors'.
    pub fn block_nees(&self, error: &Vector6<f64>) -> Result<[f64; 2], CovarianceProblem> {
        let residual = error - self.mean;
        let block = |start: usize| {
            let covariance: Matrix3<f64> = self.covariance.fixed_view::<3, 3>(start, start).into();
            let part: Vector3<f64> = residual.fixed_rows::<3>(start).into();
            let cholesky = covariance
                .cholesky()
                .ok_or(CovarianceProblem::NotPositiveDefinite)?;
            Ok(part.dot(&cholesky.solve(&part)))
        };
        Ok([block(0)?, block(3)?])
    }

    /// The scalar uncertainty `sqrt(tr Sigma)` that the ENCE bins by. It
    /// adds m^2 and rad^2 as the MUSE paper does, so the translation
    /// dominates for errors of centimetres and milliradians.
    pub fn uncertainty(&self) -> f64 {
        self.covariance.trace().sqrt()
    }

    fn density_terms(&self, error: &Vector6<f64>) -> Result<DensityTerms, CovarianceProblem> {
        let cholesky = factorise(&self.covariance)?;
        let whitened = cholesky
            .l_dirty()
            .solve_lower_triangular(&(error - self.mean))
            .ok_or(CovarianceProblem::NotPositiveDefinite)?;
        Ok(DensityTerms {
            mahalanobis_squared: whitened.norm_squared(),
            ln_determinant: cholesky.ln_determinant(),
        })
    }
}

/// The parts of a Gaussian log density that depend on the covariance.
struct DensityTerms {
    /// `(xi - mu)^T Sigma^-1 (xi - mu)`.
    mahalanobis_squared: f64,
    /// `ln det Sigma`.
    ln_determinant: f64,
}

impl DensityTerms {
    fn log_likelihood(&self) -> f64 {
        -0.5 * (self.mahalanobis_squared + self.ln_determinant + POSE_DOF as f64 * TAU.ln())
    }
}

/// One frame of a chunk: the truth, the estimate and the prediction of the
/// estimate's error. Both poses are `world_from_body` in one world frame,
/// re-anchored at the chunk's first frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameOutcome {
    /// The ground-truth pose.
    pub world_from_body_true: SE3,
    /// The estimator's (VIO's) pose.
    pub world_from_body_estimate: SE3,
    /// The predicted Gaussian over the error of the estimate.
    pub prediction: Gaussian6,
}

impl FrameOutcome {
    /// The error of the estimate, `xi = log(T_gt * T_hat^-1)` (m, rad).
    pub fn error(&self) -> Vector6<f64> {
        pose_error(&self.world_from_body_true, &self.world_from_body_estimate)
    }

    /// The estimate corrected by the predicted mean, `exp(mu) * T_hat`.
    pub fn world_from_body_corrected(&self) -> SE3 {
        se3::exp(&self.prediction.mean) * self.world_from_body_estimate
    }
}

/// The start indices of the chunks of `chunk_len` frames, `stride` frames
/// apart, that fit in a sequence of `frames` frames; a partial chunk at the
/// end is left out. Empty when `chunk_len` or `stride` is zero or the
/// sequence is shorter than a chunk. The MUSE paper uses [`CHUNK_FRAMES`]
/// and [`CHUNK_STRIDE`].
pub fn chunk_starts(frames: usize, chunk_len: usize, stride: usize) -> Vec<usize> {
    if chunk_len == 0 || stride == 0 || frames < chunk_len {
        return Vec::new();
    }
    (0..=frames - chunk_len).step_by(stride).collect()
}

/// The fractions of frames whose NEES lies inside the 1, 2 and 3-sigma
/// ellipsoids of their prediction: at or below the chi-square(6) quantile
/// of [`SIGMA_PROBABILITIES`] (7.04, 12.85 and 20.06). A
/// calibrated prediction covers 0.683, 0.954 and 0.997; less means
/// over-confidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmaCoverage {
    /// Fraction inside the 1-sigma ellipsoid.
    pub one_sigma: f64,
    /// Fraction inside the 2-sigma ellipsoid.
    pub two_sigma: f64,
    /// Fraction inside the 3-sigma ellipsoid.
    pub three_sigma: f64,
}

impl SigmaCoverage {
    /// The coverage of `nees` values (at least one).
    fn of(nees: &[f64]) -> Self {
        let fraction_below = |probability: f64| {
            let threshold = chi_square_quantile(probability, POSE_DOF as f64)
                .expect("a probability in (0, 1) with 6 DoF has a quantile");
            nees.iter().filter(|&&value| value <= threshold).count() as f64 / nees.len() as f64
        };
        let [one, two, three] = SIGMA_PROBABILITIES;
        Self {
            one_sigma: fraction_below(one),
            two_sigma: fraction_below(two),
            three_sigma: fraction_below(three),
        }
    }
}

/// The metrics of one chunk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChunkMetrics {
    /// Frames in the chunk.
    pub frames: usize,
    /// Root mean square position error of the corrected poses
    /// `exp(mu) T_hat` against the truth, m.
    pub translation_rmse_m: f64,
    /// Mean geodesic rotation error of the corrected poses,
    /// `arccos((tr(R' R_gt^T) - 1) / 2)`, rad (GEO).
    pub mean_rotation_geodesic_rad: f64,
    /// Mean log-likelihood of the errors under their predictions (LL; for
    /// densities in m and rad).
    pub mean_log_likelihood: f64,
    /// Mean NEES of the errors under their predictions (6 when calibrated).
    pub mean_nees: f64,
    /// Mean NEES of the translation and of the rotation errors under their
    /// marginals ([`Gaussian6::block_nees`]; 3 each when calibrated).
    pub mean_block_nees: [f64; 2],
    /// Whether [`ChunkMetrics::mean_nees`] lies in the two-sided 95 % band
    /// of the mean of `frames` independent chi-square(6) values
    /// ([`mean_nees_band`]).
    pub nees_in_band_95: bool,
    /// The frames inside the sigma ellipsoids.
    pub coverage: SigmaCoverage,
}

impl ChunkMetrics {
    /// The metrics of `chunk` (see the module doc). A covariance that cannot
    /// be factorised is an error naming its frame.
    pub fn evaluate(chunk: &[FrameOutcome]) -> Result<Self, UncertaintyError> {
        let scores = score_chunk(chunk)?;
        Ok(Self::from_scores(&scores))
    }

    /// The metrics of a chunk's scored frames (at least one).
    fn from_scores(scores: &[FrameScores]) -> Self {
        let stats = |value: fn(&FrameScores) -> f64| {
            ErrorStats::from_errors(&scores.iter().map(value).collect::<Vec<_>>())
                .expect("a chunk has at least one frame")
        };
        let nees: Vec<f64> = scores.iter().map(|score| score.nees).collect();
        let mean_nees = nees.iter().sum::<f64>() / nees.len() as f64;
        let mean_block_nees = [0, 1].map(|part| {
            scores
                .iter()
                .map(|score| score.block_nees[part])
                .sum::<f64>()
                / scores.len() as f64
        });
        let band = mean_nees_band(scores.len(), POSE_DOF, NEES_BAND_CONFIDENCE)
            .expect("at least one sample of 6 DoF at 95 % has a band");
        Self {
            frames: scores.len(),
            translation_rmse_m: stats(|score| score.translation_error_m).rmse,
            mean_rotation_geodesic_rad: stats(|score| score.rotation_geodesic_rad).mean,
            mean_log_likelihood: stats(|score| score.log_likelihood).mean,
            mean_nees,
            mean_block_nees,
            nees_in_band_95: band.contains(mean_nees),
            coverage: SigmaCoverage::of(&nees),
        }
    }
}

/// The metrics of a set of chunks, as the MUSE paper tabulates them.
#[derive(Debug, Clone, PartialEq)]
pub struct UncertaintyMetrics {
    /// Mean over chunks of [`ChunkMetrics::translation_rmse_m`], m.
    pub translation_rmse_m: f64,
    /// Mean over chunks of [`ChunkMetrics::mean_rotation_geodesic_rad`],
    /// rad (GEO).
    pub mean_rotation_geodesic_rad: f64,
    /// Mean over chunks of [`ChunkMetrics::mean_log_likelihood`] (LL).
    pub mean_log_likelihood: f64,
    /// Mean over chunks of [`ChunkMetrics::mean_nees`].
    pub mean_nees: f64,
    /// Mean over chunks of [`ChunkMetrics::mean_block_nees`]: translation,
    /// rotation.
    pub mean_block_nees: [f64; 2],
    /// Fraction of chunks whose mean NEES lies in its 95 % band (0.95 when
    /// calibrated and the frames independent).
    pub fraction_chunks_nees_in_band_95: f64,
    /// The coverage of the sigma ellipsoids over all frames of all chunks.
    pub coverage: SigmaCoverage,
    /// The ENCE over all frames of all chunks with [`ENCE_BINS`] bins
    /// ([`ence`]; 0 when calibrated).
    pub ence: f64,
    /// Its bins, in increasing predicted uncertainty.
    pub calibration_bins: Vec<CalibrationBin>,
    /// Frames over all chunks (a frame in two overlapping chunks counts
    /// twice: its error differs with the anchor).
    pub frames: usize,
    /// The metrics of each chunk, in input order.
    pub per_chunk: Vec<ChunkMetrics>,
}

impl UncertaintyMetrics {
    /// The metrics of `chunks` (see the module doc). Errors name the chunk
    /// and frame at fault; fewer frames in all than [`ENCE_BINS`] is an
    /// error.
    pub fn evaluate<C: AsRef<[FrameOutcome]>>(chunks: &[C]) -> Result<Self, UncertaintyError> {
        if chunks.is_empty() {
            return Err(UncertaintyError::NoChunks);
        }
        let mut per_chunk = Vec::with_capacity(chunks.len());
        let mut nees = Vec::new();
        let mut calibration = Vec::new();
        for (index, chunk) in chunks.iter().enumerate() {
            let scores = score_chunk(chunk.as_ref()).map_err(|error| error.in_chunk(index))?;
            per_chunk.push(ChunkMetrics::from_scores(&scores));
            nees.extend(scores.iter().map(|score| score.nees));
            calibration.extend(scores.iter().map(|score| score.calibration));
        }
        let mean_over_chunks = |value: fn(&ChunkMetrics) -> f64| {
            per_chunk.iter().map(value).sum::<f64>() / per_chunk.len() as f64
        };
        let in_band = per_chunk
            .iter()
            .filter(|chunk| chunk.nees_in_band_95)
            .count();
        let bins = calibration_bins(&calibration, ENCE_BINS)?;
        Ok(Self {
            translation_rmse_m: mean_over_chunks(|chunk| chunk.translation_rmse_m),
            mean_rotation_geodesic_rad: mean_over_chunks(|chunk| chunk.mean_rotation_geodesic_rad),
            mean_log_likelihood: mean_over_chunks(|chunk| chunk.mean_log_likelihood),
            mean_nees: mean_over_chunks(|chunk| chunk.mean_nees),
            mean_block_nees: [
                mean_over_chunks(|chunk| chunk.mean_block_nees[0]),
                mean_over_chunks(|chunk| chunk.mean_block_nees[1]),
            ],
            fraction_chunks_nees_in_band_95: in_band as f64 / per_chunk.len() as f64,
            coverage: SigmaCoverage::of(&nees),
            ence: ence_of_bins(&bins),
            calibration_bins: bins,
            frames: nees.len(),
            per_chunk,
        })
    }
}

/// What one frame contributes to the metrics.
struct FrameScores {
    nees: f64,
    /// Translation, rotation ([`Gaussian6::block_nees`]).
    block_nees: [f64; 2],
    log_likelihood: f64,
    /// `|t' - t_gt|` of the corrected pose, m.
    translation_error_m: f64,
    /// Geodesic angle between the corrected and true rotations, rad.
    rotation_geodesic_rad: f64,
    calibration: CalibrationSample,
}

/// Scores every frame of `chunk`; an empty chunk or a bad covariance is an
/// error.
fn score_chunk(chunk: &[FrameOutcome]) -> Result<Vec<FrameScores>, UncertaintyError> {
    if chunk.is_empty() {
        return Err(UncertaintyError::EmptyChunk);
    }
    chunk
        .iter()
        .enumerate()
        .map(|(frame, outcome)| {
            let error = outcome.error();
            let bad = |problem| UncertaintyError::BadCovariance { frame, problem };
            let terms = outcome.prediction.density_terms(&error).map_err(bad)?;
            let block_nees = outcome.prediction.block_nees(&error).map_err(bad)?;
            let corrected = outcome.world_from_body_corrected();
            let truth = &outcome.world_from_body_true;
            Ok(FrameScores {
                nees: terms.mahalanobis_squared,
                block_nees,
                log_likelihood: terms.log_likelihood(),
                translation_error_m: (corrected.translation.vector - truth.translation.vector)
                    .norm(),
                rotation_geodesic_rad: rotation_geodesic_rad(&corrected, truth),
                calibration: CalibrationSample::new(&outcome.prediction, &error),
            })
        })
        .collect()
}

/// `arccos((tr(R_a R_b^T) - 1) / 2)`, rad, the argument clamped to
/// `[-1, 1]` against rounding. Near zero the arccos resolves angles only
/// down to about 1e-8 rad.
fn rotation_geodesic_rad(a: &SE3, b: &SE3) -> f64 {
    let relative = a.rotation.to_rotation_matrix() * b.rotation.to_rotation_matrix().transpose();
    ((relative.matrix().trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
}

/// One frame's predicted spread and actual residual, what the ENCE bins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationSample {
    /// `u^2 = tr Sigma` (m^2 plus rad^2, as the MUSE paper adds them).
    pub predicted_variance: f64,
    /// `|xi - mu|^2` (m^2 plus rad^2).
    pub squared_error: f64,
}

impl CalibrationSample {
    /// The sample of `error` (`xi`, m and rad) under `prediction`.
    pub fn new(prediction: &Gaussian6, error: &Vector6<f64>) -> Self {
        Self {
            predicted_variance: prediction.covariance.trace(),
            squared_error: (error - prediction.mean).norm_squared(),
        }
    }
}

/// One bin of the ENCE: root mean predicted variance and root mean squared
/// error of its samples (m plus rad, as the MUSE paper adds them); equal
/// when the bin is calibrated. Plotted against each other, the bins make a
/// reliability diagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationBin {
    /// `RMV = sqrt(mean u^2)`, `u^2 = tr Sigma`.
    pub rmv: f64,
    /// `RMSE = sqrt(mean |xi - mu|^2)`.
    pub rmse: f64,
    /// Samples in the bin.
    pub samples: usize,
}

/// The bins of the ENCE (Levi et al. 2022): the samples sorted by their
/// uncertainty `u = sqrt(tr Sigma)` and split into `bins` bins of
/// `n / bins` samples (the last also takes the remainder), in increasing
/// `u`. Fewer samples than bins, zero bins, or a bin of zero predicted
/// variance is an error.
pub fn calibration_bins(
    samples: &[CalibrationSample],
    bins: usize,
) -> Result<Vec<CalibrationBin>, UncertaintyError> {
    if bins == 0 {
        return Err(UncertaintyError::ZeroBins);
    }
    if samples.len() < bins {
        return Err(UncertaintyError::TooFewFramesForBins {
            frames: samples.len(),
            bins,
        });
    }
    let mut sorted = samples.to_vec();
    sorted.sort_by(|a, b| a.predicted_variance.total_cmp(&b.predicted_variance));
    let per_bin = samples.len() / bins;
    (0..bins)
        .map(|bin| {
            let end = if bin + 1 == bins {
                sorted.len()
            } else {
                (bin + 1) * per_bin
            };
            let members = &sorted[bin * per_bin..end];
            let root_mean = |value: fn(&CalibrationSample) -> f64| {
                (members.iter().map(value).sum::<f64>() / members.len() as f64).sqrt()
            };
            let rmv = root_mean(|sample| sample.predicted_variance);
            if !(rmv > 0.0 && rmv.is_finite()) {
                return Err(UncertaintyError::DegenerateBin { bin, rmv });
            }
            Ok(CalibrationBin {
                rmv,
                rmse: root_mean(|sample| sample.squared_error),
                samples: members.len(),
            })
        })
        .collect()
}

/// The expected normalised calibration error (Levi et al. 2022, as the MUSE
/// paper uses it) over the bins of [`calibration_bins`]:
/// `ENCE = mean_j |RMSE(j) - RMV(j)| / RMV(j)`. 0 for a calibrated
/// prediction; a prediction whose every sigma is twice the true one scores
/// 0.5. Errors as [`calibration_bins`].
pub fn ence(samples: &[CalibrationSample], bins: usize) -> Result<f64, UncertaintyError> {
    Ok(ence_of_bins(&calibration_bins(samples, bins)?))
}

/// The ENCE of bins (at least one).
fn ence_of_bins(bins: &[CalibrationBin]) -> f64 {
    bins.iter()
        .map(|bin| (bin.rmse - bin.rmv).abs() / bin.rmv)
        .sum::<f64>()
        / bins.len() as f64
}

/// How [`EmpiricalGaussians::fit`] sets the mean of each frame index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmpiricalMean {
    /// The sample mean of the training errors at that index.
    Fitted,
    /// Zero, as a filter's covariance assumes.
    Zero,
}

/// The MUSE paper's empirical-covariance baseline: "we fit a Gaussian
/// distribution at each timestep throughout the sample of chunks". For each
/// frame index `k` within a chunk, one Gaussian over the `k`-th error of
/// all training chunks, used as the prediction for frame `k` of every
/// chunk.
#[derive(Debug, Clone, PartialEq)]
pub struct EmpiricalGaussians {
    per_index: Vec<Gaussian6>,
}

impl EmpiricalGaussians {
    /// Fits one Gaussian per frame index to `chunks`, each the errors
    /// `xi = [rho; phi]` (m, rad) of one training chunk, all of one length.
    /// With [`EmpiricalMean::Fitted`] the covariance is the unbiased sample
    /// covariance about the sample mean (divisor `n - 1`, at least two
    /// chunks); with [`EmpiricalMean::Zero`] it is the unbiased second
    /// moment about zero (divisor `n`, at least one chunk). Either way
    /// [`EMPIRICAL_VARIANCE_FLOOR`] is added to the diagonal. An error names
    /// an empty input, a chunk of another length, or the frame index whose
    /// covariance cannot be factorised (a non-finite error).
    pub fn fit<C: AsRef<[Vector6<f64>]>>(
        chunks: &[C],
        mean: EmpiricalMean,
    ) -> Result<Self, UncertaintyError> {
        let first = chunks.first().ok_or(UncertaintyError::NoChunks)?.as_ref();
        if first.is_empty() {
            return Err(UncertaintyError::EmptyChunk.in_chunk(0));
        }
        if let Some((chunk, other)) = chunks
            .iter()
            .enumerate()
            .find(|(_, chunk)| chunk.as_ref().len() != first.len())
        {
            return Err(UncertaintyError::ChunkLengthMismatch {
                chunk,
                frames: other.as_ref().len(),
                expected: first.len(),
            });
        }
        let needed = match mean {
            EmpiricalMean::Fitted => 2,
            EmpiricalMean::Zero => 1,
        };
        if chunks.len() < needed {
            return Err(UncertaintyError::TooFewChunks {
                chunks: chunks.len(),
                needed,
            });
        }
        // n - 1 when the mean is estimated, n when it is known.
        let divisor = (chunks.len() + 1 - needed) as f64;
        let per_index = (0..first.len())
            .map(|frame| {
                let errors = || chunks.iter().map(|chunk| chunk.as_ref()[frame]);
                let centre = match mean {
                    EmpiricalMean::Fitted => errors().sum::<Vector6<f64>>() / chunks.len() as f64,
                    EmpiricalMean::Zero => Vector6::zeros(),
                };
                let scatter = errors()
                    .map(|error| {
                        let deviation = error - centre;
                        deviation * deviation.transpose()
                    })
                    .sum::<Matrix6<f64>>();
                let covariance = scatter / divisor + Matrix6::identity() * EMPIRICAL_VARIANCE_FLOOR;
                factorise(&covariance)
                    .map_err(|problem| UncertaintyError::BadCovariance { frame, problem })?;
                Ok(Gaussian6 {
                    mean: centre,
                    covariance,
                })
            })
            .collect::<Result<Vec<_>, UncertaintyError>>()?;
        Ok(Self { per_index })
    }

    /// The prediction for frame `frame` of a chunk; `None` past the fitted
    /// chunk length.
    pub fn prediction(&self, frame: usize) -> Option<&Gaussian6> {
        self.per_index.get(frame)
    }

    /// The chunk length the Gaussians were fitted for.
    pub fn frames_per_chunk(&self) -> usize {
        self.per_index.len()
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, Vector3};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::lie::so3;

    /// A standard normal draw (Box-Muller), so the tests need no
    /// distribution crate.
    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        let u: f64 = rng.random::<f64>().max(1e-300);
        let v: f64 = rng.random();
        (-2.0 * u.ln()).sqrt() * (TAU * v).cos()
    }

    /// A correlated covariance with standard deviations near `scales`.
    fn correlated_covariance(rng: &mut ChaCha8Rng, scales: &Vector6<f64>) -> Matrix6<f64> {
        let mixing = Matrix6::from_fn(|r, c| {
            if r == c {
                1.0
            } else {
                rng.random_range(-0.3..0.3)
            }
        });
        let factor = Matrix6::from_diagonal(scales) * mixing;
        factor * factor.transpose()
    }

    /// Centimetre and milliradian scales, as a VIO's pose errors have.
    fn vio_scales() -> Vector6<f64> {
        Vector6::new(0.05, 0.03, 0.08, 0.002, 0.004, 0.01)
    }

    /// A draw from `N(mean, covariance)`.
    fn draw(rng: &mut ChaCha8Rng, mean: &Vector6<f64>, covariance: &Matrix6<f64>) -> Vector6<f64> {
        let factor = covariance.cholesky().expect("positive definite").l();
        mean + factor * Vector6::from_fn(|_, _| gaussian(rng))
    }

    fn random_pose(rng: &mut ChaCha8Rng) -> SE3 {
        SE3::from_parts(
            Translation3::from(Vector3::from_fn(|_, _| rng.random_range(-5.0..5.0))),
            so3::exp(&Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0))),
        )
    }

    /// A frame whose estimate has error exactly `error`:
    /// `T_hat = exp(xi)^-1 * T_gt`.
    fn frame_with_error(truth: SE3, error: &Vector6<f64>, prediction: Gaussian6) -> FrameOutcome {
        FrameOutcome {
            world_from_body_true: truth,
            world_from_body_estimate: se3::exp(error).inverse() * truth,
            prediction,
        }
    }

    /// The closed form with a general inverse and determinant (LU), not
    /// the Cholesky factor the implementation uses.
    fn closed_form_log_likelihood(
        error: &Vector6<f64>,
        mean: &Vector6<f64>,
        covariance: &Matrix6<f64>,
    ) -> f64 {
        let d = error - mean;
        let inverse = covariance.try_inverse().expect("invertible");
        -0.5 * ((d.transpose() * inverse * d)[(0, 0)]
            + covariance.determinant().ln()
            + 6.0 * TAU.ln())
    }

    #[test]
    fn log_likelihood_is_the_closed_form_for_diagonal_and_full_covariances() {
        // The standard normal at its mean: -3 ln(2 pi).
        let standard = Gaussian6::zero_mean(Matrix6::identity());
        let got = standard.log_likelihood(&Vector6::zeros()).expect("PD");
        assert!((got + 3.0 * TAU.ln()).abs() < 1e-14, "{got}");

        // Diagonal: -0.5 (sum (d_i / s_i)^2 + sum ln s_i^2 + 6 ln 2 pi) by hand.
        let sigmas = Vector6::new(0.1, 0.2, 0.3, 0.01, 0.02, 0.03);
        let mean = Vector6::new(0.01, 0.0, -0.02, 0.001, 0.0, 0.0);
        let diagonal = Gaussian6 {
            mean,
            covariance: Matrix6::from_diagonal(&sigmas.component_mul(&sigmas)),
        };
        let error = mean + Vector6::new(0.1, -0.4, 0.0, 0.02, 0.0, -0.03);
        // (d_i / s_i)^2 = 1, 4, 0, 4, 0, 1.
        let by_hand =
            -0.5 * (10.0 + sigmas.iter().map(|s| (s * s).ln()).sum::<f64>() + 6.0 * TAU.ln());
        let got = diagonal.log_likelihood(&error).expect("PD");
        assert!((got - by_hand).abs() < 1e-12, "{got} vs {by_hand}");
        assert!((diagonal.nees(&error).expect("PD") - 10.0).abs() < 1e-12);
        assert!(
            (got - closed_form_log_likelihood(&error, &mean, &diagonal.covariance)).abs() < 1e-12
        );

        // Full, correlated covariances: against the LU closed form, to 1e-10
        // relative (the determinants reach 1e-20, so the logs are large).
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let mut checked = 0;
        for _ in 0..50 {
            let covariance = correlated_covariance(&mut rng, &vio_scales());
            let mean = Vector6::from_fn(|_, _| rng.random_range(-0.01..0.01));
            let error = draw(&mut rng, &mean, &covariance);
            let prediction = Gaussian6 { mean, covariance };
            let got = prediction.log_likelihood(&error).expect("PD");
            let expected = closed_form_log_likelihood(&error, &mean, &covariance);
            assert!(
                (got - expected).abs() < 1e-10 * expected.abs().max(1.0),
                "{got} vs {expected}"
            );
            checked += 1;
        }
        assert!(checked >= 3, "the property needs samples");
    }

    #[test]
    fn uncertainty_is_the_root_of_the_covariance_trace() {
        let covariance = Matrix6::from_diagonal(&Vector6::new(1.0, 4.0, 4.0, 2.0, 3.0, 2.0));
        assert_eq!(Gaussian6::zero_mean(covariance).uncertainty(), 4.0);
    }

    /// `chunks` chunks of `frames` frames whose errors are drawn from their
    /// own predictions: a correlated covariance and a non-zero mean per
    /// frame.
    fn calibrated_chunks(chunks: usize, frames: usize, seed: u64) -> Vec<Vec<FrameOutcome>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..chunks)
            .map(|_| {
                (0..frames)
                    .map(|_| {
                        let covariance = correlated_covariance(&mut rng, &vio_scales());
                        let mean = Vector6::from_fn(|_, _| rng.random_range(-0.02..0.02));
                        let error = draw(&mut rng, &mean, &covariance);
                        frame_with_error(
                            random_pose(&mut rng),
                            &error,
                            Gaussian6 { mean, covariance },
                        )
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn calibrated_predictions_have_mean_nees_six_and_nominal_sigma_coverage() {
        // Seed 41, 200 chunks of 100 frames, N = 20000: the mean of N
        // chi-square(6) values has standard deviation sqrt(12 / N) = 0.0245,
        // the coverages binomial deviations of 0.0033, 0.0015 and 0.0004;
        // each tolerance is about 5 of them. The fraction of chunks in the
        // band has deviation sqrt(0.95 * 0.05 / 200) = 0.015.
        let chunks = calibrated_chunks(200, CHUNK_FRAMES, 41);
        let metrics = UncertaintyMetrics::evaluate(&chunks).expect("evaluates");
        assert_eq!(metrics.frames, 20_000);
        assert_eq!(metrics.per_chunk.len(), 200);
        assert!(
            (metrics.mean_nees - 6.0).abs() < 0.12,
            "{}",
            metrics.mean_nees
        );
        // Each block's mean of N chi-square(3): deviation sqrt(6 / N) = 0.017.
        for block in metrics.mean_block_nees {
            assert!((block - 3.0).abs() < 0.09, "{:?}", metrics.mean_block_nees);
        }
        let coverage = metrics.coverage;
        assert!((coverage.one_sigma - 0.6827).abs() < 0.015, "{coverage:?}");
        assert!((coverage.two_sigma - 0.9545).abs() < 0.0075, "{coverage:?}");
        assert!(
            (coverage.three_sigma - 0.9973).abs() < 0.002,
            "{coverage:?}"
        );
        assert!(
            (metrics.fraction_chunks_nees_in_band_95 - 0.95).abs() < 0.06,
            "{}",
            metrics.fraction_chunks_nees_in_band_95
        );
        // E[LL] = -0.5 (6 + E[ln det Sigma] + 6 ln 2 pi); the sampling
        // deviation of the mean is 0.5 sqrt(12 / N) = 0.012.
        let mean_ln_det = chunks
            .iter()
            .flatten()
            .map(|frame| frame.prediction.covariance.determinant().ln())
            .sum::<f64>()
            / 20_000.0;
        let expected_ll = -0.5 * (6.0 + mean_ln_det + 6.0 * TAU.ln());
        assert!(
            (metrics.mean_log_likelihood - expected_ll).abs() < 0.06,
            "{} vs {expected_ll}",
            metrics.mean_log_likelihood
        );
        assert!(metrics.ence < 0.05, "{}", metrics.ence);
        // The aggregate is the mean of the chunks.
        let mean_rmse = metrics
            .per_chunk
            .iter()
            .map(|chunk| chunk.translation_rmse_m)
            .sum::<f64>()
            / 200.0;
        assert!((metrics.translation_rmse_m - mean_rmse).abs() < 1e-15);
    }

    #[test]
    fn block_nees_uses_the_marginals_and_misses_a_wrong_correlation() {
        // x and phi_x predicted 0.9-correlated; an error against the
        // correlation is ordinary in each block (NEES 1 each) but far out
        // jointly: [1 -1] [[1 .9] [.9 1]]^-1 [1 -1]^T = 3.8 / 0.19 = 20.
        let mut covariance = Matrix6::identity();
        covariance[(0, 3)] = 0.9;
        covariance[(3, 0)] = 0.9;
        let prediction = Gaussian6 {
            mean: Vector6::zeros(),
            covariance,
        };
        let error = Vector6::new(1.0, 0.0, 0.0, -1.0, 0.0, 0.0);
        let [translation, rotation] = prediction.block_nees(&error).expect("SPD");
        assert!((translation - 1.0).abs() < 1e-12, "{translation}");
        assert!((rotation - 1.0).abs() < 1e-12, "{rotation}");
        let full = prediction.nees(&error).expect("SPD");
        assert!((full - 20.0).abs() < 1e-9, "{full}");
        // The mean is subtracted, and each block scales with its variance.
        let shifted = Gaussian6 {
            mean: Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 2.0),
            covariance: Matrix6::from_diagonal(&Vector6::new(4.0, 4.0, 4.0, 1.0, 1.0, 1.0)),
        };
        let [translation, rotation] = shifted
            .block_nees(&Vector6::new(2.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            .expect("SPD");
        assert!((translation - 1.0).abs() < 1e-12, "{translation}");
        assert!((rotation - 4.0).abs() < 1e-12, "{rotation}");
    }

    #[test]
    fn sigma_coverage_counts_nees_at_or_below_the_chi_square_6_quantiles() {
        // The quantiles are 7.04, 12.85 and 20.06: each pair straddles one.
        let coverage = SigmaCoverage::of(&[7.0, 7.1, 12.8, 12.9, 20.0, 20.1]);
        assert_eq!(coverage.one_sigma, 1.0 / 6.0);
        assert_eq!(coverage.two_sigma, 3.0 / 6.0);
        assert_eq!(coverage.three_sigma, 5.0 / 6.0);
    }

    #[test]
    fn ence_is_near_zero_when_calibrated_and_one_half_when_sigma_is_doubled() {
        // Seed 51, 20000 frames, each with its own scale (log-uniform over a
        // factor 10), so the bins differ in uncertainty. Each bin holds
        // 2000 frames, where RMSE / RMV has a sampling deviation near 0.015.
        let mut rng = ChaCha8Rng::seed_from_u64(51);
        let base = correlated_covariance(&mut rng, &vio_scales());
        let mut calibrated = Vec::new();
        let mut doubled_sigma = Vec::new();
        for _ in 0..20_000 {
            let scale = rng.random_range(0.3f64.ln()..3.0f64.ln()).exp();
            let covariance = base * (scale * scale);
            let mean = Vector6::from_fn(|_, _| rng.random_range(-0.05..0.05));
            let error = draw(&mut rng, &mean, &covariance);
            let truthful = Gaussian6 { mean, covariance };
            let timid = Gaussian6 {
                mean,
                covariance: covariance * 4.0,
            };
            calibrated.push(CalibrationSample::new(&truthful, &error));
            doubled_sigma.push(CalibrationSample::new(&timid, &error));
        }
        let calibrated_ence = ence(&calibrated, ENCE_BINS).expect("enough frames");
        assert!(calibrated_ence < 0.05, "{calibrated_ence}");
        // RMSE / RMV = 0.5 in every bin: |0.5 - 1| / 1.
        let doubled_ence = ence(&doubled_sigma, ENCE_BINS).expect("enough frames");
        assert!((doubled_ence - 0.5).abs() < 0.02, "{doubled_ence}");
    }

    #[test]
    fn ence_bins_by_sorted_uncertainty_and_the_last_bin_takes_the_remainder() {
        let sample = |predicted_variance, squared_error| CalibrationSample {
            predicted_variance,
            squared_error,
        };
        // Two bins of two, given out of order: RMV 1 and 2, RMSE 1 and 1.
        let samples = [
            sample(4.0, 1.0),
            sample(1.0, 1.0),
            sample(4.0, 1.0),
            sample(1.0, 1.0),
        ];
        let got = ence(&samples, 2).expect("enough frames");
        assert!((got - 0.25).abs() < 1e-15, "{got}");
        // Five samples in two bins: {1, 1} and {9, 9, 9}; the last has
        // RMV 3, RMSE sqrt((0 + 0 + 36) / 3) = sqrt(12).
        let samples = [
            sample(9.0, 0.0),
            sample(1.0, 1.0),
            sample(9.0, 36.0),
            sample(1.0, 1.0),
            sample(9.0, 0.0),
        ];
        let got = ence(&samples, 2).expect("enough frames");
        let expected = 0.5 * (12f64.sqrt() - 3.0) / 3.0;
        assert!((got - expected).abs() < 1e-15, "{got} vs {expected}");
        let bins = calibration_bins(&samples, 2).expect("enough frames");
        let bin = |rmv, rmse, samples| CalibrationBin { rmv, rmse, samples };
        assert_eq!(bins, vec![bin(1.0, 1.0, 2), bin(3.0, 12f64.sqrt(), 3)]);
    }

    #[test]
    fn a_mean_equal_to_the_error_corrects_the_estimate_and_a_zero_mean_leaves_it() {
        let mut rng = ChaCha8Rng::seed_from_u64(61);
        let covariance = correlated_covariance(&mut rng, &vio_scales());
        let truths: Vec<SE3> = (0..50).map(|_| random_pose(&mut rng)).collect();
        let errors: Vec<Vector6<f64>> = (0..50)
            .map(|_| {
                let rho = Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5));
                let phi = Vector3::from_fn(|_, _| rng.random_range(-0.3..0.3));
                Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z)
            })
            .collect();
        let oracle: Vec<FrameOutcome> = truths
            .iter()
            .zip(&errors)
            .map(|(truth, error)| {
                frame_with_error(
                    *truth,
                    error,
                    Gaussian6 {
                        mean: *error,
                        covariance,
                    },
                )
            })
            .collect();
        let corrected = ChunkMetrics::evaluate(&oracle).expect("evaluates");
        assert!(corrected.translation_rmse_m < 1e-12, "{corrected:?}");
        // The arccos resolves about 1e-8 rad near zero.
        assert!(corrected.mean_rotation_geodesic_rad < 1e-7, "{corrected:?}");

        let uncorrected: Vec<FrameOutcome> = oracle
            .iter()
            .map(|frame| FrameOutcome {
                prediction: Gaussian6::zero_mean(covariance),
                ..*frame
            })
            .collect();
        let raw = ChunkMetrics::evaluate(&uncorrected).expect("evaluates");
        let raw_rmse = (uncorrected
            .iter()
            .map(|frame| {
                (frame.world_from_body_estimate.translation.vector
                    - frame.world_from_body_true.translation.vector)
                    .norm_squared()
            })
            .sum::<f64>()
            / 50.0)
            .sqrt();
        assert!(raw_rmse > 0.1, "the estimates are off: {raw_rmse}");
        assert!((raw.translation_rmse_m - raw_rmse).abs() < 1e-12, "{raw:?}");
        // Cross-check the geodesic with the quaternion angle, which for
        // these angles (up to 0.52 rad) agrees to 1e-12.
        let raw_geo = uncorrected
            .iter()
            .map(|frame| {
                frame
                    .world_from_body_estimate
                    .rotation
                    .angle_to(&frame.world_from_body_true.rotation)
            })
            .sum::<f64>()
            / 50.0;
        assert!(raw_geo > 0.1, "the rotations are off: {raw_geo}");
        assert!(
            (raw.mean_rotation_geodesic_rad - raw_geo).abs() < 1e-12,
            "{} vs {raw_geo}",
            raw.mean_rotation_geodesic_rad
        );
    }

    #[test]
    fn chunk_starts_cover_the_sequence_without_a_partial_chunk() {
        assert_eq!(
            chunk_starts(250, CHUNK_FRAMES, CHUNK_STRIDE),
            vec![0, 50, 100, 150]
        );
        assert_eq!(chunk_starts(249, 100, 50), vec![0, 50, 100]);
        assert_eq!(chunk_starts(100, 100, 50), vec![0]);
        assert_eq!(chunk_starts(99, 100, 50), Vec::<usize>::new());
        assert_eq!(chunk_starts(300, 100, 100), vec![0, 100, 200]);
        assert_eq!(chunk_starts(10, 3, 4), vec![0, 4]);
        assert_eq!(chunk_starts(10, 0, 4), Vec::<usize>::new());
        assert_eq!(chunk_starts(10, 3, 0), Vec::<usize>::new());
    }

    #[test]
    fn empirical_gaussians_are_the_sample_moments_of_each_frame_index() {
        // Three chunks of two frames; frame 0 is the anchor, zero in all.
        let e = |a: f64, b: f64| Vector6::new(a, b, 0.0, 0.0, 0.0, 0.0);
        let chunks = vec![
            vec![Vector6::zeros(), e(1.0, 2.0)],
            vec![Vector6::zeros(), e(2.0, 2.0)],
            vec![Vector6::zeros(), e(3.0, 5.0)],
        ];
        let fitted = EmpiricalGaussians::fit(&chunks, EmpiricalMean::Fitted).expect("fits");
        assert_eq!(fitted.frames_per_chunk(), 2);
        assert!(fitted.prediction(2).is_none());
        let second = fitted.prediction(1).expect("fitted");
        assert_eq!(second.mean, e(2.0, 3.0));
        // Deviations (-1, -1), (0, -1), (1, 2); divisor n - 1 = 2.
        let mut expected = Matrix6::identity() * EMPIRICAL_VARIANCE_FLOOR;
        expected[(0, 0)] += 1.0;
        expected[(1, 1)] += 3.0;
        expected[(0, 1)] += 1.5;
        expected[(1, 0)] += 1.5;
        assert!(
            (second.covariance - expected).abs().max() < 1e-15,
            "{second:?}"
        );

        // The anchor frame: the floor alone, still positive definite.
        let anchor = fitted.prediction(0).expect("fitted");
        assert_eq!(anchor.mean, Vector6::zeros());
        assert_eq!(
            anchor.covariance,
            Matrix6::identity() * EMPIRICAL_VARIANCE_FLOOR
        );
        assert_eq!(anchor.nees(&Vector6::zeros()), Ok(0.0));
        assert!(anchor.log_likelihood(&Vector6::zeros()).is_ok());

        // About zero: the second moment with divisor n = 3.
        let zero = EmpiricalGaussians::fit(&chunks, EmpiricalMean::Zero).expect("fits");
        let second = zero.prediction(1).expect("fitted");
        assert_eq!(second.mean, Vector6::zeros());
        let mut expected = Matrix6::identity() * EMPIRICAL_VARIANCE_FLOOR;
        expected[(0, 0)] += 14.0 / 3.0;
        expected[(1, 1)] += 33.0 / 3.0;
        expected[(0, 1)] += 21.0 / 3.0;
        expected[(1, 0)] += 21.0 / 3.0;
        assert!(
            (second.covariance - expected).abs().max() < 1e-14,
            "{second:?}"
        );
    }

    #[test]
    fn empirical_gaussians_recover_the_distribution_of_each_frame_index() {
        // Seed 71, N = 20000 chunks of 4 frames; frame k has its own mean
        // and a covariance (k + 1)^2 times a unit one (variances near 1.2),
        // growing the way drift grows. Sampling deviations, with
        // s = k + 1: the mean 1.1 s / sqrt(N) = 0.008 s, a covariance entry
        // about sqrt(2 / N) 1.2 s^2 = 0.012 s^2, a second moment about zero
        // below 0.02 s^2; the tolerances are about 5 of them.
        let mut rng = ChaCha8Rng::seed_from_u64(71);
        let unit = correlated_covariance(&mut rng, &Vector6::repeat(1.0));
        let truth: Vec<Gaussian6> = (0..4)
            .map(|k| Gaussian6 {
                mean: Vector6::from_fn(|_, _| rng.random_range(-1.0..1.0)),
                covariance: unit * ((k + 1) * (k + 1)) as f64,
            })
            .collect();
        let chunks: Vec<Vec<Vector6<f64>>> = (0..20_000)
            .map(|_| {
                truth
                    .iter()
                    .map(|g| draw(&mut rng, &g.mean, &g.covariance))
                    .collect()
            })
            .collect();
        let fitted = EmpiricalGaussians::fit(&chunks, EmpiricalMean::Fitted).expect("fits");
        let zero = EmpiricalGaussians::fit(&chunks, EmpiricalMean::Zero).expect("fits");
        for (k, expected) in truth.iter().enumerate() {
            let got = fitted.prediction(k).expect("fitted");
            let s = (k + 1) as f64;
            let mean_error = (got.mean - expected.mean).abs().max();
            assert!(mean_error < 0.04 * s, "frame {k}: {mean_error}");
            let covariance_error = (got.covariance - expected.covariance).abs().max();
            assert!(
                covariance_error < 0.06 * s * s,
                "frame {k}: {covariance_error}"
            );
            // The zero-mean fit absorbs the mean into the covariance.
            let about_zero = zero.prediction(k).expect("fitted");
            assert_eq!(about_zero.mean, Vector6::zeros());
            let second_moment = expected.covariance + expected.mean * expected.mean.transpose();
            let moment_error = (about_zero.covariance - second_moment).abs().max();
            assert!(moment_error < 0.1 * s * s, "frame {k}: {moment_error}");
        }
    }

    #[test]
    fn fewer_frames_than_bins_and_empty_inputs_are_refused() {
        let sample = CalibrationSample {
            predicted_variance: 1.0,
            squared_error: 1.0,
        };
        assert_eq!(
            ence(&[sample; 9], 10),
            Err(UncertaintyError::TooFewFramesForBins {
                frames: 9,
                bins: 10
            })
        );
        assert_eq!(ence(&[sample; 9], 0), Err(UncertaintyError::ZeroBins));
        let zero = CalibrationSample {
            predicted_variance: 0.0,
            squared_error: 1.0,
        };
        assert!(matches!(
            ence(&[zero, zero, sample, sample], 2),
            Err(UncertaintyError::DegenerateBin { bin: 0, .. })
        ));

        // Too few frames in all for the aggregate's ENCE.
        let short = calibrated_chunks(1, 9, 81);
        assert_eq!(
            UncertaintyMetrics::evaluate(&short),
            Err(UncertaintyError::TooFewFramesForBins {
                frames: 9,
                bins: 10
            })
        );
        let none: [Vec<FrameOutcome>; 0] = [];
        assert_eq!(
            UncertaintyMetrics::evaluate(&none),
            Err(UncertaintyError::NoChunks)
        );
        let mut chunks = calibrated_chunks(3, 10, 82);
        chunks[1].clear();
        let error = UncertaintyMetrics::evaluate(&chunks).expect_err("an empty chunk");
        assert_eq!(error, UncertaintyError::EmptyChunk.in_chunk(1));
        assert_eq!(error.to_string(), "chunk 1: the chunk has no frames");
        assert_eq!(
            ChunkMetrics::evaluate(&[]),
            Err(UncertaintyError::EmptyChunk)
        );

        let no_chunks: [Vec<Vector6<f64>>; 0] = [];
        assert_eq!(
            EmpiricalGaussians::fit(&no_chunks, EmpiricalMean::Zero),
            Err(UncertaintyError::NoChunks)
        );
        let empty = vec![Vec::<Vector6<f64>>::new(); 2];
        assert_eq!(
            EmpiricalGaussians::fit(&empty, EmpiricalMean::Fitted),
            Err(UncertaintyError::EmptyChunk.in_chunk(0))
        );
        let uneven = vec![vec![Vector6::zeros(); 3], vec![Vector6::zeros(); 2]];
        assert_eq!(
            EmpiricalGaussians::fit(&uneven, EmpiricalMean::Fitted),
            Err(UncertaintyError::ChunkLengthMismatch {
                chunk: 1,
                frames: 2,
                expected: 3
            })
        );
        let single = vec![vec![Vector6::zeros(); 3]];
        assert_eq!(
            EmpiricalGaussians::fit(&single, EmpiricalMean::Fitted),
            Err(UncertaintyError::TooFewChunks {
                chunks: 1,
                needed: 2
            })
        );
        assert!(EmpiricalGaussians::fit(&single, EmpiricalMean::Zero).is_ok());
    }

    #[test]
    fn a_covariance_that_cannot_be_factorised_names_its_chunk_and_frame() {
        let mut chunks = calibrated_chunks(2, 10, 91);
        chunks[1][3].prediction.covariance[(2, 2)] = -1e-3;
        let error = UncertaintyMetrics::evaluate(&chunks).expect_err("not PD");
        assert_eq!(
            error,
            UncertaintyError::BadCovariance {
                frame: 3,
                problem: CovarianceProblem::NotPositiveDefinite
            }
            .in_chunk(1)
        );
        assert_eq!(
            error.to_string(),
            "chunk 1: the covariance of frame 3 is not positive definite (its Cholesky factorisation fails)"
        );

        let mut errors = vec![vec![Vector6::zeros(); 3]; 4];
        errors[2][1][4] = f64::NAN;
        assert!(matches!(
            EmpiricalGaussians::fit(&errors, EmpiricalMean::Fitted),
            Err(UncertaintyError::BadCovariance {
                frame: 1,
                problem: CovarianceProblem::NotFinite { .. }
            })
        ));
    }
}
