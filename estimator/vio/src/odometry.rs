//! The VIO itself: IMU samples and stereo frames in, a pose with its 6x6
//! covariance out at every camera frame.
//!
//! The first `init_window_s` seconds initialise it ([`super::initializer`]):
//! frames are tracked and their stereo motion chained; then gravity and the
//! velocity are solved for, the filter starts at the window's first frame
//! and replays the window. From then on each frame propagates the filter
//! with the IMU, tracks features (predicted by the gyro rotation), keeps
//! the landmarks that move with the scene and keep their depth (RANSAC
//! over 3D-3D matches, [`super::motion`]: a landmark triangulated at only
//! one of the two frames cannot be checked and is left out), updates
//! against the previous keyframe's landmarks and clones the pose. With no
//! usable features (blackout, blur, occlusion) it propagates on the IMU
//! alone and its covariance grows; with no IMU samples (dropout) it holds
//! the last one across the gap.

use std::collections::VecDeque;

use nalgebra::{Matrix6, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::camera_model::StereoRig;
use super::filter::{Filter, InitialSigmas, LandmarkObservation, pose_covariance_left};
use super::frontend::{FrameFeatures, Frontend, FrontendError, FrontendParams, TrackStats};
use super::initializer::{Alignment, align_static, align_visual_inertial};
use super::motion::{Match, MotionEstimate, estimate_motion};
use muse_core::data::{GrayImage, ImuNoise, ImuSample, PoseStamped};
use muse_core::lie::{SE3, SO3, so3};

/// Everything about the sensors the VIO needs, as a dataset's `sensor.yaml`
/// files state it.
#[derive(Debug, Clone)]
pub struct VioCalibration {
    /// The stereo cameras.
    pub rig: StereoRig,
    /// `imu_from_cam0`: the left camera's pose on the IMU.
    pub imu_from_left_camera: SE3,
    /// `body_from_imu`: the pose output is the body's.
    pub body_from_imu: SE3,
    /// The IMU's noise (Kalibr convention).
    pub imu_noise: ImuNoise,
}

/// Tuning of the VIO.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VioParams {
    /// Feature tracking.
    pub frontend: FrontendParams,
    /// Noise of a feature position in the image, px.
    pub pixel_sigma_px: f64,
    /// Chi-square gate (2 DoF) on a landmark's innovation.
    pub gate_chi2: f64,
    /// Length of the initialisation window, s.
    pub init_window_s: f64,
    /// RANSAC iterations of the motion check.
    pub ransac_iterations: usize,
    /// RANSAC inlier threshold, px.
    pub ransac_threshold_px: f64,
    /// Chi-square gate (3 DoF) on the disagreement of a motion-check
    /// inlier's two triangulations ([`crate::motion`]); 16.27, the
    /// 99.9 % point, by default; infinite turns the depth check off.
    pub depth_gate_chi2: f64,
    /// Initial tilt uncertainty, rad.
    pub initial_tilt_sigma_rad: f64,
    /// Initial velocity uncertainty, m/s.
    pub initial_velocity_sigma_m_s: f64,
    /// Initial gyro bias uncertainty, rad/s.
    pub initial_gyro_bias_sigma_rad_s: f64,
    /// Initial accelerometer bias uncertainty, m/s^2.
    pub initial_accel_bias_sigma_m_s2: f64,
    /// A frame becomes a keyframe (the filter updates against the last
    /// keyframe's landmarks and clones its pose) once the IMU has moved this
    /// far since the last keyframe, m. Frames in between only propagate:
    /// consecutive stereo triangulations of a slowly moving camera share
    /// most of their error, and updating on every one of them would count
    /// the same information many times over.
    pub keyframe_translation_m: f64,
    /// ... or turned this far, degrees.
    pub keyframe_rotation_deg: f64,
    /// ... or this many frames have passed.
    pub keyframe_max_frames: u32,
    /// ... or fewer than this fraction of the keyframe's landmarks are
    /// still tracked.
    pub keyframe_min_tracked_ratio: f64,
    /// Measured IMU samples further apart than this are a dropout, s: the
    /// motion across the gap is bridged by interpolating (or holding) the
    /// samples on either side, and its covariance grows by the
    /// unmeasured-motion sigmas below.
    pub imu_gap_s: f64,
    /// Acceleration the bridged samples may miss during a gap, m/s^2
    /// (one sigma; a quadrotor's manoeuvres).
    pub gap_accel_sigma_m_s2: f64,
    /// Angular rate the bridged samples may miss during a gap, rad/s.
    pub gap_rate_sigma_rad_s: f64,
}

