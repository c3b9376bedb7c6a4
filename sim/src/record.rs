//! Recording a flight to disk as an EuRoC ASL dataset, atomically.
//!
//! A dataset is written into a hidden temporary sibling of the output folder,
//! `.NAME.muse-partial`, and renamed into place only when complete
//! ([`DatasetDir`], on [`muse_core::formats::atomic::StagingDir`]), so an
//! interrupted or failed run never leaves a half dataset where a finished
//! one is expected, and never destroys one that was there.
//!
//! Layout written ([`EurocRecorder`]):
//! ```text
//! OUT/mav0/imu0/{data.csv, sensor.yaml}
//! OUT/mav0/cam0/{data.csv, sensor.yaml, data/<ns>.png}   left camera (with cameras)
//! OUT/mav0/cam1/{data.csv, sensor.yaml, data/<ns>.png}   right camera
//! OUT/mav0/state_groundtruth_estimate0/{data.csv, sensor.yaml}
//! OUT/groundtruth.tum      ground truth world_from_body, TUM
//! OUT/reference.tum        the reference the controller tracked, TUM
//! OUT/imu.yaml             the IMU noise, Kalibr format
//! OUT/faults.csv           the fault timeline (header only without faults)
//! ```

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use muse_core::data::{GroundTruthState, ImuSample, PoseStamped};
use muse_core::formats::FormatError;
use muse_core::formats::atomic::{AtomicWriteError, StagingDir};
use muse_core::formats::euroc::{
    CameraCsvWriter, EurocCamera, EurocPaths, GroundTruthCsvWriter, ImuCsvWriter,
    euroc_image_filename,
};
use muse_core::formats::faults::{FaultRecord, write_faults_csv};
use muse_core::formats::image::write_gray_png;
use muse_core::formats::tum::TumWriter;
use muse_core::formats::yaml::{
    CameraCalibration, KalibrImuYaml, SensorDetails, SensorYaml, write_kalibr_imu_yaml,
    write_sensor_yaml,
};
use muse_core::lie::SE3;

use crate::camera::StereoImages;
use crate::flight::{Recorder, RecorderError};
use crate::imu::ImuSpec;

/// Errors while setting up or finishing a dataset folder.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The output folder exists and holds files.
    #[error("{0} is not empty; pass --force to replace it")]
    NotEmpty(PathBuf),
    /// The output path exists and is not a folder.
    #[error("{0} exists and is not a folder")]
    NotADirectory(PathBuf),
    /// A file system operation failed.
    #[error("cannot {action} {path}: {source}")]
    Io {
        /// What was attempted ("create", "remove", ...).
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// Writing a data file failed.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// Creating, committing or removing the staging folder failed.
    #[error(transparent)]
    Staging(#[from] AtomicWriteError),
}

fn io_error<'a>(
    action: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> RecordError + 'a {
    move |source| RecordError::Io {
        action,
        path: path.to_path_buf(),
        source,
    }
}

/// An output folder being written: files go into a hidden staging sibling
/// ([`StagingDir`]) until [`DatasetDir::commit`] moves it into place.
/// Dropped without a commit, the staging folder is removed and the output
/// path is untouched.
#[derive(Debug)]
pub struct DatasetDir(StagingDir);

impl DatasetDir {
    /// Prepares to write `target`. Refuses a non-empty `target` unless
    /// `force` is set; in that case the old content is replaced only at
    /// commit.
    pub fn create(target: &Path, force: bool) -> Result<Self, RecordError> {
        if target.exists() {
            if !target.is_dir() {
                return Err(RecordError::NotADirectory(target.to_path_buf()));
            }
            let mut entries = fs::read_dir(target).map_err(io_error("read", target))?;
            if entries.next().is_some() && !force {
                return Err(RecordError::NotEmpty(target.to_path_buf()));
            }
        }
        Ok(Self(StagingDir::create(target)?))
    }

    /// The folder to write into now.
    pub fn path(&self) -> &Path {
        self.0.path()
    }

    /// Moves the finished dataset to its target path, replacing what was
    /// there; returns the target path.
    pub fn commit(self) -> Result<PathBuf, RecordError> {
        let target = self.0.target().to_path_buf();
        self.0.commit()?;
        Ok(target)
    }
}

/// Streams a flight into an EuRoC ASL folder (see the module docs).
pub struct EurocRecorder {
    paths: EurocPaths,
    cameras: Option<[CameraCsvWriter; 2]>,
    imu: ImuCsvWriter,
    groundtruth: GroundTruthCsvWriter,
    groundtruth_tum: TumWriter,
    reference_tum: TumWriter,
    references: usize,
    reference_path: PathBuf,
}

