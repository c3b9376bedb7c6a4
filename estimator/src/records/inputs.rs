//! From windows to network tensors: the training set's normalisation, and
//! batches of normalised inputs and targets.

use burn::tensor::{Device, Tensor, TensorData};
use nalgebra::{Matrix6, Vector6};

use crate::inference::evaluation::EmpiricalCovariances;
use crate::network::model::{CovarianceBase, MuseInput, Normalisation, Recalibration};
use crate::records::window::{ODOMETRY_FEATURE_DIM, StreamInputs, Window};

/// Deviation below which a feature counts as constant (its deviation is then
/// taken as 1, so that it is only centred).
const CONSTANT_FEATURE_STD: f64 = 1e-6;

/// Added to the diagonal of the normalised error covariance (whose diagonal
/// is 1) before inverting it into the L_geo precision: shrinkage that keeps
/// `P` below 20 in any direction when two components are (nearly) collinear
/// or one never varies.
const PRECISION_SHRINKAGE: f64 = 0.05;

/// Smallest error scale, m or rad.
const TARGET_SCALE_FLOOR: f64 = 1e-6;

/// Mean and deviation of each column of row-major `rows` of `dim` values.
fn column_moments<'a>(rows: impl Iterator<Item = &'a [f32]>, dim: usize) -> (Vec<f32>, Vec<f32>) {
    let mut sum = vec![0.0f64; dim];
    let mut sum_sq = vec![0.0f64; dim];
    let mut count = 0usize;
    for row in rows {
        for (k, &value) in row.iter().enumerate() {
            sum[k] += f64::from(value);
            sum_sq[k] += f64::from(value) * f64::from(value);
        }
        count += 1;
    }
    let n = count.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std = sum_sq
        .iter()
        .zip(&mean)
        .map(|(sq, m)| {
            let sd = (sq / n - m * m).max(0.0).sqrt();
            if sd < CONSTANT_FEATURE_STD { 1.0 } else { sd }
        })
        .collect::<Vec<f64>>();
    (
        mean.iter().map(|&m| m as f32).collect(),
        std.iter().map(|&s| s as f32).collect(),
    )
}

/// The normalisation of a training set: feature moments over every frame of
/// `windows` (cut with `inputs`); the error scale and the L_geo precision
/// over every frame but the anchors (whose error is zero by construction);
/// no recalibration (fitted after training, if at all).
///
/// # Panics
/// When `windows` is empty (the trainer checks first).
pub fn fit_normalisation(windows: &[Window], inputs: StreamInputs) -> Normalisation {
    assert!(
        !windows.is_empty(),
        "normalisation needs at least one window"
    );
    let rows = |dim: usize, pick: fn(&Window) -> &[f32]| {
        let chunks: Vec<&[f32]> = windows
            .iter()
            .flat_map(|w| pick(w).chunks_exact(dim))
            .collect();
        column_moments(chunks.into_iter(), dim)
    };
    let (image_mean, image_std) = rows(inputs.image_dim(), |w| &w.image);
    let (imu_mean, imu_std) = rows(inputs.imu_dim(), |w| &w.imu);
    let (odometry_mean, odometry_std) = rows(ODOMETRY_FEATURE_DIM, |w| &w.odometry);
    let errors: Vec<Vector6<f64>> = windows
        .iter()
        .flat_map(|w| w.errors.iter().skip(1).copied())
        .collect();
    let n = errors.len().max(1) as f64;
    let second_moment = errors
        .iter()
        .fold(Matrix6::zeros(), |acc, e| acc + e * e.transpose())
        / n;
    let target_scale: [f64; 6] =
        std::array::from_fn(|k| second_moment[(k, k)].sqrt().max(TARGET_SCALE_FLOOR));
    let scale = Matrix6::from_diagonal(&Vector6::from(target_scale));
    let scale_inverse = scale.try_inverse().unwrap_or_else(Matrix6::identity);
    let normalised =
        scale_inverse * second_moment * scale_inverse + Matrix6::identity() * PRECISION_SHRINKAGE;
    let precision = normalised.try_inverse().unwrap_or_else(Matrix6::identity);
    Normalisation {
        image_mean,
        image_std,
        imu_mean,
        imu_std,
        odometry_mean,
        odometry_std,
        target_scale,
        precision: precision.transpose().as_slice().to_vec(),
        recalibration: Recalibration::NONE,
        empirical_factors: Vec::new(),
    }
}

