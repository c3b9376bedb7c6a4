//! The VIO front end: FAST corners tracked frame to frame in the left image
//! with pyramidal Lucas-Kanade (kornia-imgproc), checked forward-backward,
//! topped up over a grid, matched into the right image and triangulated.
//!
//! One [`Frontend::process`] call per stereo pair:
//!
//! 1. Build the left image's Gaussian pyramid and gradients (and the right
//!    image's pyramid), once; every Lucas-Kanade call of the frame and the
//!    next frame's temporal tracking reuse them.
//! 2. Track the previous frame's features left to left, each started where
//!    the gyro's rotation predicts it (the infinite-depth homography
//!    `K R K^-1`, applied through the undistorted points), then track them
//!    back and keep those whose round trip closes within
//!    [`FrontendParams::forward_backward_threshold_px`].
//! 3. Top up with FAST-9 corners in the grid cells holding fewer than their
//!    share, strongest first, away from existing features.
//! 4. Match every feature into the right image (ZNCC along the row of a
//!    rectified rig, or Lucas-Kanade started on the epipolar line), check
//!    the epipolar constraint and the disparity, and triangulate.
//!
//! Frames: pixels `[u, v]` with `(0, 0)` the centre of the top-left pixel;
//! normalised coordinates and 3D points in the left camera frame (x right,
//! y down, z forward), see [`crate::camera_model`].
//!
//! The output depends only on the images, the rotations and the parameters:
//! kornia's Lucas-Kanade tracks each point independently inside its rayon
//! loop and its FAST keeps row order, and every choice here (candidate
//! order, grid rounds) breaks ties by position, so results are identical bit
//! for bit on any thread count.

mod detection;
mod params;
mod pyramid;
mod stereo;
#[cfg(test)]
mod tests;

use std::time::Instant;

use kornia_image::{Image, ImageSize};
use kornia_imgproc::optical_flow_pyr_lk::{BorderMode, PyrLKParams, TermCriteria};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

pub use params::{FrontendParams, StereoMatcher};

use self::detection::GridDetector;
use self::pyramid::ImagePyramid;
use self::stereo::RowNcc;
use crate::camera_model::{StereoRig, Triangulated};
use muse_core::data::GrayImage;

/// Lucas-Kanade's window side, pixels: the only size kornia-imgproc 0.2
/// supports.
const LK_WINDOW_PX: usize = 21;
/// Images smaller than this on either side are refused, pixels: the LK
/// window and the FAST ring need room.
const MIN_IMAGE_SIDE_PX: u32 = 32;

/// One feature of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    /// Identifier, unique within a [`Frontend`] and stable while the
    /// feature is tracked.
    pub id: u64,
    /// Frames this feature has been tracked through: 0 when detected in
    /// this frame.
    pub age: u32,
    /// Position in the left image, pixels.
    pub left_px: [f64; 2],
    /// `left_px` undistorted to normalised coordinates (left camera).
    pub left_normalised: [f64; 2],
    /// Position of the match in the right image, pixels; `None` when no
    /// match passed the epipolar and disparity checks.
    pub right_px: Option<[f64; 2]>,
    /// The point triangulated from both observations, in the left camera
    /// frame; `None` without a match or when triangulation refused it (too
    /// deep, behind a camera).
    pub triangulated: Option<Triangulated>,
}

/// Counts and ratios that describe how well a frame was tracked: cheap to
/// compute, and a cue of image quality for the back end and the learned
/// estimator. All counts are numbers of features.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackStats {
    /// Features in this frame (`tracked + new`).
    pub features: usize,
    /// Features carried over from the previous frame.
    pub tracked: usize,
    /// Features detected in this frame.
    pub new: usize,
    /// Previous-frame features not carried over (LK failure, left the
    /// image, or forward-backward rejection).
    pub lost: usize,
    /// Of `lost`: features that LK tracked into the image but whose
    /// backward track failed or missed the start by more than the
    /// threshold.
    pub forward_backward_rejected: usize,
    /// Features with a right-image match.
    pub stereo_matched: usize,
    /// Features with a triangulated point.
    pub triangulated: usize,
    /// Mean [`Feature::age`] of this frame's features, frames; 0 without
    /// features.
    pub mean_track_length: f64,
    /// `tracked` divided by the previous frame's feature count, in
    /// `[0, 1]`; 0 when the previous frame had none (the first frame, or
    /// after a blackout).
    pub tracked_ratio: f64,
}