impl EurocRecorder {
    /// Creates the folder layout under `root`, writes the calibration files
    /// of the IMU and, with `camera`, of both cameras, and the fault
    /// timeline `faults.csv`.
    pub fn create(
        root: &Path,
        imu: &ImuSpec,
        camera: Option<&CameraCalibrations>,
        faults: &[FaultRecord],
    ) -> Result<Self, RecordError> {
        let paths = EurocPaths::new(root);
        for csv in [paths.imu_csv(), paths.groundtruth_csv()] {
            let folder = csv.parent().unwrap_or(root);
            fs::create_dir_all(folder).map_err(io_error("create", folder))?;
        }
        write_faults_csv(root.join("faults.csv"), faults)?;
        let cameras = match camera {
            Some(calibrations) => Some(write_camera_calibrations(&paths, calibrations)?),
            None => None,
        };
        write_sensor_yaml(
            paths.imu_sensor_yaml(),
            &SensorYaml {
                comment: "MUSE simulated IMU (Kalibr noise model)".to_string(),
                body_from_sensor: imu.imu_from_body().inverse(),
                rate_hz: Some(imu.rate_hz),
                details: SensorDetails::Imu(imu.noise),
            },
        )?;
        write_sensor_yaml(
            paths.groundtruth_sensor_yaml(),
            &SensorYaml {
                comment: "MUSE simulator ground truth: the rapier rigid body's state, world z up"
                    .to_string(),
                body_from_sensor: SE3::identity(),
                rate_hz: None,
                details: SensorDetails::Other {
                    sensor_type: "visual-inertial".to_string(),
                },
            },
        )?;
        write_kalibr_imu_yaml(
            root.join("imu.yaml"),
            &KalibrImuYaml {
                noise: imu.noise,
                update_rate_hz: imu.rate_hz,
            },
        )?;
        let reference_path = root.join("reference.tum");
        Ok(Self {
            cameras,
            imu: ImuCsvWriter::create(paths.imu_csv())?,
            groundtruth: GroundTruthCsvWriter::create(paths.groundtruth_csv())?,
            groundtruth_tum: TumWriter::create(root.join("groundtruth.tum"))?,
            reference_tum: TumWriter::create(&reference_path)?,
            references: 0,
            reference_path,
            paths,
        })
    }

    /// Flushes every file. A flight at rest has no reference, and writes no
    /// `reference.tum`.
    pub fn finish(self) -> Result<(), RecordError> {
        if let Some(cameras) = self.cameras {
            for csv in cameras {
                csv.finish()?;
            }
        }
        self.imu.finish()?;
        self.groundtruth.finish()?;
        self.groundtruth_tum.finish()?;
        if self.references > 0 {
            self.reference_tum.finish()?;
        } else {
            drop(self.reference_tum);
            fs::remove_file(&self.reference_path)
                .map_err(io_error("remove", &self.reference_path))?;
        }
        Ok(())
    }
}

impl Recorder for EurocRecorder {
    fn imu(&mut self, sample: &ImuSample) -> Result<(), RecorderError> {
        Ok(self.imu.push(sample)?)
    }

    fn groundtruth(
        &mut self,
        state: &GroundTruthState,
        reference: Option<&PoseStamped>,
    ) -> Result<(), RecorderError> {
        self.groundtruth.push(state)?;
        self.groundtruth_tum.push(&PoseStamped {
            timestamp_ns: state.timestamp_ns,
            world_from_body: state.world_from_body,
        })?;
        if let Some(reference) = reference {
            self.references += 1;
            self.reference_tum.push(reference)?;
        }
        Ok(())
    }

    fn stereo(&mut self, images: &StereoImages) -> Result<(), RecorderError> {
        let cameras = self.cameras.as_mut().ok_or(RecorderError::NoCameras {
            timestamp_ns: images.timestamp_ns,
        })?;
        let filename = euroc_image_filename(images.timestamp_ns);
        for (eye, (camera, image)) in [
            (EurocCamera::Cam0, &images.left),
            (EurocCamera::Cam1, &images.right),
        ]
        .into_iter()
        .enumerate()
        {
            write_gray_png(self.paths.camera_image(camera, &filename), image)?;
            cameras[eye].push(images.timestamp_ns, &filename)?;
        }
        Ok(())
    }
}