/// [`fit_normalisation`] for a model whose covariance base is `base`, with
/// the [`CovarianceBase::Empirical`] factors from `empirical` (fitted to
/// the same windows' errors) when it needs them.
pub fn fit_normalisation_for(
    windows: &[Window],
    inputs: StreamInputs,
    base: CovarianceBase,
    empirical: &EmpiricalCovariances,
) -> Normalisation {
    let mut normalisation = fit_normalisation(windows, inputs);
    if base == CovarianceBase::Empirical {
        normalisation.empirical_factors = empirical.cholesky_factors();
    }
    normalisation
}

/// `(x - mean) / std` of each row of `values`, appended to `out`.
fn standardise(values: &[f32], mean: &[f32], std: &[f32], out: &mut Vec<f32>) {
    for row in values.chunks_exact(mean.len()) {
        out.extend(row.iter().zip(mean).zip(std).map(|((x, m), s)| (x - m) / s));
    }
}

/// `(x - mean) / std` of one row.
pub(crate) fn standardised(values: &[f32], mean: &[f32], std: &[f32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(values.len());
    standardise(values, mean, std, &mut out);
    out
}

/// A batch ready for the network: inputs and the normalised targets.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Normalised inputs.
    pub input: MuseInput,
    /// `xi / target_scale`, `[batch, frames, 6]`.
    pub target: Tensor<3>,
    /// For a model with a covariance base other than
    /// [`CovarianceBase::Free`], the covariance base of each frame in
    /// normalised units.
    pub base: Option<CovarianceBaseTensors>,
}

/// Per frame `A = diag(target_scale)^-1 F` of a [`CovarianceBase::Filter`]
/// or [`CovarianceBase::Empirical`] model (`F` the Cholesky factor of the
/// VIO covariance or of the frame index's empirical one,
/// [`Normalisation::covariance_factor`]), so that the normalised covariance
/// is `A (L D L^T) A^T`.
#[derive(Debug, Clone)]
pub struct CovarianceBaseTensors {
    /// `A^-1`, lower triangular, `[batch, frames, 6, 6]`: whitens a
    /// normalised residual before the LDL likelihood.
    pub whitening: Tensor<4>,
    /// `ln det A`, `[batch, frames]`: the likelihood's volume term.
    pub log_det: Tensor<2>,
}

/// The network input of `windows` (all of one length) on `device`, with
/// the covariance base `base` of the model it is for.
///
/// # Panics
/// When `windows` is empty or the windows' lengths differ.
pub fn batch(
    windows: &[&Window],
    normalisation: &Normalisation,
    base: CovarianceBase,
    device: &Device,
) -> Batch {
    let frames = windows[0].len();
    assert!(
        windows.iter().all(|w| w.len() == frames),
        "windows of a batch must have one length"
    );
    let count = windows.len();
    let n = &normalisation;
    let (image_dim, imu_dim) = (n.image_mean.len(), n.imu_mean.len());
    let mut image = Vec::with_capacity(count * frames * image_dim);
    let mut imu = Vec::with_capacity(count * frames * imu_dim);
    let mut odometry = Vec::with_capacity(count * frames * ODOMETRY_FEATURE_DIM);
    let mut target = Vec::with_capacity(count * frames * 6);
    for window in windows {
        standardise(&window.image, &n.image_mean, &n.image_std, &mut image);
        standardise(&window.imu, &n.imu_mean, &n.imu_std, &mut imu);
        standardise(
            &window.odometry,
            &n.odometry_mean,
            &n.odometry_std,
            &mut odometry,
        );
        for error in &window.errors {
            target.extend((0..6).map(|k| (error[k] / n.target_scale[k]) as f32));
        }
    }
    let tensor = |values: Vec<f32>, dim: usize| {
        Tensor::<3>::from_data(TensorData::new(values, [count, frames, dim]), device)
    };
    Batch {
        input: MuseInput {
            image: tensor(image, image_dim),
            imu: tensor(imu, imu_dim),
            odometry: tensor(odometry, ODOMETRY_FEATURE_DIM),
        },
        target: tensor(target, 6),
        base: (base != CovarianceBase::Free)
            .then(|| base_tensors(windows, normalisation, base, device)),
    }
}

