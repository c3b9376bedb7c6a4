//! The stereo camera: the rig, lens distortion, image formation, and the
//! pipeline that turns the flight's poses into exposed stereo frames.
//!
//! Frame `k` is stamped `k / rate_hz` (plus the camera-IMU time offset
//! fault, if any) and integrates light over the exposure window centred on
//! its nominal time. With motion blur on, the window is split into
//! sub-frames whose count follows the image-plane motion across it (a fast
//! pass blurs, a hover does not); the renderer averages them.

pub mod distortion;
pub mod rig;
pub mod sensor;

use std::collections::VecDeque;

use muse_core::data::GrayImage;
use muse_core::lie::{SE3, so3};

use self::distortion::DistortionMap;
use self::rig::CameraSpec;
use self::sensor::{Exposure, SensorModel, splitmix64};
use crate::dynamics::arena::Arena;
use crate::faults::FaultInjector;
use crate::render::{
    DynamicBox, LightingSpec, PinholeCamera, RadianceImage, RenderError, Renderer,
    TYPICAL_RADIANCE, View,
};

/// Depth assumed when converting translation into image motion to choose
/// the number of blur sub-frames, m (a typical distance to the walls).
const BLUR_REFERENCE_DEPTH_M: f64 = 2.0;

/// One exposed stereo pair.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoImages {
    /// Index of the frame in the camera's schedule (dropped frames keep
    /// their index, so indices have gaps).
    pub frame_index: u64,
    /// The timestamp written with the images, ns (the nominal time plus the
    /// camera-IMU offset fault).
    pub timestamp_ns: i64,
    /// The time the images really show (middle of the exposure), ns.
    pub exposure_mid_ns: i64,
    /// Exposure window length, ms.
    pub exposure_ms: f64,
    /// Sub-frames averaged into the images (1 = no blur rendered).
    pub subframes: usize,
    /// Left camera (cam0).
    pub left: GrayImage,
    /// Right camera (cam1).
    pub right: GrayImage,
}

/// What the camera produced for one scheduled frame.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameOutcome {
    /// Images were taken.
    Taken(Box<StereoImages>),
    /// The frame-drop fault removed the frame.
    Dropped {
        /// Index of the frame in the schedule.
        frame_index: u64,
    },
}

/// Errors of the camera pipeline.
#[derive(Debug, thiserror::Error)]
pub enum CameraPipelineError {
    /// The camera parameters are invalid.
    #[error(transparent)]
    Spec(#[from] rig::CameraError),
    /// The renderer failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The renderer returned fewer images than the two views asked for.
    #[error("the renderer returned {0} images for a stereo pair")]
    MissingImages(usize),
}

/// The stereo camera of one flight.
pub struct StereoCamera {
    spec: CameraSpec,
    renderer: Renderer,
    sensor: SensorModel,
    distortion: Option<DistortionMap>,
    /// The pinhole the renderer draws: the camera itself when undistorted,
    /// else the distortion map's wider canvas.
    render_camera: PinholeCamera,
    body_from_cam: [SE3; 2],
    /// Body poses at the physics rate, oldest first, trimmed to what the
    /// next exposures can need.
    poses: VecDeque<(i64, SE3)>,
    frame_period_ns: i64,
    next_frame: u64,
    seed: u64,
    /// Whether to render sub-frames across the exposure.
    motion_blur: bool,
}

impl StereoCamera {
    /// A camera rendering `arena` under `lighting`; `seed` drives the
    /// textures and the sensor noise.
    pub fn new(
        spec: &CameraSpec,
        arena: &Arena,
        lighting: &LightingSpec,
        seed: u64,
    ) -> Result<Self, CameraPipelineError> {
        spec.validate()?;
        let renderer = Renderer::new(arena, lighting, seed)?;
        let sensor = SensorModel::new(spec, TYPICAL_RADIANCE);
        let model = spec.camera_model();
        let distortion = model
            .distortion
            .is_some()
            .then(|| DistortionMap::new(&model));
        let render_camera = distortion
            .as_ref()
            .map_or_else(|| PinholeCamera::of(&model), |map| map.render_camera);
        Ok(Self {
            renderer,
            sensor,
            distortion,
            render_camera,
            body_from_cam: [spec.body_from_cam0(), spec.body_from_cam1()],
            poses: VecDeque::new(),
            frame_period_ns: (1e9 / spec.rate_hz).round() as i64,
            next_frame: 0,
            seed,
            motion_blur: spec.motion_blur,
            spec: spec.clone(),
        })
    }

    /// The renderer's adapter, for logs.
    pub fn adapter_description(&self) -> String {
        self.renderer.adapter_description()
    }

    /// Records the body pose at `timestamp_ns` (called every physics step,
    /// in time order).
    pub fn push_pose(&mut self, timestamp_ns: i64, world_from_body: SE3) {
        self.poses.push_back((timestamp_ns, world_from_body));
    }

    /// Nominal time of the next scheduled frame, ns.
    pub fn next_frame_time_ns(&self) -> i64 {
        self.next_frame as i64 * self.frame_period_ns
    }

