//! `muse generate`: fly a scenario and write the dataset.
//!
//! The dataset is an EuRoC ASL folder (see [`muse_sim::record`]) plus the
//! fully resolved `scenario.toml` it was flown from and `trajectory.svg`, a
//! plot of the ground truth against the reference.

use std::path::{Path, PathBuf};
use std::time::Instant;

use muse_core::data::{GroundTruthState, ImuSample, PoseStamped};
use muse_core::lie::SE3;
use muse_reports::PlotError;
use muse_reports::trajectory_plot::{Series, write_trajectory_svg};
use muse_sim::camera::StereoImages;
use muse_sim::faults::{FaultError, FaultInjector};
use muse_sim::flight::{FlightError, FlightSpec, Recorder, RecorderError, fly};
use muse_sim::record::{
    BackgroundRecorder, CameraCalibrations, DatasetDir, EurocRecorder, RecordError,
};

use crate::scenario::{Scenario, ScenarioError};

/// Errors of a generate run.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The flight failed.
    #[error("flight of scenario {name}: {source}")]
    Flight {
        /// The scenario's name.
        name: String,
        /// Why the flight stopped.
        source: FlightError,
    },
    /// Setting up, finishing or committing the dataset folder failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The thread writing the dataset's sensor files failed.
    #[error("cannot write the dataset {path}: {source}")]
    Recording {
        /// The folder being written.
        path: PathBuf,
        /// The recorder's error (a file error names the file).
        source: RecorderError,
    },
    /// Writing the resolved `scenario.toml` failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// Drawing `trajectory.svg` failed.
    #[error("cannot write the plot {path}: {source}")]
    Plot {
        /// The file.
        path: PathBuf,
        /// The plotter's error.
        source: PlotError,
    },
}

/// What a generate run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerateSummary {
    /// The dataset folder.
    pub path: PathBuf,
    /// Simulated flight time, s.
    pub simulated_s: f64,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// IMU samples written.
    pub imu_samples: usize,
    /// Stereo pairs written.
    pub stereo_frames: usize,
    /// Ground-truth states written.
    pub groundtruth_samples: usize,
    /// Position RMSE of the ground truth against the reference after the
    /// first second, m (`None` at rest).
    pub tracking_rmse_m: Option<f64>,
}

/// Keeps what the summary and the plot need while the flight streams to disk.
#[derive(Default)]
struct Tally {
    imu_samples: usize,
    stereo_frames: usize,
    groundtruth: Vec<PoseStamped>,
    reference: Vec<PoseStamped>,
}

impl Recorder for Tally {
    fn imu(&mut self, _sample: &ImuSample) -> Result<(), RecorderError> {
        self.imu_samples += 1;
        Ok(())
    }

    fn groundtruth(
        &mut self,
        state: &GroundTruthState,
        reference: Option<&PoseStamped>,
    ) -> Result<(), RecorderError> {
        self.groundtruth.push(PoseStamped {
            timestamp_ns: state.timestamp_ns,
            world_from_body: state.world_from_body,
        });
        self.reference.extend(reference.copied());
        Ok(())
    }

    fn stereo(&mut self, _images: &StereoImages) -> Result<(), RecorderError> {
        self.stereo_frames += 1;
        Ok(())
    }
}

/// Hands every sample to both recorders.
struct Both<'a>(&'a mut dyn Recorder, &'a mut dyn Recorder);

impl Recorder for Both<'_> {
    fn imu(&mut self, sample: &ImuSample) -> Result<(), RecorderError> {
        self.0.imu(sample)?;
        self.1.imu(sample)
    }

    fn groundtruth(
        &mut self,
        state: &GroundTruthState,
        reference: Option<&PoseStamped>,
    ) -> Result<(), RecorderError> {
        self.0.groundtruth(state, reference)?;
        self.1.groundtruth(state, reference)
    }

    fn stereo(&mut self, images: &StereoImages) -> Result<(), RecorderError> {
        self.0.stereo(images)?;
        self.1.stereo(images)
    }
}