/// The normalised covariance base `base` of every frame of `windows`.
fn base_tensors(
    windows: &[&Window],
    normalisation: &Normalisation,
    base: CovarianceBase,
    device: &Device,
) -> CovarianceBaseTensors {
    let frames = windows[0].len();
    let mut whitening = Vec::with_capacity(windows.len() * frames * 36);
    let mut log_det = Vec::with_capacity(windows.len() * frames);
    let inverse_scale = Matrix6::from_diagonal(&Vector6::from(normalisation.target_scale))
        .try_inverse()
        .unwrap_or_else(Matrix6::identity);
    for window in windows {
        for (frame, covariance) in window.vio_covariance_absolute.iter().enumerate() {
            let factor = inverse_scale * normalisation.covariance_factor(base, frame, covariance);
            log_det.push(factor.diagonal().iter().map(|d| d.ln()).sum::<f64>() as f32);
            let inverse = factor
                .solve_lower_triangular(&Matrix6::identity())
                .unwrap_or_else(Matrix6::identity);
            // Row-major, as the tensor reads it.
            whitening.extend(inverse.transpose().iter().map(|&v| v as f32));
        }
    }
    CovarianceBaseTensors {
        whitening: Tensor::from_data(
            TensorData::new(whitening, [windows.len(), frames, 6, 6]),
            device,
        ),
        log_det: Tensor::from_data(TensorData::new(log_det, [windows.len(), frames]), device),
    }
}

/// The L_geo precision of `normalisation` as a `[6, 6]` tensor.
pub fn precision_tensor(normalisation: &Normalisation, device: &Device) -> Tensor<2> {
    let values: Vec<f32> = normalisation.precision.iter().map(|&v| v as f32).collect();
    Tensor::from_data(TensorData::new(values, [6, 6]), device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::synthetic::mis_scaled_flight;
    use crate::records::window::cut_window;

    #[test]
    fn the_empirical_base_depends_on_the_frame_index_only() {
        let inputs = StreamInputs::PRETRAINED;
        let flight = mis_scaled_flight("base", 60, 0.05, 0.002, 2);
        let windows: Vec<Window> = [0, 11, 23]
            .iter()
            .map(|&start| cut_window(&flight, start, 30, inputs))
            .collect();
        let empirical = EmpiricalCovariances::fit(&windows).expect("fitted");
        let normalisation =
            fit_normalisation_for(&windows, inputs, CovarianceBase::Empirical, &empirical);
        let refs: Vec<&Window> = windows.iter().collect();
        let base = batch(
            &refs,
            &normalisation,
            CovarianceBase::Empirical,
            &Device::flex(),
        )
        .base
        .expect("a base");
        let whitening = base.whitening.into_data().try_to_vec::<f32>().expect("f32");
        let log_det = base.log_det.into_data().try_to_vec::<f32>().expect("f32");
        let scale = Matrix6::from_diagonal(&Vector6::from(normalisation.target_scale));
        for w in 0..windows.len() {
            for i in 0..30 {
                // `A = diag(scale)^-1 F_i`, F_i F_i^T the index's covariance
                // (frame 1's at the anchor).
                let covariance = empirical.prediction(i.max(1)).covariance;
                let a = scale.try_inverse().expect("diagonal")
                    * covariance.cholesky().expect("SPD").l();
                let at = w * 30 + i;
                let row_major =
                    Matrix6::from_row_slice(&whitening[at * 36..(at + 1) * 36]).cast::<f64>();
                let product = row_major * a;
                assert!(
                    (product - Matrix6::identity()).norm() < 1e-3,
                    "window {w} frame {i}: A^-1 A = {product}"
                );
                let expected: f64 = a.diagonal().iter().map(|d| d.ln()).sum();
                assert!((f64::from(log_det[at]) - expected).abs() < 1e-4 * expected.abs());
            }
        }
        assert!(
            batch(&refs, &normalisation, CovarianceBase::Free, &Device::flex())
                .base
                .is_none()
        );
    }
}