impl Default for VioParams {
    fn default() -> Self {
        Self {
            frontend: FrontendParams::default(),
            pixel_sigma_px: 0.5,
            gate_chi2: 9.21,
            init_window_s: 1.0,
            ransac_iterations: 64,
            ransac_threshold_px: 3.0,
            depth_gate_chi2: 16.27,
            initial_tilt_sigma_rad: 0.02,
            initial_velocity_sigma_m_s: 0.1,
            initial_gyro_bias_sigma_rad_s: 0.005,
            initial_accel_bias_sigma_m_s2: 0.05,
            keyframe_translation_m: 0.05,
            keyframe_rotation_deg: 3.0,
            keyframe_max_frames: 5,
            keyframe_min_tracked_ratio: 0.6,
            imu_gap_s: 0.02,
            gap_accel_sigma_m_s2: 2.0,
            gap_rate_sigma_rad_s: 0.5,
        }
    }
}

/// The estimate at one camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VioEstimate {
    /// Frame time, ns.
    pub timestamp_ns: i64,
    /// `world_from_body`; the world is gravity-aligned (z up) with its
    /// origin and heading at the IMU at the first frame.
    pub world_from_body: SE3,
    /// Covariance of the pose error in the MUSE convention: `T_true =
    /// exp(xi) T_hat`, `xi = [rho; phi]` (m, rad), world frame.
    pub covariance: Matrix6<f64>,
    /// Velocity of the IMU, world frame, m/s.
    pub velocity_world: Vector3<f64>,
    /// Gyro bias estimate, rad/s.
    pub gyro_bias: Vector3<f64>,
    /// Accelerometer bias estimate, m/s^2.
    pub accel_bias: Vector3<f64>,
    /// The front end's track statistics of the frame.
    pub tracks: TrackStats,
    /// Whether the filter updated (and cloned) at this frame; between
    /// keyframes it propagates on the IMU alone.
    pub keyframe: bool,
    /// Landmarks the update used (0 off keyframes).
    pub landmarks_used: usize,
    /// Inlier ratio of the motion check (0 when it could not run).
    pub motion_inlier_ratio: f64,
}

impl VioEstimate {
    /// The pose alone, `world_from_body` at the frame's time.
    pub fn pose(&self) -> PoseStamped {
        PoseStamped {
            timestamp_ns: self.timestamp_ns,
            world_from_body: self.world_from_body,
        }
    }
}

