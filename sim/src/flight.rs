//! One simulated flight: the controller tracks a reference (or the vehicle
//! rests on the floor), rapier integrates at the physics rate, and the IMU
//! and the ground truth are sampled on the way and handed to a
//! [`Recorder`].

use nalgebra::{UnitQuaternion, Vector3, Vector4};

use crate::camera::rig::CameraSpec;
use crate::camera::{CameraPipelineError, FrameOutcome, StereoCamera, StereoImages};
use crate::control::geometric::{ControllerGains, GeometricController};
use crate::dynamics::GRAVITY_M_S2;
use crate::dynamics::arena::Arena;
use crate::dynamics::vehicle::{VehicleError, VehicleParams};
use crate::dynamics::world::{BodyState, QuadrotorWorld};
use crate::faults::{FaultError, FaultInjector, FaultSchedule};
use crate::imu::{ImuModel, ImuSpec};
use crate::render::LightingSpec;
use crate::trajectory::{FlatState, Trajectory};
use muse_core::data::{GroundTruthState, ImuSample, PoseStamped};
use muse_core::formats::FormatError;
use muse_core::lie::SE3;

/// Nanoseconds per second.
const NS_PER_S: i64 = 1_000_000_000;

/// Distance from the reference (m) beyond which the flight is declared lost.
const MAX_TRACKING_ERROR_M: f64 = 1.0;

/// Time the vehicle is left to settle on the floor before a recording at
/// rest begins, s.
const SETTLE_S: f64 = 2.0;

/// Sample rates of one flight.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    /// Physics and control rate, Hz.
    pub physics_hz: f64,
    /// Ground-truth output rate, Hz; must divide the physics rate.
    pub groundtruth_hz: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            physics_hz: 1000.0,
            groundtruth_hz: 200.0,
        }
    }
}

/// What the vehicle does during the flight.
pub enum Motion {
    /// Fly the reference trajectory with the geometric controller, starting
    /// on it.
    Track(Box<dyn Trajectory>),
    /// Sit on the floor with the motors off.
    Rest {
        /// Horizontal position on the floor, m.
        position_xy_m: [f64; 2],
        /// Heading, rad.
        yaw_rad: f64,
    },
}

impl Motion {
    /// Where the body is planned to be at `t_ns`: the reference pose
    /// (position and yaw) when tracking, the resting pose at rest (a vehicle
    /// of the given half height on the floor).
    pub fn planned_body_pose(&self, t_ns: i64, half_height_m: f64) -> SE3 {
        match self {
            Motion::Track(trajectory) => {
                reference_pose(t_ns, &trajectory.sample(t_ns as f64 / NS_PER_S as f64))
                    .world_from_body
            }
            Motion::Rest {
                position_xy_m,
                yaw_rad,
            } => SE3::from_parts(
                Vector3::new(position_xy_m[0], position_xy_m[1], half_height_m).into(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), *yaw_rad),
            ),
        }
    }
}

/// Everything a flight needs besides its motion.
pub struct FlightSpec {
    /// The room.
    pub arena: Arena,
    /// The airframe.
    pub vehicle: VehicleParams,
    /// Controller bandwidths.
    pub gains: ControllerGains,
    /// The IMU.
    pub imu: ImuSpec,
    /// Physics and ground-truth rates.
    pub rates: Rates,
    /// Flight duration, s.
    pub duration_s: f64,
    /// Seed of every random draw of the flight.
    pub seed: u64,
    /// The stereo camera (rendered only when `camera.enabled`).
    pub camera: CameraSpec,
    /// The room's lights.
    pub lighting: LightingSpec,
    /// Faults injected into the sensors.
    pub faults: FaultSchedule,
}