/// The calibrations written for the two cameras: intrinsics and the
/// `body_from_cam` extrinsics as written (an extrinsic-error fault makes
/// them differ from the ones rendered with).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibrations {
    /// Intrinsics and distortion of both cameras.
    pub calibration: CameraCalibration,
    /// `body_from_cam0` and `body_from_cam1`.
    pub body_from_cam: [SE3; 2],
    /// Frame rate, Hz.
    pub rate_hz: f64,
}

/// Writes each camera's `sensor.yaml`, creates its image folder and opens
/// its `data.csv`.
fn write_camera_calibrations(
    paths: &EurocPaths,
    cameras: &CameraCalibrations,
) -> Result<[CameraCsvWriter; 2], RecordError> {
    let open = |eye: usize, camera: EurocCamera| -> Result<CameraCsvWriter, RecordError> {
        let folder = paths.camera_image_dir(camera);
        fs::create_dir_all(&folder).map_err(io_error("create", &folder))?;
        write_sensor_yaml(
            paths.camera_sensor_yaml(camera),
            &SensorYaml {
                comment: format!(
                    "MUSE simulated {} (rectified pinhole, wgpu render)",
                    camera.folder_name()
                ),
                body_from_sensor: cameras.body_from_cam[eye],
                rate_hz: Some(cameras.rate_hz),
                details: SensorDetails::Camera(cameras.calibration),
            },
        )?;
        Ok(CameraCsvWriter::create(paths.camera_csv(camera))?)
    };
    Ok([open(0, EurocCamera::Cam0)?, open(1, EurocCamera::Cam1)?])
}

/// One sample in flight to a background recorder.
enum Sample {
    Imu(ImuSample),
    Groundtruth(GroundTruthState, Option<PoseStamped>),
    Stereo(Box<StereoImages>),
}

/// Samples sent to the writing thread at once: batching keeps the two
/// threads from waking each other for every sample.
const BACKGROUND_BATCH: usize = 512;

/// Batches in flight between the flight and the writing thread.
const BACKGROUND_QUEUE: usize = 8;

/// Runs a recorder on its own thread, so that formatting and writing files
/// overlaps with the simulation (on the machine's second core). Samples
/// arrive in order, so the files are the same as with the recorder inline.
pub struct BackgroundRecorder<R: Recorder + Send + 'static> {
    sender: SyncSender<Vec<Sample>>,
    batch: Vec<Sample>,
    worker: JoinHandle<Result<R, RecorderError>>,
}

impl<R: Recorder + Send + 'static> BackgroundRecorder<R> {
    /// Moves `recorder` onto a new thread.
    pub fn spawn(recorder: R) -> Self {
        let (sender, receiver) = sync_channel(BACKGROUND_QUEUE);
        let worker = std::thread::spawn(move || drain(recorder, receiver));
        Self {
            sender,
            batch: Vec::with_capacity(BACKGROUND_BATCH),
            worker,
        }
    }

    /// Waits for every sample to be recorded and hands the recorder back,
    /// or the first error it met.
    pub fn finish(mut self) -> Result<R, RecorderError> {
        // A send error means the worker stopped early; joining reports why.
        let _ = self.flush();
        let Self { sender, worker, .. } = self;
        // Closing the channel ends the worker's loop.
        drop(sender);
        worker.join().map_err(|_| RecorderError::Panicked)?
    }

    fn send(&mut self, sample: Sample) -> Result<(), RecorderError> {
        self.batch.push(sample);
        if self.batch.len() >= BACKGROUND_BATCH {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), RecorderError> {
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BACKGROUND_BATCH));
        // A closed channel means the worker stopped on an error, which
        // `finish` reports; here the flight only learns that it must stop.
        self.sender.send(batch).map_err(|_| RecorderError::Stopped)
    }
}

fn drain<R: Recorder>(
    mut recorder: R,
    receiver: Receiver<Vec<Sample>>,
) -> Result<R, RecorderError> {
    for sample in receiver.into_iter().flatten() {
        match sample {
            Sample::Imu(s) => recorder.imu(&s)?,
            Sample::Groundtruth(state, reference) => {
                recorder.groundtruth(&state, reference.as_ref())?
            }
            Sample::Stereo(images) => recorder.stereo(&images)?,
        }
    }
    Ok(recorder)
}