/// Errors of the VIO.
#[derive(Debug, thiserror::Error)]
pub enum VioError {
    /// The front end refused a frame or its parameters.
    #[error(transparent)]
    Frontend(#[from] FrontendError),
    /// Samples or frames went back in time.
    #[error("{what} at {timestamp_ns} ns arrived after {previous_ns} ns")]
    OutOfOrder {
        /// Which stream went back (`"IMU sample"` or `"camera frame"`).
        what: &'static str,
        /// Time of the refused sample or frame, ns.
        timestamp_ns: i64,
        /// Time of the last one accepted on that stream, ns; the refused
        /// one is at or before it.
        previous_ns: i64,
    },
    /// A parameter is out of range.
    #[error("vio.{field} = {value} is invalid: {expected}")]
    Param {
        /// The field of [`VioParams`], as its TOML key names it.
        field: &'static str,
        /// The value it was given, in the field's own unit.
        value: f64,
        /// What the field accepts, in words.
        expected: &'static str,
    },
}

/// A frame kept during initialisation.
struct WindowFrame {
    features: FrameFeatures,
    /// The IMU pose relative to the window's first frame, from stereo
    /// motion; `None` once the chain broke.
    imu0_from_imu: Option<SE3>,
}

enum Phase {
    /// Collecting the initialisation window.
    Initializing {
        frames: Vec<WindowFrame>,
        /// IMU samples from just before the first frame on.
        samples: Vec<ImuSample>,
    },
    /// Filtering.
    Running {
        filter: Box<Filter>,
        /// The time the filter is at, ns.
        time_ns: i64,
        /// The raw IMU sample (interpolated if need be) at `time_ns`.
        sample: ImuSample,
        /// Time of the last measured (not bridged) sample, ns.
        measured_ns: i64,
        /// The last keyframe's features.
        keyframe: FrameFeatures,
        /// Frames since the last keyframe.
        frames_since_keyframe: u32,
        /// The IMU rotation `world_from_imu` at the previous frame, for
        /// the tracker's prediction.
        previous_rotation: SO3,
    },
}

/// The VIO.
pub struct Vio {
    calibration: VioCalibration,
    params: VioParams,
    frontend: Frontend,
    camera_from_imu: SE3,
    /// [`VioParams::pixel_sigma_px`] in normalised image coordinates.
    sigma_normalised: f64,
    /// [`VioParams::ransac_threshold_px`] in normalised image coordinates.
    ransac_threshold_normalised: f64,
    /// Samples not yet used by the filter.
    queue: VecDeque<ImuSample>,
    last_imu_ns: Option<i64>,
    last_frame_ns: Option<i64>,
    phase: Phase,
}

impl Vio {
    /// A VIO for the sensors `calibration` describes.
    pub fn new(calibration: VioCalibration, params: VioParams) -> Result<Self, VioError> {
        for (field, value) in [
            ("pixel_sigma_px", params.pixel_sigma_px),
            ("gate_chi2", params.gate_chi2),
            ("init_window_s", params.init_window_s),
            ("ransac_threshold_px", params.ransac_threshold_px),
            ("imu_gap_s", params.imu_gap_s),
            ("gap_accel_sigma_m_s2", params.gap_accel_sigma_m_s2),
            ("gap_rate_sigma_rad_s", params.gap_rate_sigma_rad_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(VioError::Param {
                    field,
                    value,
                    expected: "a finite number > 0",
                });
            }
        }
        if params.depth_gate_chi2.is_nan() || params.depth_gate_chi2 <= 0.0 {
            return Err(VioError::Param {
                field: "depth_gate_chi2",
                value: params.depth_gate_chi2,
                expected: "a number > 0 (inf turns the depth check off)",
            });
        }
        let focal = calibration.rig.left.fx.max(calibration.rig.left.fy);
        Ok(Self {
            frontend: Frontend::new(calibration.rig, params.frontend)?,
            camera_from_imu: calibration.imu_from_left_camera.inverse(),
            sigma_normalised: params.pixel_sigma_px / focal,
            ransac_threshold_normalised: params.ransac_threshold_px / focal,
            calibration,
            params,
            queue: VecDeque::new(),
            last_imu_ns: None,
            last_frame_ns: None,
            phase: Phase::Initializing {
                frames: Vec::new(),
                samples: Vec::new(),
            },
        })
    }

    /// Takes one IMU sample (in time order).
    pub fn push_imu(&mut self, sample: ImuSample) -> Result<(), VioError> {
        if let Some(previous_ns) = self.last_imu_ns
            && sample.timestamp_ns <= previous_ns
        {
            return Err(VioError::OutOfOrder {
                what: "IMU sample",
                timestamp_ns: sample.timestamp_ns,
                previous_ns,
            });
        }
        self.last_imu_ns = Some(sample.timestamp_ns);
        self.queue.push_back(sample);
        Ok(())
    }

    /// Takes one stereo frame (after the IMU samples up to its time, and
    /// ideally the first one after it) and returns the estimates it
    /// produced: none while initialising, the whole window when
    /// initialisation completes, one afterwards.
    pub fn push_frame(
        &mut self,
        timestamp_ns: i64,
        left: &GrayImage,
        right: &GrayImage,
    ) -> Result<Vec<VioEstimate>, VioError> {
        if let Some(previous_ns) = self.last_frame_ns
            && timestamp_ns <= previous_ns
        {
            return Err(VioError::OutOfOrder {
                what: "camera frame",
                timestamp_ns,
                previous_ns,
            });
        }
        let previous_frame_ns = self.last_frame_ns.replace(timestamp_ns);
        match &mut self.phase {
            Phase::Running { .. } => {
                Ok(self.track(timestamp_ns, left, right)?.into_iter().collect())
            }
            Phase::Initializing { .. } => {
                self.collect(timestamp_ns, previous_frame_ns, left, right)
            }
        }
    }