/// Errors that stop a flight.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The vehicle parameters cannot fly.
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    /// A rate does not divide the physics rate, or is not positive.
    #[error("{field} = {value} Hz must be positive and divide rates.physics_hz = {physics_hz} Hz")]
    Rate {
        /// The rate's key in the scenario, e.g. `imu.rate_hz`.
        field: &'static str,
        /// Its value, Hz.
        value: f64,
        /// The physics rate, Hz.
        physics_hz: f64,
    },
    /// The duration is not a positive number.
    #[error("duration_s = {0} must be a finite number > 0")]
    Duration(f64),
    /// A standard deviation is negative or not finite.
    #[error("{field} = {value} must be a finite number >= 0")]
    Sigma {
        /// The key in the scenario.
        field: &'static str,
        /// Its value, in the key's units.
        value: f64,
    },
    /// The reference passes too close to a wall or an obstacle.
    #[error(
        "the reference trajectory passes {clearance_m:.3} m from the arena's walls or obstacles at t = {time_s:.2} s at {position:?}; the vehicle needs {needed_m:.3} m"
    )]
    Collision {
        /// When on the reference, s.
        time_s: f64,
        /// Where, world frame, m.
        position: [f64; 3],
        /// Distance to the nearest wall or obstacle there, m.
        clearance_m: f64,
        /// The vehicle's bounding radius, m.
        needed_m: f64,
    },
    /// The controller lost the reference.
    #[error(
        "the vehicle left the reference by {error_m:.2} m at t = {time_s:.2} s: the trajectory is too aggressive for this vehicle"
    )]
    LostTrack {
        /// When, s.
        time_s: f64,
        /// Distance between the vehicle and the reference then, m.
        error_m: f64,
    },
    /// The fault schedule is invalid.
    #[error(transparent)]
    Faults(#[from] FaultError),
    /// The camera could not be set up or failed to render.
    #[error(transparent)]
    Camera(#[from] CameraPipelineError),
    /// The recorder failed (e.g. a write error).
    #[error("recording failed: {0}")]
    Recorder(#[from] RecorderError),
}

/// Why a [`Recorder`] could not take a sample.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// Writing a file of the recording failed; the error names the file.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// Stereo images were handed to a recording set up without cameras.
    #[error("stereo images at {timestamp_ns} ns for a recording without cameras")]
    NoCameras {
        /// The images' timestamp, ns.
        timestamp_ns: i64,
    },
    /// The thread of a [`crate::record::BackgroundRecorder`] stopped before
    /// the flight ended; its `finish` returns the thread's own error.
    #[error("the recording thread stopped early")]
    Stopped,
    /// The thread of a [`crate::record::BackgroundRecorder`] panicked.
    #[error("the recording thread panicked")]
    Panicked,
    /// A recorder outside this crate failed, such as the VIO a flight is
    /// fed to.
    #[error(transparent)]
    Other(Box<dyn std::error::Error + Send + Sync>),
}

impl RecorderError {
    /// Wraps the error of a recorder outside this crate.
    pub fn other(error: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Other(Box::new(error))
    }
}

/// Receives a flight's samples as they are produced.
pub trait Recorder {
    /// One IMU sample.
    fn imu(&mut self, sample: &ImuSample) -> Result<(), RecorderError>;
    /// One ground-truth state, with the reference pose at the same instant
    /// when the vehicle tracks one.
    fn groundtruth(
        &mut self,
        state: &GroundTruthState,
        reference: Option<&PoseStamped>,
    ) -> Result<(), RecorderError>;
    /// One stereo pair (not called for dropped frames).
    fn stereo(&mut self, images: &StereoImages) -> Result<(), RecorderError>;
}

/// A whole flight kept in memory.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// IMU samples.
    pub imu: Vec<ImuSample>,
    /// Ground-truth states.
    pub groundtruth: Vec<GroundTruthState>,
    /// Reference poses at the ground-truth stamps (empty at rest).
    pub reference: Vec<PoseStamped>,
    /// Stereo pairs (about 180 kB each at 376 x 240: keep flights with
    /// cameras short when recording into memory).
    pub frames: Vec<StereoImages>,
}

impl Recorder for Recording {
    fn imu(&mut self, sample: &ImuSample) -> Result<(), RecorderError> {
        self.imu.push(*sample);
        Ok(())
    }

    fn groundtruth(
        &mut self,
        state: &GroundTruthState,
        reference: Option<&PoseStamped>,
    ) -> Result<(), RecorderError> {
        self.groundtruth.push(*state);
        self.reference.extend(reference.copied());
        Ok(())
    }

    fn stereo(&mut self, images: &StereoImages) -> Result<(), RecorderError> {
        self.frames.push(images.clone());
        Ok(())
    }
}

/// The pose a reference asks for: its position, with the heading's yaw.
pub fn reference_pose(timestamp_ns: i64, reference: &FlatState) -> PoseStamped {
    PoseStamped {
        timestamp_ns,
        world_from_body: SE3::from_parts(
            reference.position.into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), reference.yaw),
        ),
    }
}

