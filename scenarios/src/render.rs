//! `muse render`: one stereo frame of a scenario, for a person to look at.

use muse_core::data::{GrayImage, GroundTruthState, ImuSample, PoseStamped};
use muse_sim::camera::{CameraPipelineError, StereoCamera, StereoImages};
use muse_sim::faults::{FaultError, FaultInjector};
use muse_sim::flight::{FlightError, Recorder, RecorderError, fly_for};

use crate::scenario::{Scenario, ScenarioError};

/// Errors of a render.
#[derive(Debug, thiserror::Error)]
pub enum RenderFrameError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The time asked for is outside the flight.
    #[error("--time {time_s} s is outside the flight (0 to {duration_s} s)")]
    Time {
        /// The time asked for, s.
        time_s: f64,
        /// The flight's duration, s.
        duration_s: f64,
    },
    /// The flight up to the frame failed.
    #[error(transparent)]
    Flight(#[from] FlightError),
    /// The fault schedule is invalid.
    #[error(transparent)]
    Faults(#[from] FaultError),
    /// The camera failed.
    #[error(transparent)]
    Camera(#[from] CameraPipelineError),
}

/// Keeps the ground-truth poses of a flight.
#[derive(Default)]
struct Poses(Vec<PoseStamped>);

impl Recorder for Poses {
    fn imu(&mut self, _sample: &ImuSample) -> Result<(), RecorderError> {
        Ok(())
    }

    fn groundtruth(
        &mut self,
        state: &GroundTruthState,
        _reference: Option<&PoseStamped>,
    ) -> Result<(), RecorderError> {
        self.0.push(PoseStamped {
            timestamp_ns: state.timestamp_ns,
            world_from_body: state.world_from_body,
        });
        Ok(())
    }

    fn stereo(&mut self, _images: &StereoImages) -> Result<(), RecorderError> {
        Ok(())
    }
}

/// Flies `scenario` up to `time_s` (plus the exposure) and renders the
/// stereo pair centred there, with the faults active at that time.
pub fn render_frame(scenario: &Scenario, time_s: f64) -> Result<StereoImages, RenderFrameError> {
    if !(time_s.is_finite() && (0.0..=scenario.duration_s).contains(&time_s)) {
        return Err(RenderFrameError::Time {
            time_s,
            duration_s: scenario.duration_s,
        });
    }
    let (spec, motion) = scenario.build()?;
    let mut poses = Poses::default();
    let margin_s = 0.1;
    fly_for(&spec, &motion, time_s + margin_s, &mut poses, &mut |_| {})?;
    let injector = FaultInjector::new(
        &spec.faults,
        spec.seed,
        spec.duration_s,
        spec.lighting.lights.len(),
    )?;
    let mut camera = StereoCamera::new(&spec.camera, &spec.arena, &spec.lighting, spec.seed)?;
    for pose in &poses.0 {
        camera.push_pose(pose.timestamp_ns, pose.world_from_body);
    }
    let body_from_cam0 = spec.camera.body_from_cam0();
    let half_height_m = spec.vehicle.half_height_m();
    let planned = |t_ns: i64| motion.planned_body_pose(t_ns, half_height_m) * body_from_cam0;
    let nominal_ns = (time_s * 1e9).round() as i64;
    let frame_index = (time_s * spec.camera.rate_hz).round() as u64;
    Ok(camera.render_at(frame_index, nominal_ns, &injector, &planned)?)
}

/// The two images side by side, left | right, for viewing.
pub fn side_by_side(left: &GrayImage, right: &GrayImage) -> GrayImage {
    let height = left.height.max(right.height);
    let mut pixels = Vec::with_capacity(((left.width + right.width) * height) as usize);
    for v in 0..height {
        for image in [left, right] {
            let row = (v < image.height).then(|| {
                let start = (v * image.width) as usize;
                &image.pixels[start..start + image.width as usize]
            });
            match row {
                Some(row) => pixels.extend_from_slice(row),
                None => pixels.extend(std::iter::repeat_n(0u8, image.width as usize)),
            }
        }
    }
    GrayImage {
        width: left.width + right.width,
        height,
        pixels,
    }
}