    /// One frame of the running filter.
    fn track(
        &mut self,
        timestamp_ns: i64,
        left: &GrayImage,
        right: &GrayImage,
    ) -> Result<Option<VioEstimate>, VioError> {
        self.advance_to(timestamp_ns);
        let Phase::Running {
            filter,
            previous_rotation,
            ..
        } = &self.phase
        else {
            return Ok(None);
        };
        let imu_previous_from_imu_now =
            previous_rotation.inverse() * filter.nav.world_from_imu.rotation;
        let predicted = camera_rotation(&self.camera_from_imu, &imu_previous_from_imu_now);
        let features = self
            .frontend
            .process(timestamp_ns, left, right, Some(predicted))?;
        let estimate = self.update_with(features);
        let healthy = matches!(&self.phase, Phase::Running { filter, .. } if filter.is_finite());
        if !healthy {
            // A diverged filter starts over, as a real VIO re-initialises.
            self.phase = Phase::Initializing {
                frames: Vec::new(),
                samples: Vec::new(),
            };
            return Ok(None);
        }
        Ok(estimate)
    }

    /// Propagates the running filter to `timestamp_ns` through the queued
    /// samples, interpolating the sample at the frame's time (or holding the
    /// last one across a gap).
    fn advance_to(&mut self, timestamp_ns: i64) {
        let Phase::Running {
            filter,
            time_ns,
            sample,
            measured_ns,
            ..
        } = &mut self.phase
        else {
            return;
        };
        let params = &self.params;
        let gap_ns = (params.imu_gap_s * 1e9) as i64;
        // Propagates one segment; bridged when the measured samples around
        // it are further apart than a gap.
        let step = |filter: &mut Filter, from: &ImuSample, to: &ImuSample, bridged: bool| {
            filter.propagate(from, to);
            if bridged {
                let dt = (to.timestamp_ns - from.timestamp_ns) as f64 * 1e-9;
                filter.add_unmeasured_motion(
                    dt,
                    params.gap_accel_sigma_m_s2,
                    params.gap_rate_sigma_rad_s,
                );
            }
        };
        while let Some(next) = self.queue.front().copied() {
            if next.timestamp_ns > timestamp_ns {
                break;
            }
            self.queue.pop_front();
            if next.timestamp_ns > *time_ns {
                step(
                    filter,
                    sample,
                    &next,
                    next.timestamp_ns - *measured_ns > gap_ns,
                );
                *sample = next;
                *time_ns = next.timestamp_ns;
                *measured_ns = next.timestamp_ns;
            }
        }
        if *time_ns < timestamp_ns {
            let (at_frame, bridged) = match self.queue.front() {
                Some(next) => (
                    interpolate(sample, next, timestamp_ns),
                    next.timestamp_ns - *measured_ns > gap_ns,
                ),
                None => (
                    ImuSample {
                        timestamp_ns,
                        ..*sample
                    },
                    timestamp_ns - *measured_ns > gap_ns,
                ),
            };
            step(filter, sample, &at_frame, bridged);
            *sample = at_frame;
            *time_ns = timestamp_ns;
        }
    }