/// Flies the motion for `spec.duration_s`, handing every sample to
/// `recorder`, and calling `progress` with the simulated seconds done every
/// simulated second.
pub fn fly(
    spec: &FlightSpec,
    motion: &Motion,
    recorder: &mut dyn Recorder,
    progress: &mut dyn FnMut(f64),
) -> Result<(), FlightError> {
    fly_for(spec, motion, spec.duration_s, recorder, progress)
}

/// Flies only the first `duration_s` seconds of the flight `spec`
/// describes (at most `spec.duration_s`; the fault schedule is still
/// checked against the whole flight).
pub fn fly_for(
    spec: &FlightSpec,
    motion: &Motion,
    duration_s: f64,
    recorder: &mut dyn Recorder,
    progress: &mut dyn FnMut(f64),
) -> Result<(), FlightError> {
    spec.vehicle.validate(GRAVITY_M_S2)?;
    if !(spec.duration_s.is_finite() && spec.duration_s > 0.0) {
        return Err(FlightError::Duration(spec.duration_s));
    }
    for (field, value) in [
        (
            "imu.gyro_bias_turn_on_sigma_rad_s",
            spec.imu.gyro_bias_turn_on_sigma_rad_s,
        ),
        (
            "imu.accel_bias_turn_on_sigma_m_s2",
            spec.imu.accel_bias_turn_on_sigma_m_s2,
        ),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(FlightError::Sigma { field, value });
        }
    }
    let physics_hz = spec.rates.physics_hz;
    let imu_every = steps_per_sample("imu.rate_hz", spec.imu.rate_hz, physics_hz)?;
    let groundtruth_every = steps_per_sample(
        "rates.groundtruth_hz",
        spec.rates.groundtruth_hz,
        physics_hz,
    )?;
    if !(physics_hz.is_finite()
        && physics_hz > 0.0
        && (NS_PER_S as f64 / physics_hz).fract() == 0.0)
    {
        return Err(FlightError::Rate {
            field: "rates.physics_hz",
            value: physics_hz,
            physics_hz,
        });
    }
    let dt_ns = (NS_PER_S as f64 / physics_hz) as i64;
    let dt_s = dt_ns as f64 / NS_PER_S as f64;
    let steps = (duration_s.clamp(0.0, spec.duration_s) * physics_hz).round() as u64;

    let controller = GeometricController::new(&spec.vehicle, &spec.gains);
    let (initial, rotor_speeds) = match motion {
        Motion::Track(trajectory) => {
            check_clearance(spec, trajectory.as_ref())?;
            controller.feedforward_state(&trajectory.sample(-dt_s))
        }
        Motion::Rest { .. } => {
            let state = BodyState {
                world_from_body: motion.planned_body_pose(0, spec.vehicle.half_height_m()),
                velocity_world: Vector3::zeros(),
                angular_velocity_body: Vector3::zeros(),
            };
            (state, Vector4::zeros())
        }
    };
    let mut world = QuadrotorWorld::new(
        &spec.arena,
        spec.vehicle.clone(),
        &initial,
        rotor_speeds,
        dt_s,
    );
    // The sensors' kinematics are central differences over the poses around
    // each step, so the world runs before the recording starts: one step
    // on the reference from `-dt`, or, at rest, long enough for the contact
    // solver to settle the body (it sinks a fraction of a millimetre into
    // the floor before it holds).
    match motion {
        Motion::Track(trajectory) => {
            let output = controller.update(
                &world.state(),
                &trajectory.sample(-dt_s),
                &world.rotor_speeds_rad_s(),
            );
            world.step(&output.rotor_speed_commands_rad_s);
        }
        Motion::Rest { .. } => {
            for _ in 0..(SETTLE_S * physics_hz).round() as u64 {
                world.step(&Vector4::zeros());
            }
        }
    }
    let mut imu = ImuModel::new(&spec.imu, spec.seed);
    let injector = FaultInjector::new(
        &spec.faults,
        spec.seed,
        spec.duration_s,
        spec.lighting.lights.len(),
    )?;
    let mut camera = if spec.camera.enabled {
        steps_per_sample("camera.rate_hz", spec.camera.rate_hz, physics_hz)?;
        Some(StereoCamera::new(
            &spec.camera,
            &spec.arena,
            &spec.lighting,
            spec.seed,
        )?)
    } else {
        None
    };
    // Where the camera is planned to be: what places an occluder across its
    // view before the flight gets there.
    let body_from_cam0 = spec.camera.body_from_cam0();
    let half_height_m = spec.vehicle.half_height_m();
    let planned_camera = |t_ns: i64| motion.planned_body_pose(t_ns, half_height_m) * body_from_cam0;
    let steps_per_progress = physics_hz.round().max(1.0) as u64;
    let mut imu_index = 0u64;

    for step in 0..steps {
        let timestamp_ns = step as i64 * dt_ns;
        let time_s = timestamp_ns as f64 / NS_PER_S as f64;
        let state = world.state();
        let (command, reference) = match motion {
            Motion::Track(trajectory) => {
                let reference = trajectory.sample(time_s);
                let error_m =
                    (state.world_from_body.translation.vector - reference.position).norm();
                if error_m > MAX_TRACKING_ERROR_M {
                    return Err(FlightError::LostTrack { time_s, error_m });
                }
                let output = controller.update(&state, &reference, &world.rotor_speeds_rad_s());
                (output.rotor_speed_commands_rad_s, Some(reference))
            }
            Motion::Rest { .. } => (Vector4::zeros(), None),
        };
        let kinematics = world.step(&command);
        let mut biases = imu.biases();
        let effects = injector.imu_effects(timestamp_ns, imu_index);
        if step % imu_every == 0 {
            // Every sample is drawn, dropped or not, so a fault never shifts
            // the noise of the samples around it.
            let (sample, carried) = imu.sample(&kinematics, timestamp_ns);
            biases = carried;
            if let Some(faulted) = effects.apply(&sample) {
                recorder.imu(&faulted)?;
            }
            imu_index += 1;
        }
        if step % groundtruth_every == 0 {
            let truth = GroundTruthState {
                timestamp_ns,
                world_from_body: kinematics.world_from_body,
                velocity_world: kinematics.velocity_world,
                gyro_bias: biases.gyro + effects.gyro_bias_offset,
                accel_bias: biases.accel + effects.accel_bias_offset,
            };
            let reference = reference.map(|r| reference_pose(timestamp_ns, &r));
            recorder.groundtruth(&truth, reference.as_ref())?;
        }
        if let Some(camera) = camera.as_mut() {
            camera.push_pose(timestamp_ns, kinematics.world_from_body);
            while let Some(outcome) = camera.poll(&injector, &planned_camera)? {
                if let FrameOutcome::Taken(images) = outcome {
                    recorder.stereo(&images)?;
                }
            }
        }
        if (step + 1) % steps_per_progress == 0 {
            progress((step + 1) as f64 * dt_s);
        }
    }
    progress(steps as f64 * dt_s);
    Ok(())
}