    /// Takes the next scheduled frame if the poses pushed so far cover its
    /// exposure window; `None` when more flight is needed first.
    /// `planned_camera(t)` is where cam0 is planned to be at `t` (the
    /// reference), for faults placed ahead of the flight (occluders).
    pub fn poll(
        &mut self,
        faults: &FaultInjector,
        planned_camera: &dyn Fn(i64) -> SE3,
    ) -> Result<Option<FrameOutcome>, CameraPipelineError> {
        let frame_index = self.next_frame;
        let nominal_ns = self.next_frame_time_ns();
        let effects = faults.camera_effects(nominal_ns, frame_index, self.spec.exposure_ms);
        let half_window_ns = (effects.exposure_ms * 0.5e6).round() as i64;
        let window_end_ns = nominal_ns + half_window_ns;
        match self.poses.back() {
            Some(&(latest, _)) if latest >= window_end_ns => {}
            _ => return Ok(None),
        }
        self.next_frame += 1;
        let outcome = if effects.dropped {
            FrameOutcome::Dropped { frame_index }
        } else {
            FrameOutcome::Taken(Box::new(self.render_at(
                frame_index,
                nominal_ns,
                faults,
                planned_camera,
            )?))
        };
        // Keep only the poses the next window can reach back to.
        let keep_from = self.next_frame_time_ns() - self.frame_period_ns;
        while self.poses.len() > 2 && self.poses[1].0 <= keep_from {
            self.poses.pop_front();
        }
        Ok(Some(outcome))
    }

    /// Renders and exposes the stereo pair of frame `frame_index`, centred
    /// on `nominal_ns`, from the poses pushed so far (which should cover the
    /// exposure window; the first and last pose are held beyond them),
    /// whether or not the frame-drop fault would drop it.
    pub fn render_at(
        &mut self,
        frame_index: u64,
        nominal_ns: i64,
        faults: &FaultInjector,
        planned_camera: &dyn Fn(i64) -> SE3,
    ) -> Result<StereoImages, CameraPipelineError> {
        let effects = faults.camera_effects(nominal_ns, frame_index, self.spec.exposure_ms);
        let half_window_ns = (effects.exposure_ms * 0.5e6).round() as i64;
        let (window_start_ns, window_end_ns) =
            (nominal_ns - half_window_ns, nominal_ns + half_window_ns);
        let start = self.body_pose_at(window_start_ns);
        let end = self.body_pose_at(window_end_ns);
        let subframes = if self.motion_blur {
            self.subframe_count(
                &(start * self.body_from_cam[0]),
                &(end * self.body_from_cam[0]),
            )
        } else {
            1
        };
        let times: Vec<i64> = if subframes == 1 {
            vec![nominal_ns]
        } else {
            (0..subframes)
                .map(|i| {
                    window_start_ns
                        + ((i as f64 + 0.5) / subframes as f64
                            * (window_end_ns - window_start_ns) as f64)
                            .round() as i64
                })
                .collect()
        };
        let body_poses: Vec<SE3> = times.iter().map(|&t| self.body_pose_at(t)).collect();
        let eyes: [Vec<SE3>; 2] = [0, 1].map(|eye| {
            body_poses
                .iter()
                .map(|p| p * self.body_from_cam[eye])
                .collect()
        });
        let dynamic: Vec<DynamicBox> = faults
            .occluders_at(nominal_ns, planned_camera)
            .map(|o| DynamicBox {
                world_from_box: o.world_from_body,
                half_extents_m: o.half_extents_m,
            })
            .collect();
        let gains = faults.light_gains(nominal_ns);
        let views = [
            View {
                camera: self.render_camera,
                world_from_camera: &eyes[0],
            },
            View {
                camera: self.render_camera,
                world_from_camera: &eyes[1],
            },
        ];
        let radiance = self.renderer.render(&views, &gains, &dynamic)?;
        let exposure = Exposure {
            read_noise_factor: effects.read_noise_factor,
        };
        let [left_radiance, right_radiance, ..] = radiance.as_slice() else {
            return Err(CameraPipelineError::MissingImages(radiance.len()));
        };
        let expose = |eye: u64, image: &RadianceImage| {
            let key = splitmix64(self.seed ^ splitmix64(frame_index.wrapping_mul(2) + eye));
            match &self.distortion {
                Some(map) => self.sensor.expose(&map.apply(image), &exposure, key),
                None => self.sensor.expose(image, &exposure, key),
            }
        };
        // The eyes side by side: the renderer's threads are idle by now.
        let (left, right) = rayon::join(|| expose(0, left_radiance), || expose(1, right_radiance));
        Ok(StereoImages {
            frame_index,
            timestamp_ns: nominal_ns + effects.timestamp_offset_ns,
            exposure_mid_ns: nominal_ns,
            exposure_ms: effects.exposure_ms,
            subframes,
            left,
            right,
        })
    }

    /// Sub-frames needed so that consecutive ones move the image by at most
    /// `blur_step_px`: rotation moves it by `f * angle`, translation by
    /// `f * distance / depth` at the reference depth.
    fn subframe_count(&self, start: &SE3, end: &SE3) -> usize {
        let focal = self.spec.intrinsics[0].max(self.spec.intrinsics[1]);
        let angle = so3::log(&(start.rotation.inverse() * end.rotation)).norm();
        let shift = (end.translation.vector - start.translation.vector).norm();
        let motion_px = focal * (angle + shift / BLUR_REFERENCE_DEPTH_M);
        ((motion_px / self.spec.blur_step_px).ceil() as usize)
            .clamp(1, self.spec.max_blur_subframes)
    }

    /// The body pose at `t_ns`, interpolated between the pushed poses
    /// (linear in translation, slerp in rotation); held at the ends.
    fn body_pose_at(&self, t_ns: i64) -> SE3 {
        let after = self.poses.partition_point(|&(t, _)| t < t_ns);
        match (
            after.checked_sub(1).and_then(|i| self.poses.get(i)),
            self.poses.get(after),
        ) {
            (Some(&(t0, p0)), Some(&(t1, p1))) if t1 > t0 => {
                p0.lerp_slerp(&p1, (t_ns - t0) as f64 / (t1 - t0) as f64)
            }
            (_, Some(&(_, p))) | (Some(&(_, p)), None) => p,
            (None, None) => SE3::identity(),
        }
    }
}
