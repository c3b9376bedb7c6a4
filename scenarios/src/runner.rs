//! The runner: a scenario flown straight into the VIO, in memory, with the
//! ground truth kept for evaluation. Images go from the renderer to the
//! front end without touching the disk; the VIO reads the calibration a
//! dataset of the flight would state (with any extrinsic-error fault in
//! it), as it would from the `sensor.yaml` files.

use muse_core::data::{GroundTruthState, ImuSample, PoseStamped};
use muse_sim::camera::StereoImages;
use muse_sim::faults::FaultError;
use muse_sim::flight::{FlightError, FlightSpec, Recorder, RecorderError, fly};
use muse_vio::camera_model::{CameraModel, StereoRig};
use muse_vio::odometry::{Vio, VioCalibration, VioError, VioEstimate, VioParams};

use crate::generate::camera_calibrations;
use crate::scenario::{Scenario, ScenarioError};

/// Errors of a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The scenario has no camera, and a VIO needs one.
    #[error("scenario {0} has its camera disabled; the VIO needs stereo images")]
    NoCamera(String),
    /// The fault schedule is invalid.
    #[error(transparent)]
    Faults(#[from] FaultError),
    /// The VIO refused its configuration.
    #[error(transparent)]
    Vio(#[from] VioError),
    /// The flight failed, or the VIO failed on what it flew: a VIO error
    /// comes as the flight's recorder error.
    #[error("flight of scenario {name}: {source}")]
    Flight {
        /// The scenario's name.
        name: String,
        /// Why the flight stopped.
        source: FlightError,
    },
}

/// A flight and what the VIO made of it.
#[derive(Debug, Clone)]
pub struct VioRun {
    /// Ground truth at the ground-truth rate.
    pub groundtruth: Vec<GroundTruthState>,
    /// The VIO's estimate at each camera frame it processed.
    pub estimates: Vec<VioEstimate>,
}

impl VioRun {
    /// Ground-truth poses, `world_from_body`.
    pub fn groundtruth_poses(&self) -> Vec<PoseStamped> {
        self.groundtruth
            .iter()
            .map(|s| PoseStamped {
                timestamp_ns: s.timestamp_ns,
                world_from_body: s.world_from_body,
            })
            .collect()
    }

    /// Estimated poses, `world_from_body` in the VIO's world.
    pub fn estimated_poses(&self) -> Vec<PoseStamped> {
        self.estimates.iter().map(VioEstimate::pose).collect()
    }
}

/// The VIO's view of the flight's sensors.
pub fn vio_calibration(spec: &FlightSpec) -> Result<VioCalibration, FaultError> {
    let written = camera_calibrations(spec)?;
    let camera = CameraModel::from_calibration(&written.calibration);
    let rig = StereoRig::from_body_poses(
        camera,
        &written.body_from_cam[0],
        camera,
        &written.body_from_cam[1],
    );
    let body_from_imu = spec.imu.imu_from_body().inverse();
    Ok(VioCalibration {
        rig,
        imu_from_left_camera: body_from_imu.inverse() * written.body_from_cam[0],
        body_from_imu,
        imu_noise: spec.imu.noise,
    })
}

/// Feeds a flight to the VIO as it happens.
struct VioFeeder {
    vio: Vio,
    groundtruth: Vec<GroundTruthState>,
    estimates: Vec<VioEstimate>,
}

impl Recorder for VioFeeder {
    fn imu(&mut self, sample: &ImuSample) -> Result<(), RecorderError> {
        self.vio.push_imu(*sample).map_err(RecorderError::other)
    }

    fn groundtruth(
        &mut self,
        state: &GroundTruthState,
        _reference: Option<&PoseStamped>,
    ) -> Result<(), RecorderError> {
        self.groundtruth.push(*state);
        Ok(())
    }

    fn stereo(&mut self, images: &StereoImages) -> Result<(), RecorderError> {
        let estimates = self
            .vio
            .push_frame(images.timestamp_ns, &images.left, &images.right)
            .map_err(RecorderError::other)?;
        self.estimates.extend(estimates);
        Ok(())
    }
}

/// Flies `scenario` with its cameras into the VIO.
pub fn run_vio(scenario: &Scenario, params: &VioParams) -> Result<VioRun, RunError> {
    if !scenario.camera.enabled {
        return Err(RunError::NoCamera(scenario.name.clone()));
    }
    let (spec, motion) = scenario.build()?;
    let mut feeder = VioFeeder {
        vio: Vio::new(vio_calibration(&spec)?, params.clone())?,
        groundtruth: Vec::new(),
        estimates: Vec::new(),
    };
    fly(&spec, &motion, &mut feeder, &mut |_| {}).map_err(|source| RunError::Flight {
        name: scenario.name.clone(),
        source,
    })?;
    Ok(VioRun {
        groundtruth: feeder.groundtruth,
        estimates: feeder.estimates,
    })
}