/// The camera calibrations a dataset states: the rig's, with the
/// extrinsic-error fault's perturbation `body_from_cam0 * E` applied to
/// what is written (the renderer keeps the true extrinsics).
pub fn camera_calibrations(spec: &FlightSpec) -> Result<CameraCalibrations, FaultError> {
    let injector = FaultInjector::new(
        &spec.faults,
        spec.seed,
        spec.duration_s,
        spec.lighting.lights.len(),
    )?;
    let error = injector.extrinsic_error().unwrap_or_else(SE3::identity);
    let body_from_cam0 = spec.camera.body_from_cam0() * error;
    Ok(CameraCalibrations {
        calibration: spec.camera.calibration(),
        body_from_cam: [
            body_from_cam0,
            body_from_cam0 * spec.camera.cam0_from_cam1(),
        ],
        rate_hz: spec.camera.rate_hz,
    })
}

/// The scenario as flown: every default filled in, the room's default
/// lights included.
fn flown_scenario(scenario: &Scenario) -> Scenario {
    Scenario {
        lighting: Some(scenario.lighting()),
        ..scenario.clone()
    }
}

/// Position RMSE between ground truth and reference over the poses after
/// `skip_s`, m; `None` without a reference.
pub fn tracking_rmse_m(
    groundtruth: &[PoseStamped],
    reference: &[PoseStamped],
    skip_s: f64,
) -> Option<f64> {
    let start_ns = groundtruth.first()?.timestamp_ns + (skip_s * 1e9) as i64;
    let squared: Vec<f64> = groundtruth
        .iter()
        .zip(reference)
        .filter(|(g, _)| g.timestamp_ns >= start_ns)
        .map(|(g, r)| {
            (g.world_from_body.translation.vector - r.world_from_body.translation.vector)
                .norm_squared()
        })
        .collect();
    (!squared.is_empty()).then(|| (squared.iter().sum::<f64>() / squared.len() as f64).sqrt())
}

/// Flies `scenario` and writes its dataset to `out` (refusing a non-empty
/// `out` unless `force`); `progress` gets the simulated seconds done.
pub fn generate(
    scenario: &Scenario,
    out: &Path,
    force: bool,
    progress: &mut dyn FnMut(f64),
) -> Result<GenerateSummary, GenerateError> {
    let started = Instant::now();
    let (spec, motion) = scenario.build()?;
    let dataset = DatasetDir::create(out, force)?;
    let root = dataset.path().to_path_buf();
    let cameras = match spec.camera.enabled {
        true => Some(
            camera_calibrations(&spec).map_err(|source| GenerateError::Flight {
                name: scenario.name.clone(),
                source: source.into(),
            })?,
        ),
        false => None,
    };
    let mut euroc = BackgroundRecorder::spawn(EurocRecorder::create(
        &root,
        &spec.imu,
        cameras.as_ref(),
        &spec.faults.records(),
    )?);
    let mut tally = Tally::default();
    let flown = fly(&spec, &motion, &mut Both(&mut euroc, &mut tally), progress);
    let written = euroc.finish().map_err(|source| GenerateError::Recording {
        path: root.clone(),
        source,
    });
    flown.map_err(|source| GenerateError::Flight {
        name: scenario.name.clone(),
        source,
    })?;
    written?.finish()?;

    let scenario_path = root.join("scenario.toml");
    std::fs::write(&scenario_path, flown_scenario(scenario).to_toml()).map_err(|source| {
        GenerateError::Io {
            path: scenario_path.clone(),
            source,
        }
    })?;
    let plot_path = root.join("trajectory.svg");
    let [lx, ly, _] = spec.arena.spec.size_m;
    let mut series = vec![Series {
        label: "ground truth",
        poses: &tally.groundtruth,
    }];
    if !tally.reference.is_empty() {
        series.push(Series {
            label: "reference",
            poses: &tally.reference,
        });
    }
    write_trajectory_svg(
        &plot_path,
        &format!("{}: {}", scenario.name, scenario.description),
        &series,
        Some([-lx / 2.0, lx / 2.0, -ly / 2.0, ly / 2.0]),
    )
    .map_err(|source| GenerateError::Plot {
        path: plot_path.clone(),
        source,
    })?;

    let path = dataset.commit()?;
    Ok(GenerateSummary {
        path,
        simulated_s: spec.duration_s,
        wall_s: started.elapsed().as_secs_f64(),
        imu_samples: tally.imu_samples,
        stereo_frames: tally.stereo_frames,
        groundtruth_samples: tally.groundtruth.len(),
        tracking_rmse_m: tracking_rmse_m(&tally.groundtruth, &tally.reference, 1.0),
    })
}
