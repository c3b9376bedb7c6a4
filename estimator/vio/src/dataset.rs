//! Running the VIO over an EuRoC ASL folder, generated or real: the IMU,
//! both cameras and their `sensor.yaml` calibrations are all it reads (no
//! ground truth).

use std::path::{Path, PathBuf};

use super::camera_model::{CameraModel, StereoRig};
use super::odometry::{ImuFeed, Vio, VioCalibration, VioError, VioEstimate, VioParams};
use muse_core::data::ImuSample;
use muse_core::formats::FormatError;
use muse_core::formats::euroc::{EurocCamera, EurocPaths, read_camera_csv, read_imu_csv};
use muse_core::formats::image::read_gray_png;
use muse_core::formats::yaml::{SensorDetails, SensorYaml, read_sensor_yaml};

/// Errors of a VIO run over a dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file of the dataset cannot be read.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// A `sensor.yaml` is not the kind of sensor its folder should hold.
    #[error("{path}: expected a {expected} sensor")]
    WrongSensor {
        /// The `sensor.yaml` that was read.
        path: PathBuf,
        /// The `sensor_type` the folder needs (`"camera"` or `"imu"`).
        expected: &'static str,
    },
    /// The cameras share no frame.
    #[error("{0}: cam0 and cam1 have no timestamp in common")]
    NoStereoFrames(PathBuf),
    /// The VIO refused its input.
    #[error(transparent)]
    Vio(#[from] VioError),
}

/// One stereo frame on disk.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoFramePaths {
    /// Time of both images, ns.
    pub timestamp_ns: i64,
    /// Left image.
    pub left: PathBuf,
    /// Right image.
    pub right: PathBuf,
}

/// What the VIO reads from a dataset.
#[derive(Debug, Clone)]
pub struct VioInput {
    /// Sensors.
    pub calibration: VioCalibration,
    /// IMU samples, in time order.
    pub imu: Vec<ImuSample>,
    /// Stereo frames (both cameras present), in time order.
    pub frames: Vec<StereoFramePaths>,
}

fn camera(path: PathBuf) -> Result<(SensorYaml, CameraModel), DatasetError> {
    let yaml = read_sensor_yaml(&path)?;
    match &yaml.details {
        SensorDetails::Camera(calibration) => {
            let model = CameraModel::from_calibration(calibration);
            Ok((yaml, model))
        }
        _ => Err(DatasetError::WrongSensor {
            path,
            expected: "camera",
        }),
    }
}

/// Reads an EuRoC ASL folder (`root/mav0/...`).
pub fn load_euroc(root: &Path) -> Result<VioInput, DatasetError> {
    let paths = EurocPaths::new(root);
    let imu_yaml_path = paths.imu_sensor_yaml();
    let imu_yaml = read_sensor_yaml(&imu_yaml_path)?;
    let SensorDetails::Imu(imu_noise) = imu_yaml.details else {
        return Err(DatasetError::WrongSensor {
            path: imu_yaml_path,
            expected: "imu",
        });
    };
    let (left_yaml, left) = camera(paths.camera_sensor_yaml(EurocCamera::Cam0))?;
    let (right_yaml, right) = camera(paths.camera_sensor_yaml(EurocCamera::Cam1))?;
    let rig = StereoRig::from_body_poses(
        left,
        &left_yaml.body_from_sensor,
        right,
        &right_yaml.body_from_sensor,
    );
    let calibration = VioCalibration {
        rig,
        imu_from_left_camera: imu_yaml.body_from_sensor.inverse() * left_yaml.body_from_sensor,
        body_from_imu: imu_yaml.body_from_sensor,
        imu_noise,
    };
    let imu = read_imu_csv(paths.imu_csv())?;
    let left_frames = read_camera_csv(paths.camera_csv(EurocCamera::Cam0))?;
    let right_frames = read_camera_csv(paths.camera_csv(EurocCamera::Cam1))?;
    let mut frames = Vec::with_capacity(left_frames.len());
    let mut j = 0;
    for (t, left_file) in &left_frames {
        while j < right_frames.len() && right_frames[j].0 < *t {
            j += 1;
        }
        if let Some((_, right_file)) = right_frames.get(j).filter(|(tr, _)| tr == t) {
            frames.push(StereoFramePaths {
                timestamp_ns: *t,
                left: paths.camera_image(EurocCamera::Cam0, left_file),
                right: paths.camera_image(EurocCamera::Cam1, right_file),
            });
        }
    }
    if frames.is_empty() {
        return Err(DatasetError::NoStereoFrames(root.to_path_buf()));
    }
    Ok(VioInput {
        calibration,
        imu,
        frames,
    })
}

/// Runs the VIO over the input, frame by frame, feeding each frame the IMU
/// samples up to the first one after it; `progress(done, total)` after
/// each frame.
pub fn run_vio(
    input: &VioInput,
    params: &VioParams,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<VioEstimate>, DatasetError> {
    let mut vio = Vio::new(input.calibration.clone(), params.clone())?;
    let mut estimates = Vec::with_capacity(input.frames.len());
    let mut imu = ImuFeed::new(&input.imu);
    for (done, frame) in input.frames.iter().enumerate() {
        imu.push_through(&mut vio, frame.timestamp_ns)?;
        let left = read_gray_png(&frame.left)?;
        let right = read_gray_png(&frame.right)?;
        estimates.extend(vio.push_frame(frame.timestamp_ns, &left, &right)?);
        progress(done + 1, input.frames.len());
    }
    Ok(estimates)
}