/// The front end's output for one stereo pair.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFeatures {
    /// Time of the stereo pair, nanoseconds.
    pub timestamp_ns: i64,
    /// Tracked features first (in the previous frame's order), then new
    /// ones.
    pub features: Vec<Feature>,
    /// How the frame went.
    pub stats: TrackStats,
}

/// Wall-clock time of each stage of the last [`Frontend::process`] call,
/// milliseconds. For profiling only: not part of the deterministic output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimings {
    /// Image conversion, pyramid and gradients of the left image.
    pub pyramid_ms: f64,
    /// Temporal Lucas-Kanade, forward and backward.
    pub temporal_tracking_ms: f64,
    /// FAST and the grid top-up.
    pub detection_ms: f64,
    /// Left-to-right matching and its checks (with Lucas-Kanade matching,
    /// the right image's pyramid too).
    pub stereo_matching_ms: f64,
    /// Undistortion and triangulation with covariance.
    pub triangulation_ms: f64,
    /// The whole call.
    pub total_ms: f64,
}

/// What can go wrong in the front end.
#[derive(Debug, thiserror::Error)]
pub enum FrontendError {
    /// A [`FrontendParams`] field is out of range.
    #[error("front-end parameter `{field}` is invalid: {reason}")]
    InvalidParameter {
        /// The field's name.
        field: &'static str,
        /// What the field must satisfy.
        reason: String,
    },
    /// The rig's cameras cannot be processed together.
    #[error("unsupported stereo rig: {0}")]
    UnsupportedRig(String),
    /// An image does not have the size of its camera.
    #[error(
        "{camera} image is {width} x {height} px with {pixels} pixel values; \
         its camera is {expected_width} x {expected_height} px"
    )]
    ImageSize {
        /// `left` or `right`.
        camera: &'static str,
        /// The image's width, pixels.
        width: u32,
        /// The image's height, pixels.
        height: u32,
        /// Length of the image's pixel buffer.
        pixels: usize,
        /// The camera's width, pixels.
        expected_width: u32,
        /// The camera's height, pixels.
        expected_height: u32,
    },
    /// kornia refused an image operation.
    #[error("image processing failed")]
    Image(#[from] kornia_image::ImageError),
    /// kornia's Lucas-Kanade refused its inputs.
    #[error("Lucas-Kanade optical flow failed")]
    OpticalFlow(#[from] kornia_imgproc::optical_flow_pyr_lk::PyrLKError),
}

/// A feature between frames.
#[derive(Debug, Clone, Copy)]
struct Track {
    id: u64,
    age: u32,
    left_px: [f64; 2],
    /// Depth in the left camera at the last triangulation, metres: the
    /// stereo search's starting point.
    depth_m: Option<f64>,
}

/// How features find their right-image match, with its buffers.
enum StereoMatching {
    /// [`StereoMatcher::RowNcc`] on a rectified rig.
    Rows(RowNcc),
    /// Lucas-Kanade into the right image's pyramid.
    Lk(ImagePyramid),
}

/// What the next frame tracks from.
struct PreviousFrame {
    pyramid: ImagePyramid,
    tracks: Vec<Track>,
}

/// The stateful front end: one per camera stream.
pub struct Frontend {
    rig: StereoRig,
    params: FrontendParams,
    rectified: bool,
    lk: PyrLKParams,
    detector: GridDetector,
    stereo: StereoMatching,
    /// The pyramid of the frame before the previous one, refilled with the
    /// next frame.
    spare_pyramid: Option<ImagePyramid>,
    /// Depth at which a feature without one starts its stereo search,
    /// metres: half the maximum disparity.
    default_depth_m: f64,
    previous: Option<PreviousFrame>,
    next_id: u64,
    timings: StageTimings,
}

impl Frontend {
    /// A front end for `rig`. Fails on out-of-range parameters, or a rig
    /// whose cameras differ in resolution or are smaller than 32 x 32 px.
    pub fn new(rig: StereoRig, params: FrontendParams) -> Result<Self, FrontendError> {
        params.validate()?;
        let (width, height) = (rig.left.width, rig.left.height);
        if (rig.right.width, rig.right.height) != (width, height) {
            return Err(FrontendError::UnsupportedRig(format!(
                "left camera is {width} x {height} px, right camera {} x {} px",
                rig.right.width, rig.right.height
            )));
        }
        if width < MIN_IMAGE_SIDE_PX || height < MIN_IMAGE_SIDE_PX {
            return Err(FrontendError::UnsupportedRig(format!(
                "cameras are {width} x {height} px, smaller than \
                 {MIN_IMAGE_SIDE_PX} x {MIN_IMAGE_SIDE_PX}"
            )));
        }
        let rectified = rig.is_rectified();
        let stereo = if rectified && params.stereo_matcher == StereoMatcher::RowNcc {
            StereoMatching::Rows(RowNcc::new(
                params.ncc_half_window_px,
                params.ncc_min_score,
                params.max_disparity_px,
            ))
        } else {
            StereoMatching::Lk(ImagePyramid::new(
                width as usize,
                height as usize,
                params.lk_max_level,
                false,
            )?)
        };
        let lk = PyrLKParams {
            win_size: LK_WINDOW_PX,
            max_level: params.lk_max_level,
            max_iter: params.lk_max_iterations,
            epsilon: params.lk_epsilon_px,
            min_eigen_threshold: params.lk_min_eigenvalue,
            use_initial_flow: true,
            term_criteria: TermCriteria::Both,
            border_mode: BorderMode::Clamp,
        };
        let default_depth_m = rig.left.fx * rig.baseline_m() / (0.5 * params.max_disparity_px);
        Ok(Self {
            detector: GridDetector::new(width, height, &params)?,
            rig,
            params,
            rectified,
            lk,
            stereo,
            spare_pyramid: None,
            default_depth_m,
            previous: None,
            next_id: 0,
            timings: StageTimings::default(),
        })
    }

    /// The rig this front end was built for.
    pub fn rig(&self) -> &StereoRig {
        &self.rig
    }

    /// The parameters this front end was built with.
    pub fn params(&self) -> &FrontendParams {
        &self.params
    }

    /// Stage timings of the last successful [`Self::process`] call.
    pub fn last_timings(&self) -> &StageTimings {
        &self.timings
    }

    /// Processes one stereo pair taken at `timestamp_ns`.
    ///
    /// `predicted_rotation` is `cam_now_from_cam_prev` of the left camera
    /// (from the gyro, integrated over the frame interval); when given,
    /// each tracked feature starts its search where a point at infinity
    /// would move to, which keeps fast rotations trackable.
    ///
    /// Degraded images (black, blurred, occluded) give fewer or no
    /// features and say so in [`FrameFeatures::stats`]; detection restarts
    /// as soon as texture returns. Fails only on images of the wrong size
    /// (or an internal kornia error); the next call then starts afresh.
    pub fn process(
        &mut self,
        timestamp_ns: i64,
        left: &GrayImage,
        right: &GrayImage,
        predicted_rotation: Option<UnitQuaternion<f64>>,
    ) -> Result<FrameFeatures, FrontendError> {
        let started = Instant::now();
        self.check_image("left", left)?;
        self.check_image("right", right)?;
        let previous = self.previous.take();

        let mut left_pyramid = match self.spare_pyramid.take() {
            Some(pyramid) => pyramid,
            None => ImagePyramid::new(
                left.width as usize,
                left.height as usize,
                self.params.lk_max_level,
                true,
            )?,
        };
        left_pyramid.fill(left);
        let pyramid_done = Instant::now();

        let previous_count = previous.as_ref().map_or(0, |p| p.tracks.len());
        let (mut tracks, forward_backward_rejected) = match previous {
            Some(mut previous) => {
                let result =
                    self.track_temporal(&mut previous, &mut left_pyramid, predicted_rotation);
                self.spare_pyramid = Some(previous.pyramid);
                result?
            }
            None => (Vec::new(), 0),
        };
        let tracked = tracks.len();
        let temporal_done = Instant::now();

        let budget = self.params.max_features.saturating_sub(tracked);
        if budget > 0 {
            let size = ImageSize {
                width: left.width as usize,
                height: left.height as usize,
            };
            let image = Image::<u8, 1>::from_size_slice(size, &left.pixels)?;
            let existing: Vec<[f64; 2]> = tracks.iter().map(|t| t.left_px).collect();
            for left_px in self.detector.detect(&image, &existing, budget) {
                tracks.push(Track {
                    id: self.next_id,
                    age: 0,
                    left_px,
                    depth_m: None,
                });
                self.next_id += 1;
            }
        }
        let detection_done = Instant::now();

        let matches = match &mut self.stereo {
            StereoMatching::Rows(row_ncc) => tracks
                .iter()
                .map(|track| {
                    row_ncc
                        .disparity(left, right, track.left_px)
                        .map(|d| [track.left_px[0] - d, track.left_px[1]])
                })
                .collect(),
            StereoMatching::Lk(right_pyramid) => {
                right_pyramid.fill(right);
                match_stereo_lk(
                    &StereoLk {
                        rig: &self.rig,
                        params: &self.params,
                        lk: &self.lk,
                        rectified: self.rectified,
                        default_depth_m: self.default_depth_m,
                    },
                    &mut left_pyramid,
                    right_pyramid,
                    &tracks,
                )?
            }
        };
        let stereo_done = Instant::now();

        let triangulation = self.params.triangulation();
        let features: Vec<Feature> = tracks
            .iter_mut()
            .zip(matches)
            .map(|(track, right_px)| {
                let left_normalised = self.rig.left.undistort(track.left_px);
                let triangulated = right_px.and_then(|right_px| {
                    let right_normalised = self.rig.right.undistort(right_px);
                    self.rig
                        .triangulate(left_normalised, right_normalised, &triangulation)
                });
                if let Some(point) = &triangulated {
                    track.depth_m = Some(point.point_in_left.z);
                }
                Feature {
                    id: track.id,
                    age: track.age,
                    left_px: track.left_px,
                    left_normalised,
                    right_px,
                    triangulated,
                }
            })
            .collect();
        let done = Instant::now();

        let stats = TrackStats {
            features: features.len(),
            tracked,
            new: features.len() - tracked,
            lost: previous_count - tracked,
            forward_backward_rejected,
            stereo_matched: features.iter().filter(|f| f.right_px.is_some()).count(),
            triangulated: features.iter().filter(|f| f.triangulated.is_some()).count(),
            mean_track_length: if features.is_empty() {
                0.0
            } else {
                features.iter().map(|f| f64::from(f.age)).sum::<f64>() / features.len() as f64
            },
            tracked_ratio: if previous_count == 0 {
                0.0
            } else {
                tracked as f64 / previous_count as f64
            },
        };
        self.previous = Some(PreviousFrame {
            pyramid: left_pyramid,
            tracks,
        });
        let ms = |from: Instant, to: Instant| (to - from).as_secs_f64() * 1e3;
        self.timings = StageTimings {
            pyramid_ms: ms(started, pyramid_done),
            temporal_tracking_ms: ms(pyramid_done, temporal_done),
            detection_ms: ms(temporal_done, detection_done),
            stereo_matching_ms: ms(detection_done, stereo_done),
            triangulation_ms: ms(stereo_done, done),
            total_ms: ms(started, done),
        };
        Ok(FrameFeatures {
            timestamp_ns,
            features,
            stats,
        })
    }

    /// Refuses an image whose size is not its camera's.
    fn check_image(&self, camera: &'static str, image: &GrayImage) -> Result<(), FrontendError> {
        let model = if camera == "left" {
            &self.rig.left
        } else {
            &self.rig.right
        };
        let expected = model.width as usize * model.height as usize;
        if image.width != model.width
            || image.height != model.height
            || image.pixels.len() != expected
        {
            return Err(FrontendError::ImageSize {
                camera,
                width: image.width,
                height: image.height,
                pixels: image.pixels.len(),
                expected_width: model.width,
                expected_height: model.height,
            });
        }
        Ok(())
    }

    /// Where a point at infinity seen at `left_px` appears after the left
    /// camera rotates by `rotation` (`cam_now_from_cam_prev`); `None` when
    /// it turns behind the camera.
    fn predict(&self, left_px: [f64; 2], rotation: &Matrix3<f64>) -> Option<[f64; 2]> {
        let [x, y] = self.rig.left.undistort(left_px);
        self.rig
            .left
            .project_point(&(rotation * Vector3::new(x, y, 1.0)))
    }

    /// Tracks the previous frame's features into `current`, forward then
    /// backward. Returns the survivors (aged by one) and how many failed
    /// the forward-backward check.
    fn track_temporal(
        &self,
        previous: &mut PreviousFrame,
        current: &mut ImagePyramid,
        rotation: Option<UnitQuaternion<f64>>,
    ) -> Result<(Vec<Track>, usize), FrontendError> {
        let forward_rotation = rotation.map(|r| r.to_rotation_matrix().into_inner());
        let backward_rotation = forward_rotation.map(|r| r.transpose());

        let mut candidates = Vec::with_capacity(previous.tracks.len());
        let mut points = Vec::with_capacity(previous.tracks.len());
        let mut guesses = Vec::with_capacity(previous.tracks.len());
        for track in &previous.tracks {
            let guess = match &forward_rotation {
                Some(rotation) => self.predict(track.left_px, rotation),
                None => Some(track.left_px),
            };
            // A prediction off the image means the feature has left the view.
            let Some(guess) = guess.filter(|g| self.rig.left.contains(*g, 0.0)) else {
                continue;
            };
            candidates.push(*track);
            points.push(to_f32(track.left_px));
            guesses.push(to_f32(guess));
        }
        let forward = pyramid::track(&mut previous.pyramid, current, &points, &guesses, &self.lk)?;

        let mut moved = Vec::with_capacity(forward.len());
        let mut back_points = Vec::with_capacity(forward.len());
        let mut back_guesses = Vec::with_capacity(forward.len());
        for (track, result) in candidates.iter().zip(&forward) {
            let Some(point) = result else {
                continue;
            };
            let left_px = [f64::from(point[0]), f64::from(point[1])];
            if !self.rig.left.contains(left_px, self.params.border_px) {
                continue;
            }
            let guess = match &backward_rotation {
                Some(rotation) => self.predict(left_px, rotation).unwrap_or(left_px),
                None => left_px,
            };
            moved.push((*track, left_px));
            back_points.push(*point);
            back_guesses.push(to_f32(guess));
        }
        let backward = pyramid::track(
            current,
            &mut previous.pyramid,
            &back_points,
            &back_guesses,
            &self.lk,
        )?;

        let threshold_sq = self.params.forward_backward_threshold_px.powi(2);
        let mut survivors = Vec::with_capacity(moved.len());
        for ((track, left_px), back) in moved.iter().zip(&backward) {
            let closes = back.is_some_and(|back| {
                let du = f64::from(back[0]) - track.left_px[0];
                let dv = f64::from(back[1]) - track.left_px[1];
                du * du + dv * dv <= threshold_sq
            });
            if closes {
                survivors.push(Track {
                    age: track.age.saturating_add(1),
                    left_px: *left_px,
                    ..*track
                });
            }
        }
        let rejected = moved.len() - survivors.len();
        Ok((survivors, rejected))
    }
}

/// What [`match_stereo_lk`] reads from the [`Frontend`].
struct StereoLk<'a> {
    rig: &'a StereoRig,
    params: &'a FrontendParams,
    lk: &'a PyrLKParams,
    rectified: bool,
    default_depth_m: f64,
}