    /// The frame's features against the last keyframe: on a keyframe the
    /// visual update and the clone, otherwise nothing but the estimate.
    fn update_with(&mut self, features: FrameFeatures) -> Option<VioEstimate> {
        let Phase::Running {
            filter,
            keyframe,
            frames_since_keyframe,
            previous_rotation,
            ..
        } = &mut self.phase
        else {
            return None;
        };
        *previous_rotation = filter.nav.world_from_imu.rotation;
        *frames_since_keyframe += 1;
        let (landmarks, matches) = pair_up(keyframe, &features);
        let params = &self.params;
        let since_clone = filter.clone.inverse() * filter.nav.world_from_imu;
        let keyframe_landmarks = keyframe
            .features
            .iter()
            .filter(|f| f.triangulated.is_some())
            .count();
        let is_keyframe = since_clone.translation.vector.norm() >= params.keyframe_translation_m
            || since_clone.rotation.angle().to_degrees() >= params.keyframe_rotation_deg
            || *frames_since_keyframe >= params.keyframe_max_frames
            || (landmarks.len() as f64)
                < params.keyframe_min_tracked_ratio * keyframe_landmarks as f64;
        if !is_keyframe {
            return Some(estimate_of(
                filter,
                &self.calibration.body_from_imu,
                &features,
                false,
                0,
                0.0,
            ));
        }
        let motion = check_motion(
            &matches,
            params.ransac_iterations,
            self.ransac_threshold_normalised,
            params.depth_gate_chi2,
            features.timestamp_ns,
        );
        // The motion check's inliers; every landmark when it could not run
        // (the filter's gate alone then).
        let kept: Vec<LandmarkObservation> = match &motion {
            Some(estimate) => matches
                .iter()
                .zip(&estimate.inliers)
                .filter(|(_, inlier)| **inlier)
                .map(|((index, _), _)| landmarks[*index])
                .collect(),
            None => landmarks,
        };
        let used = filter.update(
            &self.camera_from_imu,
            &kept,
            self.sigma_normalised,
            params.gate_chi2,
        );
        filter.clone_current_pose();
        let inlier_ratio = motion.as_ref().map_or(0.0, |m| m.inlier_ratio);
        let estimate = estimate_of(
            filter,
            &self.calibration.body_from_imu,
            &features,
            true,
            used,
            inlier_ratio,
        );
        *keyframe = features;
        *frames_since_keyframe = 0;
        Some(estimate)
    }

    /// One frame of the initialisation window.
    fn collect(
        &mut self,
        timestamp_ns: i64,
        previous_frame_ns: Option<i64>,
        left: &GrayImage,
        right: &GrayImage,
    ) -> Result<Vec<VioEstimate>, VioError> {
        let Phase::Initializing { frames, samples } = &mut self.phase else {
            return Ok(Vec::new());
        };
        if frames.is_empty() {
            samples.clear();
        }
        samples.extend(self.queue.drain(..));
        if frames.is_empty() {
            // Keep one sample before the first frame, for interpolation.
            let keep_from = samples
                .partition_point(|s| s.timestamp_ns <= timestamp_ns)
                .saturating_sub(1);
            samples.drain(..keep_from);
        }
        let predicted = previous_frame_ns.map(|t0| {
            camera_rotation(
                &self.camera_from_imu,
                &gyro_rotation(samples, t0, timestamp_ns),
            )
        });
        let features = self
            .frontend
            .process(timestamp_ns, left, right, predicted)?;
        let imu0_from_imu = match frames.last() {
            None => Some(SE3::identity()),
            Some(last) => last.imu0_from_imu.and_then(|pose| {
                let (_, matches) = pair_up(&last.features, &features);
                let motion = check_motion(
                    &matches,
                    self.params.ransac_iterations,
                    self.ransac_threshold_normalised,
                    self.params.depth_gate_chi2,
                    timestamp_ns,
                )?;
                let imu_from_camera = self.calibration.imu_from_left_camera;
                let previous_from_current_imu = imu_from_camera
                    * motion.current_from_previous.inverse()
                    * imu_from_camera.inverse();
                Some(pose * previous_from_current_imu)
            }),
        };
        frames.push(WindowFrame {
            features,
            imu0_from_imu,
        });
        let first_ns = frames[0].features.timestamp_ns;
        if ((timestamp_ns - first_ns) as f64) * 1e-9 < self.params.init_window_s {
            return Ok(Vec::new());
        }
        Ok(self.start_filter())
    }