/// Physics steps between two samples of a sensor at `rate_hz`.
fn steps_per_sample(
    field: &'static str,
    rate_hz: f64,
    physics_hz: f64,
) -> Result<u64, FlightError> {
    let ratio = physics_hz / rate_hz;
    if !(rate_hz.is_finite()
        && rate_hz > 0.0
        && ratio >= 1.0
        && (ratio - ratio.round()).abs() < 1e-9)
    {
        return Err(FlightError::Rate {
            field,
            value: rate_hz,
            physics_hz,
        });
    }
    Ok(ratio.round() as u64)
}

/// Checks the reference at 100 Hz against the room: the vehicle's bounding
/// sphere must stay clear of walls and obstacles.
fn check_clearance(spec: &FlightSpec, trajectory: &dyn Trajectory) -> Result<(), FlightError> {
    let needed_m = spec.vehicle.bounding_radius_m();
    let samples = (spec.duration_s * 100.0).ceil() as u64;
    for i in 0..=samples {
        let time_s = (i as f64 / 100.0).min(spec.duration_s);
        let position = trajectory.sample(time_s).position;
        let clearance_m = spec.arena.clearance(&position);
        if clearance_m < needed_m {
            return Err(FlightError::Collision {
                time_s,
                position: position.into(),
                clearance_m,
                needed_m,
            });
        }
    }
    Ok(())
}