impl<R: Recorder + Send + 'static> Recorder for BackgroundRecorder<R> {
    fn imu(&mut self, sample: &ImuSample) -> Result<(), RecorderError> {
        self.send(Sample::Imu(*sample))
    }

    fn groundtruth(
        &mut self,
        state: &GroundTruthState,
        reference: Option<&PoseStamped>,
    ) -> Result<(), RecorderError> {
        self.send(Sample::Groundtruth(*state, reference.copied()))
    }

    fn stereo(&mut self, images: &StereoImages) -> Result<(), RecorderError> {
        // Images go at once, so their encoding overlaps the next render.
        self.batch.push(Sample::Stereo(Box::new(images.clone())));
        self.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn background_recorder_delivers_every_sample_in_order() {
        let mut background = BackgroundRecorder::spawn(crate::flight::Recording::default());
        for k in 0..10_000i64 {
            let sample = ImuSample {
                timestamp_ns: k,
                gyro: nalgebra::Vector3::new(k as f64, 0.0, 0.0),
                accel: nalgebra::Vector3::zeros(),
            };
            background.imu(&sample).unwrap();
        }
        let recording = background.finish().unwrap();
        assert_eq!(recording.imu.len(), 10_000);
        assert!(
            recording
                .imu
                .iter()
                .enumerate()
                .all(|(k, s)| s.timestamp_ns == k as i64)
        );
    }

    fn imu_at(timestamp_ns: i64) -> ImuSample {
        ImuSample {
            timestamp_ns,
            gyro: nalgebra::Vector3::zeros(),
            accel: nalgebra::Vector3::new(0.0, 0.0, 9.81),
        }
    }

    #[test]
    fn a_failing_background_recorder_hands_back_the_write_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let recorder = EurocRecorder::create(dir.path(), &ImuSpec::default(), None, &[]).unwrap();
        let mut background = BackgroundRecorder::spawn(recorder);
        // The second sample repeats the first one's time, which the IMU
        // table refuses.
        background.imu(&imu_at(5)).unwrap();
        background.imu(&imu_at(5)).unwrap();
        let Err(error) = background.finish() else {
            panic!("a repeated timestamp was recorded");
        };
        let RecorderError::Format(format) = &error else {
            panic!("not a write error: {error}");
        };
        assert!(format.path().ends_with("mav0/imu0/data.csv"), "{error}");
        assert!(
            matches!(
                format.kind(),
                muse_core::formats::FormatErrorKind::TimeNotIncreasing { .. }
            ),
            "{error}"
        );
    }

    #[test]
    fn stereo_images_for_a_recording_without_cameras_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut recorder =
            EurocRecorder::create(dir.path(), &ImuSpec::default(), None, &[]).unwrap();
        let image = muse_core::data::GrayImage {
            width: 2,
            height: 2,
            pixels: vec![0; 4],
        };
        let images = StereoImages {
            frame_index: 0,
            timestamp_ns: 50_000_000,
            exposure_mid_ns: 50_000_000,
            exposure_ms: 1.0,
            subframes: 1,
            left: image.clone(),
            right: image,
        };
        let error = recorder.stereo(&images).unwrap_err();
        assert!(
            matches!(
                error,
                RecorderError::NoCameras {
                    timestamp_ns: 50_000_000
                }
            ),
            "{error}"
        );
    }

    #[test]
    fn refuses_a_non_empty_folder_without_force() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("keep.txt"), "precious").unwrap();
        let err = DatasetDir::create(&target, false).unwrap_err();
        assert!(err.to_string().contains("not empty"), "{err}");
        assert_eq!(
            fs::read_to_string(target.join("keep.txt")).unwrap(),
            "precious"
        );
    }

    #[test]
    fn an_uncommitted_dataset_leaves_nothing_and_keeps_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("old.txt"), "old").unwrap();
        {
            let staging = DatasetDir::create(&target, true).unwrap();
            fs::write(staging.path().join("half.csv"), "1,2").unwrap();
        }
        assert_eq!(fs::read_to_string(target.join("old.txt")).unwrap(), "old");
        assert!(!target.join("half.csv").exists());
        let leftovers: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers, vec![std::ffi::OsString::from("out")]);
    }

    #[test]
    fn commit_with_force_replaces_the_old_dataset() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("old.txt"), "old").unwrap();
        let staging = DatasetDir::create(&target, true).unwrap();
        fs::write(staging.path().join("new.txt"), "new").unwrap();
        assert_eq!(staging.commit().unwrap(), target);
        assert!(!target.join("old.txt").exists());
        assert_eq!(fs::read_to_string(target.join("new.txt")).unwrap(), "new");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn an_empty_existing_folder_is_filled_without_force() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out");
        fs::create_dir(&target).unwrap();
        let staging = DatasetDir::create(&target, false).unwrap();
        fs::write(staging.path().join("a.txt"), "a").unwrap();
        staging.commit().unwrap();
        assert!(target.join("a.txt").exists());
    }
}