    /// Ends the initialisation: aligns, starts the filter at the first
    /// frame and replays the window.
    fn start_filter(&mut self) -> Vec<VioEstimate> {
        let Phase::Initializing { frames, samples } = std::mem::replace(
            &mut self.phase,
            Phase::Initializing {
                frames: Vec::new(),
                samples: Vec::new(),
            },
        ) else {
            return Vec::new();
        };
        let first_ns = frames[0].features.timestamp_ns;
        let window: Vec<ImuSample> = resample_from(&samples, first_ns);
        let chain: Vec<(i64, SE3)> = frames
            .iter()
            .map_while(|f| f.imu0_from_imu.map(|p| (f.features.timestamp_ns, p)))
            .collect();
        let alignment = align_visual_inertial(&chain, &window).or_else(|| align_static(&window));
        let Some(alignment) = alignment else {
            return Vec::new();
        };
        let sigmas = self.initial_sigmas(&alignment);
        let filter = Filter::new(
            alignment.initial_state(),
            self.calibration.imu_noise,
            &sigmas,
        );
        let mut frames = frames.into_iter();
        let (Some(first), Some(&start_sample)) = (frames.next(), window.first()) else {
            return Vec::new();
        };
        let mut estimates = vec![estimate_of(
            &filter,
            &self.calibration.body_from_imu,
            &first.features,
            true,
            0,
            0.0,
        )];
        self.phase = Phase::Running {
            previous_rotation: filter.nav.world_from_imu.rotation,
            filter: Box::new(filter),
            time_ns: first_ns,
            measured_ns: first_ns,
            sample: start_sample,
            keyframe: first.features,
            frames_since_keyframe: 0,
        };
        // Replay: the window's samples go back in front of the queue.
        for s in window.iter().rev().filter(|s| s.timestamp_ns > first_ns) {
            self.queue.push_front(*s);
        }
        for frame in frames {
            self.advance_to(frame.features.timestamp_ns);
            estimates.extend(self.update_with(frame.features));
        }
        estimates
    }

    fn initial_sigmas(&self, alignment: &Alignment) -> InitialSigmas {
        let p = &self.params;
        InitialSigmas {
            tilt_rad: p.initial_tilt_sigma_rad,
            // Without the visual motion the start may not have been at rest.
            velocity_m_s: if alignment.visual {
                p.initial_velocity_sigma_m_s
            } else {
                1.0
            },
            gyro_bias_rad_s: p.initial_gyro_bias_sigma_rad_s,
            accel_bias_m_s2: p.initial_accel_bias_sigma_m_s2,
        }
    }
}

/// A recorded IMU log handed to a [`Vio`] frame by frame, as it would
/// arrive live.
pub struct ImuFeed<'a> {
    samples: &'a [ImuSample],
    next: usize,
}

impl<'a> ImuFeed<'a> {
    /// A feed of `samples` (in time order), from the first.
    pub fn new(samples: &'a [ImuSample]) -> Self {
        Self { samples, next: 0 }
    }

    /// Pushes the samples not yet pushed up to and including the first one
    /// at or after `frame_ns`, so that [`Vio::push_frame`] can interpolate
    /// the IMU at the frame's time.
    pub fn push_through(&mut self, vio: &mut Vio, frame_ns: i64) -> Result<(), VioError> {
        while let Some(sample) = self.samples.get(self.next) {
            vio.push_imu(*sample)?;
            self.next += 1;
            if sample.timestamp_ns >= frame_ns {
                break;
            }
        }
        Ok(())
    }
}

/// The estimate of the filter's current state.
fn estimate_of(
    filter: &Filter,
    body_from_imu: &SE3,
    features: &FrameFeatures,
    keyframe: bool,
    landmarks_used: usize,
    motion_inlier_ratio: f64,
) -> VioEstimate {
    let world_from_imu = filter.nav.world_from_imu;
    VioEstimate {
        timestamp_ns: features.timestamp_ns,
        world_from_body: world_from_imu * body_from_imu.inverse(),
        covariance: pose_covariance_left(&filter.covariance, &world_from_imu.translation.vector),
        velocity_world: filter.nav.velocity_world,
        gyro_bias: filter.gyro_bias,
        accel_bias: filter.accel_bias,
        tracks: features.stats,
        keyframe,
        landmarks_used,
        motion_inlier_ratio,
    }
}