/// The right-image position of each track's Lucas-Kanade match, or `None`
/// where it failed or broke the epipolar or disparity check. Each search
/// starts on the epipolar line, at the track's last depth or the default.
fn match_stereo_lk(
    setup: &StereoLk<'_>,
    left: &mut ImagePyramid,
    right: &mut ImagePyramid,
    tracks: &[Track],
) -> Result<Vec<Option<[f64; 2]>>, FrontendError> {
    let rig = setup.rig;
    let mut points = Vec::with_capacity(tracks.len());
    let mut guesses = Vec::with_capacity(tracks.len());
    let mut normalised = Vec::with_capacity(tracks.len());
    for track in tracks {
        let left_normalised = rig.left.undistort(track.left_px);
        let depth = track.depth_m.unwrap_or(setup.default_depth_m);
        let point_in_left = Vector3::new(left_normalised[0], left_normalised[1], 1.0) * depth;
        let point_in_right = rig.right_from_left * nalgebra::Point3::from(point_in_left);
        let guess = rig
            .right
            .project_point(&point_in_right.coords)
            .unwrap_or(track.left_px);
        points.push(to_f32(track.left_px));
        guesses.push(to_f32(guess));
        normalised.push(left_normalised);
    }
    let results = pyramid::track(left, right, &points, &guesses, setup.lk)?;

    let tolerance = setup.params.epipolar_tolerance_px;
    Ok(results
        .iter()
        .zip(tracks.iter().zip(&normalised))
        .map(|(result, (track, left_normalised))| {
            let point = (*result)?;
            let right_px = [f64::from(point[0]), f64::from(point[1])];
            if !rig.right.contains(right_px, 0.0) {
                return None;
            }
            let consistent = if setup.rectified {
                let disparity = track.left_px[0] - right_px[0];
                (track.left_px[1] - right_px[1]).abs() <= tolerance
                    && disparity > 0.0
                    && disparity < setup.params.max_disparity_px
            } else {
                let right_normalised = rig.right.undistort(right_px);
                rig.epipolar_distance_px(*left_normalised, right_normalised) <= tolerance
            };
            consistent.then_some(right_px)
        })
        .collect())
}

/// A pixel position in kornia's `[x, y]` `f32` form.
fn to_f32(px: [f64; 2]) -> [f32; 2] {
    [px[0] as f32, px[1] as f32]
}
