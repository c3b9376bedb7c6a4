//! Pretraining samples from run folders as `muse generate` writes them
//! (EuRoC ASL `mav0/`): keypoint-labelled thumbnails from the stereo
//! images, and IMU windows with the ground-truth body velocity.

use std::path::{Path, PathBuf};

use crate::records::flight::{flight_name, imu_period_ns, resample_imu};
use muse_core::formats::FormatError;
use muse_core::formats::euroc::{
    EurocCamera, EurocPaths, read_camera_csv, read_groundtruth_csv, read_imu_csv,
};
use muse_core::formats::image::read_gray_png;

use super::inertial::{INERTIAL_WINDOW_NS, INERTIAL_WINDOW_SAMPLES, VelocitySample};
use super::keypoint::{KeypointLabeller, KeypointLabels, LabelError, Thumbnail};

/// Errors reading pretraining samples.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    /// A file of the run cannot be read.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// The run folder gives no usable samples or no name.
    #[error("{path}: {message}")]
    Run {
        /// The run folder or file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// FAST could not label an image of the run.
    #[error("{path}: {source}")]
    Labels {
        /// The image.
        path: PathBuf,
        /// What kornia refused.
        #[source]
        source: LabelError,
    },
}

/// The samples of one run, named after its folder.
#[derive(Debug, Clone)]
pub struct RunSamples<S> {
    /// The flight's name (its folder), by which runs are split.
    pub name: String,
    /// Its samples.
    pub samples: Vec<S>,
}

fn run_name(run_dir: &Path) -> Result<String, SampleError> {
    flight_name(run_dir).map_err(|e| SampleError::Run {
        path: run_dir.to_path_buf(),
        message: e.to_string(),
    })
}

/// Every `every`-th stereo frame of `run_dir` (from the first), both eyes,
/// as thumbnails with their FAST keypoint labels; `progress(done, total)`
/// after each frame taken.
pub fn keypoint_samples(
    run_dir: &Path,
    every: usize,
    labeller: &KeypointLabeller,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<RunSamples<(Thumbnail, KeypointLabels)>, SampleError> {
    let paths = EurocPaths::new(run_dir);
    let mut samples = Vec::new();
    for camera in [EurocCamera::Cam0, EurocCamera::Cam1] {
        let frames = read_camera_csv(paths.camera_csv(camera))?;
        let taken: Vec<&(i64, String)> = frames.iter().step_by(every.max(1)).collect();
        for (done, (_, file)) in taken.iter().enumerate() {
            let path = paths.camera_image(camera, file);
            let image = read_gray_png(&path)?;
            let labels = labeller
                .labels(&image)
                .map_err(|source| SampleError::Labels { path, source })?;
            samples.push((Thumbnail::of(&image), labels));
            progress(done + 1, taken.len());
        }
    }
    Ok(RunSamples {
        name: run_name(run_dir)?,
        samples,
    })
}

/// IMU windows of `run_dir` ending every `stride_ns` from one window span
/// after the first sample, each with the body velocity `R_wb^T v_world` of
/// the ground-truth state nearest its end (within 10 ms; windows without
/// one are skipped).
pub fn velocity_samples(
    run_dir: &Path,
    stride_ns: i64,
) -> Result<RunSamples<VelocitySample>, SampleError> {
    let paths = EurocPaths::new(run_dir);
    let imu = read_imu_csv(paths.imu_csv())?;
    let states = read_groundtruth_csv(paths.groundtruth_csv())?;
    let too_few = || SampleError::Run {
        path: paths.imu_csv(),
        message: format!("{} IMU sample(s), at least 2 are needed", imu.len()),
    };
    let period_ns = imu_period_ns(&imu).ok_or_else(too_few)?;
    let (first, last) = match (imu.first(), imu.last()) {
        (Some(first), Some(last)) => (first, last),
        _ => return Err(too_few()),
    };
    let mut samples = Vec::new();
    let mut end_ns = first.timestamp_ns + INERTIAL_WINDOW_NS;
    while end_ns <= last.timestamp_ns {
        let after = states.partition_point(|s| s.timestamp_ns < end_ns);
        let nearest = [after.checked_sub(1), Some(after)]
            .into_iter()
            .flatten()
            .filter_map(|k| states.get(k))
            .min_by_key(|s| (s.timestamp_ns - end_ns).abs());
        if let Some(state) = nearest.filter(|s| (s.timestamp_ns - end_ns).abs() <= 10_000_000) {
            let window = resample_imu::<INERTIAL_WINDOW_SAMPLES>(
                &imu,
                end_ns - INERTIAL_WINDOW_NS,
                end_ns,
                period_ns,
            );
            let velocity = state.world_from_body.rotation.inverse() * state.velocity_world;
            samples.push((
                window.to_vec(),
                [velocity.x, velocity.y, velocity.z].map(|v| v as f32),
            ));
        }
        end_ns += stride_ns.max(1);
    }
    if samples.is_empty() {
        return Err(SampleError::Run {
            path: run_dir.to_path_buf(),
            message: "no IMU window of 1 s has a ground-truth state at its end".to_string(),
        });
    }
    Ok(RunSamples {
        name: run_name(run_dir)?,
        samples,
    })
}