/// The landmarks of `previous` seen again in `current`, and the 3D-3D
/// matches among them (with the index of their landmark) for the motion
/// check.
fn pair_up(
    previous: &FrameFeatures,
    current: &FrameFeatures,
) -> (Vec<LandmarkObservation>, Vec<(usize, Match)>) {
    let mut landmarks = Vec::new();
    let mut matches = Vec::new();
    for feature in &current.features {
        let Some(before) = previous.features.iter().find(|f| f.id == feature.id) else {
            continue;
        };
        let Some(point) = before.triangulated else {
            continue;
        };
        let observed = Vector2::new(feature.left_normalised[0], feature.left_normalised[1]);
        if let Some(now) = feature.triangulated {
            matches.push((
                landmarks.len(),
                Match {
                    previous: point.point_in_left,
                    current: now.point_in_left,
                    previous_covariance: point.covariance,
                    current_covariance: now.covariance,
                    observed,
                },
            ));
        }
        landmarks.push(LandmarkObservation {
            point_in_previous_camera: point.point_in_left,
            point_covariance: point.covariance,
            normalised_now: observed,
        });
    }
    (landmarks, matches)
}

/// The stereo motion of the matches of [`pair_up`], RANSAC drawn from a
/// seed of the frame's time so that runs repeat.
fn check_motion(
    matches: &[(usize, Match)],
    iterations: usize,
    threshold_normalised: f64,
    depth_gate: f64,
    timestamp_ns: i64,
) -> Option<MotionEstimate> {
    let matches: Vec<Match> = matches.iter().map(|(_, m)| *m).collect();
    estimate_motion(
        &matches,
        iterations,
        threshold_normalised,
        depth_gate,
        timestamp_ns as u64,
    )
}

/// The IMU sample at `t_ns` between `a` and `b`, linearly interpolated.
fn interpolate(a: &ImuSample, b: &ImuSample, t_ns: i64) -> ImuSample {
    let s = ((t_ns - a.timestamp_ns) as f64 / (b.timestamp_ns - a.timestamp_ns).max(1) as f64)
        .clamp(0.0, 1.0);
    ImuSample {
        timestamp_ns: t_ns,
        gyro: a.gyro + (b.gyro - a.gyro) * s,
        accel: a.accel + (b.accel - a.accel) * s,
    }
}

/// The samples from `t_ns` on, the first interpolated at `t_ns`.
fn resample_from(samples: &[ImuSample], t_ns: i64) -> Vec<ImuSample> {
    let after = samples.partition_point(|s| s.timestamp_ns <= t_ns);
    let first = match (after.checked_sub(1).map(|i| samples[i]), samples.get(after)) {
        (Some(a), Some(b)) => interpolate(&a, b, t_ns),
        (Some(a), None) => ImuSample {
            timestamp_ns: t_ns,
            ..a
        },
        (None, Some(b)) => ImuSample {
            timestamp_ns: t_ns,
            ..*b
        },
        (None, None) => return Vec::new(),
    };
    std::iter::once(first)
        .chain(samples[after..].iter().copied())
        .collect()
}

/// The left camera's `cam_now_from_cam_previous`, the tracker's prediction,
/// for an IMU rotation `imu_previous_from_imu_now`.
fn camera_rotation(camera_from_imu: &SE3, imu_previous_from_imu_now: &SO3) -> SO3 {
    let r = camera_from_imu.rotation;
    r * imu_previous_from_imu_now.inverse() * r.inverse()
}

/// The IMU rotation `imu0_from_imu1` the gyro integrates from `t0` to `t1`
/// (no bias correction: a prediction for the tracker).
fn gyro_rotation(samples: &[ImuSample], t0: i64, t1: i64) -> SO3 {
    let mut rotation = SO3::identity();
    for pair in samples.windows(2) {
        let (start, end) = (pair[0].timestamp_ns.max(t0), pair[1].timestamp_ns.min(t1));
        if end > start {
            let rate = 0.5 * (pair[0].gyro + pair[1].gyro);
            rotation *= so3::exp(&(rate * ((end - start) as f64 * 1e-9)));
        }
    }
    rotation
}
