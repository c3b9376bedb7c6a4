//! Unit tests of the front end on procedural images: a continuous texture of
//! soft-edged squares and plane waves, rendered through exact warps (a
//! translation, the rotation homography `K R K^-1`, a stereo disparity), so
//! that the true motion of every feature is known.

use std::collections::{HashMap, HashSet};
use std::f64::consts::TAU;

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::camera_model::CameraModel;
use muse_core::lie::SE3;

/// The simulator's image width, pixels.
const WIDTH: u32 = 376;
/// The simulator's image height, pixels.
const HEIGHT: u32 = 240;
/// The simulator's stereo baseline, metres.
const BASELINE_M: f64 = 0.11;
/// How far the texture extends beyond the image on every side, pixels: room
/// for the shifts and rotations the tests apply.
const TEXTURE_MARGIN_PX: f64 = 120.0;
/// Half width of a square's soft edge, pixels: smooth enough for sub-pixel
/// matching, sharp enough for FAST.
const EDGE_HALF_WIDTH_PX: f64 = 2.5;
/// Side of the cells that index the texture's squares, pixels.
const BUCKET_PX: f64 = 16.0;
/// Samples per pixel side when rendering.
const SAMPLES_PER_PX: usize = 3;
/// Amplitude of each of the texture's plane waves, grey levels.
const WAVE_AMPLITUDE: f64 = 6.0;

/// The simulator's rectified camera (376 x 240 px, no distortion).
fn muse_camera() -> CameraModel {
    CameraModel {
        width: WIDTH,
        height: HEIGHT,
        fx: 229.327,
        fy: 228.648,
        cx: 183.3575,
        cy: 123.9375,
        distortion: None,
    }
}

/// The simulator's rectified rig: the right camera 0.11 m along the left
/// camera's +x axis.
fn rectified_rig() -> StereoRig {
    StereoRig {
        left: muse_camera(),
        right: muse_camera(),
        right_from_left: SE3::from_parts(
            Translation3::new(-BASELINE_M, 0.0, 0.0),
            UnitQuaternion::identity(),
        ),
    }
}

/// A front end on the simulator's rig.
fn frontend(params: FrontendParams) -> Frontend {
    Frontend::new(rectified_rig(), params).expect("valid rig and parameters")
}

/// A square of the texture: `[u0, u1] x [v0, v1]` pixels, raised by
/// `amplitude` grey levels.
struct Square {
    u: [f64; 2],
    v: [f64; 2],
    amplitude: f64,
}

impl Square {
    /// This square's contribution at `[u, v]`, grey levels.
    fn at(&self, [u, v]: [f64; 2]) -> f64 {
        self.amplitude
            * edge(u - self.u[0])
            * edge(self.u[1] - u)
            * edge(v - self.v[0])
            * edge(self.v[1] - v)
    }
}

/// A plane wave of the texture: `WAVE_AMPLITUDE sin(k . p + phase)` grey
/// levels, `k` in radians per pixel.
struct Wave {
    k: [f64; 2],
    phase: f64,
}

/// A grey-level function of continuous pixel coordinates: mid grey plus a
/// few long plane waves plus random overlapping squares with smooth edges,
/// spread uniformly over the image and [`TEXTURE_MARGIN_PX`] around it.
/// The square corners make FAST corners; the waves give Lucas-Kanade's
/// coarse pyramid levels something to lock on, as natural images do.
struct Texture {
    squares: Vec<Square>,
    waves: Vec<Wave>,
    /// Indices of the squares reaching each [`BUCKET_PX`] cell of the
    /// textured area, row-major; points beyond it use the nearest cell.
    buckets: Vec<Vec<usize>>,
    bucket_cols: usize,
}

impl Texture {
    /// A texture of 900 squares, 6 to 40 px wide, of +-25 to 50 grey
    /// levels, and 12 waves with periods of 16 to 80 px, all drawn from
    /// `seed`.
    fn random(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let extent_u = f64::from(WIDTH) + 2.0 * TEXTURE_MARGIN_PX;
        let extent_v = f64::from(HEIGHT) + 2.0 * TEXTURE_MARGIN_PX;
        let squares: Vec<Square> = (0..900)
            .map(|_| {
                let u0 = rng.random_range(0.0..extent_u) - TEXTURE_MARGIN_PX;
                let v0 = rng.random_range(0.0..extent_v) - TEXTURE_MARGIN_PX;
                let (w, h) = (rng.random_range(6.0..40.0), rng.random_range(6.0..40.0));
                let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                Square {
                    u: [u0, u0 + w],
                    v: [v0, v0 + h],
                    amplitude: sign * rng.random_range(25.0..50.0),
                }
            })
            .collect();
        let waves = (0..12)
            .map(|_| {
                let wavenumber = TAU / rng.random_range(16.0..80.0);
                let direction = rng.random_range(0.0..TAU);
                Wave {
                    k: [wavenumber * direction.cos(), wavenumber * direction.sin()],
                    phase: rng.random_range(0.0..TAU),
                }
            })
            .collect();

        let bucket_cols = (extent_u / BUCKET_PX).ceil() as usize;
        let bucket_rows = (extent_v / BUCKET_PX).ceil() as usize;
        let mut buckets = vec![Vec::new(); bucket_cols * bucket_rows];
        let e = EDGE_HALF_WIDTH_PX;
        for (index, square) in squares.iter().enumerate() {
            for row in
                bucket_of(square.v[0] - e, bucket_rows)..=bucket_of(square.v[1] + e, bucket_rows)
            {
                for col in bucket_of(square.u[0] - e, bucket_cols)
                    ..=bucket_of(square.u[1] + e, bucket_cols)
                {
                    buckets[row * bucket_cols + col].push(index);
                }
            }
        }
        Self {
            squares,
            waves,
            buckets,
            bucket_cols,
        }
    }

    /// The grey level at `p`, unclamped.
    fn intensity(&self, p: [f64; 2]) -> f64 {
        let waves: f64 = self
            .waves
            .iter()
            .map(|w| WAVE_AMPLITUDE * (w.k[0] * p[0] + w.k[1] * p[1] + w.phase).sin())
            .sum();
        let bucket_rows = self.buckets.len() / self.bucket_cols;
        let bucket =
            bucket_of(p[1], bucket_rows) * self.bucket_cols + bucket_of(p[0], self.bucket_cols);
        let squares: f64 = self.buckets[bucket]
            .iter()
            .map(|&i| self.squares[i].at(p))
            .sum();
        128.0 + waves + squares
    }

    /// A camera image whose pixel `p` shows the texture around
    /// `texture_at(p)`: each pixel averages [`SAMPLES_PER_PX`]^2 samples over
    /// its area, as a sensor integrates light.
    fn render(&self, texture_at: impl Fn([f64; 2]) -> [f64; 2]) -> GrayImage {
        let offsets: Vec<f64> = (0..SAMPLES_PER_PX)
            .map(|i| (i as f64 + 0.5) / SAMPLES_PER_PX as f64 - 0.5)
            .collect();
        let mut pixels = Vec::with_capacity((WIDTH * HEIGHT) as usize);
        for v in 0..HEIGHT {
            for u in 0..WIDTH {
                let mut sum = 0.0;
                for dv in &offsets {
                    for du in &offsets {
                        sum += self.intensity(texture_at([f64::from(u) + du, f64::from(v) + dv]));
                    }
                }
                let mean = sum / (SAMPLES_PER_PX * SAMPLES_PER_PX) as f64;
                pixels.push(mean.round().clamp(0.0, 255.0) as u8);
            }
        }
        GrayImage {
            width: WIDTH,
            height: HEIGHT,
            pixels,
        }
    }

    /// The rectified stereo pair of the texture painted on a fronto-parallel
    /// plane with disparity `disparity_px`, shifted by `shift_px`: a texture
    /// point at `p` appears at `p + shift_px` in the left image and
    /// `disparity_px` further left in the right image.
    fn plane_pair(&self, shift_px: [f64; 2], disparity_px: f64) -> (GrayImage, GrayImage) {
        let [du, dv] = shift_px;
        let left = self.render(|[u, v]| [u - du, v - dv]);
        let right = self.render(|[u, v]| [u + disparity_px - du, v - dv]);
        (left, right)
    }
}

/// The soft edge profile: 0 outside, 1 inside, a cubic smoothstep across
/// `x` in `[-EDGE_HALF_WIDTH_PX, EDGE_HALF_WIDTH_PX]`.
fn edge(x: f64) -> f64 {
    let t = ((x + EDGE_HALF_WIDTH_PX) / (2.0 * EDGE_HALF_WIDTH_PX)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// The bucket column (or row, given the rows) holding texture coordinate
/// `x`, pixels, clamped to the `count` buckets.
fn bucket_of(x: f64, count: usize) -> usize {
    let index = ((x + TEXTURE_MARGIN_PX) / BUCKET_PX).floor().max(0.0) as usize;
    index.min(count - 1)
}

/// Disparity of a point `depth_m` metres in front of the simulator's rig,
/// pixels: `fx b / Z`.
fn disparity_px(depth_m: f64) -> f64 {
    muse_camera().fx * BASELINE_M / depth_m
}

/// Where a point at infinity seen at `px` appears after the camera rotates
/// by `cam_now_from_cam_prev`: the homography `K R K^-1`.
fn rotate_pixel(px: [f64; 2], cam_now_from_cam_prev: &UnitQuaternion<f64>) -> [f64; 2] {
    let camera = muse_camera();
    let [x, y] = camera.undistort(px);
    camera
        .project_point(&(cam_now_from_cam_prev * Vector3::new(x, y, 1.0)))
        .expect("the rotation keeps the point in front of the camera")
}

/// An all-black image of the simulator's size.
fn black_image() -> GrayImage {
    GrayImage {
        width: WIDTH,
        height: HEIGHT,
        pixels: vec![0; (WIDTH * HEIGHT) as usize],
    }
}

/// The features of `frame` by id.
fn by_id(frame: &FrameFeatures) -> HashMap<u64, Feature> {
    frame.features.iter().map(|f| (f.id, *f)).collect()
}

/// Distance between two pixels, pixels.
fn distance_px(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The median of `values` (not empty).
fn median(mut values: Vec<f64>) -> f64 {
    assert!(!values.is_empty(), "median of nothing");
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Asserts the bookkeeping of a frame's features and stats, given the
/// previous frame's feature count.
fn assert_stats_consistent(frame: &FrameFeatures, previous_count: usize) {
    let stats = &frame.stats;
    let features = &frame.features;
    assert_eq!(stats.features, features.len(), "{stats:?}");
    assert_eq!(stats.features, stats.tracked + stats.new, "{stats:?}");
    assert_eq!(stats.lost, previous_count - stats.tracked, "{stats:?}");
    assert!(stats.forward_backward_rejected <= stats.lost, "{stats:?}");
    assert!(stats.stereo_matched >= stats.triangulated, "{stats:?}");
    assert!(features.len() <= FrontendParams::default().max_features);
    // Tracked features come first, then the new ones.
    assert!(features[..stats.tracked].iter().all(|f| f.age > 0));
    assert!(features[stats.tracked..].iter().all(|f| f.age == 0));
    let matched = features.iter().filter(|f| f.right_px.is_some()).count();
    let triangulated = features.iter().filter(|f| f.triangulated.is_some()).count();
    assert_eq!(
        (matched, triangulated),
        (stats.stereo_matched, stats.triangulated)
    );
    assert!(
        features
            .iter()
            .all(|f| f.right_px.is_some() || f.triangulated.is_none())
    );
    let ratio = if previous_count == 0 {
        0.0
    } else {
        stats.tracked as f64 / previous_count as f64
    };
    assert_eq!(stats.tracked_ratio, ratio, "{stats:?}");
}

#[test]
fn tracking_recovers_a_known_subpixel_translation() {
    let texture = Texture::random(1);
    let shift = [2.3, -1.7];
    let mut frontend = frontend(FrontendParams::default());
    let (left, right) = texture.plane_pair([0.0, 0.0], disparity_px(3.0));
    let first = frontend
        .process(0, &left, &right, None)
        .expect("first frame");
    let (left, right) = texture.plane_pair(shift, disparity_px(3.0));
    let second = frontend
        .process(1, &left, &right, None)
        .expect("second frame");

    assert!(first.features.len() > 100, "{:?}", first.stats);
    assert_stats_consistent(&second, first.features.len());
    assert!(second.stats.tracked_ratio > 0.8, "{:?}", second.stats);
    let before = by_id(&first);
    let mut max_error_px: f64 = 0.0;
    for feature in &second.features[..second.stats.tracked] {
        let start = before
            .get(&feature.id)
            .expect("a tracked id was in the first frame");
        assert_eq!(feature.age, 1);
        let expected = [start.left_px[0] + shift[0], start.left_px[1] + shift[1]];
        max_error_px = max_error_px.max(distance_px(feature.left_px, expected));
    }
    assert!(max_error_px < 0.1, "tracking error {max_error_px} px");
    let last_id = first.features.iter().map(|f| f.id).max().expect("features");
    assert!(
        second.features[second.stats.tracked..]
            .iter()
            .all(|f| f.id > last_id)
    );
}

#[test]
fn gyro_prediction_keeps_a_large_pure_rotation_trackable() {
    let params = FrontendParams::default();
    let texture = Texture::random(2);
    // A pan of 0.13 rad: 30 px at the image centre, more towards the edges.
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.13, 0.0));
    let first_image = texture.render(|p| p);
    let second_image = texture.render(|p| rotate_pixel(p, &rotation.inverse()));
    let track = |prediction: Option<UnitQuaternion<f64>>| {
        let mut frontend = frontend(params);
        // Points at infinity have no disparity: the right image is the left.
        let first = frontend
            .process(0, &first_image, &first_image, None)
            .expect("first frame");
        let second = frontend
            .process(1, &second_image, &second_image, prediction)
            .expect("second frame");
        assert_stats_consistent(&second, first.features.len());
        (first, second)
    };
    let (first, predicted) = track(Some(rotation));
    let (_, unpredicted) = track(None);

    // Features the rotation carries out of the image cannot be tracked.
    let in_view: HashSet<u64> = first
        .features
        .iter()
        .filter(|f| muse_camera().contains(rotate_pixel(f.left_px, &rotation), params.border_px))
        .map(|f| f.id)
        .collect();
    let tracked = &predicted.features[..predicted.stats.tracked];
    let tracked_in_view = tracked.iter().filter(|f| in_view.contains(&f.id)).count();
    assert!(
        in_view.len() > 100,
        "{} features stay in view",
        in_view.len()
    );
    assert!(predicted.stats.tracked_ratio > 0.8, "{:?}", predicted.stats);
    assert!(
        tracked_in_view as f64 > 0.9 * in_view.len() as f64,
        "{tracked_in_view} of {} tracked",
        in_view.len()
    );
    assert!(
        predicted.stats.tracked > unpredicted.stats.tracked,
        "with prediction {:?}, without {:?}",
        predicted.stats,
        unpredicted.stats
    );

    // Lucas-Kanade fits a translation to each window, which the homography
    // also stretches (by up to 20 % near the edges): some tenths of a pixel
    // of bias, but no false lock.
    let before = by_id(&first);
    let errors: Vec<f64> = tracked
        .iter()
        .map(|f| distance_px(f.left_px, rotate_pixel(before[&f.id].left_px, &rotation)))
        .collect();
    let max_error_px = errors.iter().copied().fold(0.0, f64::max);
    let median_error_px = median(errors);
    assert!(
        median_error_px < 0.3,
        "median tracking error {median_error_px} px"
    );
    assert!(max_error_px < 1.5, "tracking error {max_error_px} px");
}

#[test]
fn forward_backward_check_rejects_tracks_into_an_unrelated_image() {
    let (left, right) = Texture::random(3).plane_pair([0.0, 0.0], disparity_px(3.0));
    let (other_left, other_right) = Texture::random(4).plane_pair([0.0, 0.0], disparity_px(3.0));
    let track = |params: FrontendParams| {
        let mut frontend = frontend(params);
        let first = frontend
            .process(0, &left, &right, None)
            .expect("first frame");
        let second = frontend
            .process(1, &other_left, &other_right, None)
            .expect("second frame");
        assert_stats_consistent(&second, first.features.len());
        (first, second)
    };
    let (first, checked) = track(FrontendParams::default());
    // The same tracks with a threshold that no round trip misses.
    let (_, unchecked) = track(FrontendParams {
        forward_backward_threshold_px: 1e3,
        ..FrontendParams::default()
    });

    assert!(first.features.len() > 100, "{:?}", first.stats);
    let stats = &checked.stats;
    assert!(stats.tracked_ratio < 0.1, "{stats:?}");
    // kornia's Lucas-Kanade gives up only on flat patches, so on a textured
    // image most losses are round trips that failed to close.
    assert!(
        stats.forward_backward_rejected as f64 > 0.7 * stats.lost as f64,
        "{stats:?}"
    );
    assert!(unchecked.stats.tracked_ratio > 0.7, "{:?}", unchecked.stats);
    assert!(stats.new > 0, "{stats:?}");
}

#[test]
fn stereo_matches_a_fronto_parallel_plane_at_its_disparity_and_depth() {
    let params = FrontendParams::default();
    let depth_m = 2.0;
    let disparity = disparity_px(depth_m);
    let (left, right) = Texture::random(5).plane_pair([0.0, 0.0], disparity);
    // Row NCC's sub-pixel step is a parabola through three integer
    // disparities, which is biased by up to 0.2 px on this texture (pixel
    // locking); Lucas-Kanade interpolates the image and is not.
    for (matcher, max_error_px, max_depth_error) in [
        (StereoMatcher::RowNcc, 0.25, 0.02),
        (StereoMatcher::Lk, 0.1, 0.01),
    ] {
        let frame = frontend(FrontendParams {
            stereo_matcher: matcher,
            ..params
        })
        .process(0, &left, &right, None)
        .expect("frame");
        assert_stats_consistent(&frame, 0);
        // Only features whose match lies as far inside the right image as
        // the border: the others have no full patch to match.
        let visible: Vec<&Feature> = frame
            .features
            .iter()
            .filter(|f| f.left_px[0] - disparity >= params.border_px)
            .collect();
        let mut disparity_errors = Vec::new();
        let mut depth_errors = Vec::new();
        for feature in &visible {
            let (Some(right_px), Some(point)) = (feature.right_px, feature.triangulated) else {
                continue;
            };
            let measured = feature.left_px[0] - right_px[0];
            let row_error = (feature.left_px[1] - right_px[1]).abs();
            assert!(
                row_error < max_error_px,
                "{matcher:?}: {row_error} px off the row"
            );
            disparity_errors.push((measured - disparity).abs());
            let z = point.point_in_left.z;
            depth_errors.push((z - depth_m).abs() / depth_m);
            // Triangulation of a rectified pair: Z = fx b / d.
            let closed_form = disparity_px(1.0) / measured;
            assert!(
                (z - closed_form).abs() < 1e-9 * z,
                "{matcher:?}: {z} m, not {closed_form} m"
            );
        }
        let max_error = disparity_errors.iter().copied().fold(0.0, f64::max);
        let max_depth = depth_errors.iter().copied().fold(0.0, f64::max);
        assert!(
            disparity_errors.len() as f64 > 0.9 * visible.len() as f64,
            "{matcher:?}: {} of {} matched",
            disparity_errors.len(),
            visible.len()
        );
        assert!(median(disparity_errors) < 0.05, "{matcher:?}");
        assert!(
            max_error < max_error_px,
            "{matcher:?}: disparity error {max_error} px"
        );
        assert!(
            max_depth < max_depth_error,
            "{matcher:?}: depth error {max_depth}"
        );
    }
}

#[test]
fn blackout_gives_no_features_and_detection_restarts_after_it() {
    let (left, right) = Texture::random(6).plane_pair([0.0, 0.0], disparity_px(3.0));
    let black = black_image();
    let mut frontend = frontend(FrontendParams::default());
    let before = frontend
        .process(0, &left, &right, None)
        .expect("textured frame");
    let during = frontend
        .process(1, &black, &black, None)
        .expect("black frame");
    let after = frontend
        .process(2, &left, &right, None)
        .expect("textured frame");

    assert!(before.features.len() > 100, "{:?}", before.stats);
    assert!(during.features.is_empty());
    assert_stats_consistent(&during, before.features.len());
    assert_eq!(during.stats.lost, before.features.len());
    assert_stats_consistent(&after, 0);
    assert!(after.stats.new > 100, "{:?}", after.stats);
    assert_eq!(after.stats.tracked_ratio, 0.0);
}

#[test]
fn identical_inputs_give_identical_outputs() {
    let texture = Texture::random(7);
    // A small rotation prediction, so that the predicted path runs too.
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(0.001, -0.002, 0.0005));
    let frames: Vec<(GrayImage, GrayImage)> = [[0.0, 0.0], [1.4, 0.6], [3.1, -0.8]]
        .into_iter()
        .map(|shift| texture.plane_pair(shift, disparity_px(2.5)))
        .collect();
    let run = || {
        let mut frontend = frontend(FrontendParams::default());
        frames
            .iter()
            .zip(0..)
            .map(|((left, right), t)| {
                frontend
                    .process(t, left, right, (t > 0).then_some(rotation))
                    .expect("frame")
            })
            .collect::<Vec<_>>()
    };

    let first = run();
    assert!(first[2].stats.tracked > 100, "{:?}", first[2].stats);
    assert!(first[2].stats.triangulated > 100, "{:?}", first[2].stats);
    assert_eq!(first, run());
}

#[test]
fn new_features_spread_over_the_grid_and_keep_their_distance() {
    let params = FrontendParams::default();
    let (left, right) = Texture::random(8).plane_pair([0.0, 0.0], disparity_px(3.0));
    let frame = frontend(params)
        .process(0, &left, &right, None)
        .expect("frame");
    assert_stats_consistent(&frame, 0);

    let (cols, rows) = (params.grid_cols as usize, params.grid_rows as usize);
    let occupied: HashSet<(usize, usize)> = frame
        .features
        .iter()
        .map(|f| {
            let col = (f.left_px[0] * cols as f64 / f64::from(WIDTH)) as usize;
            let row = (f.left_px[1] * rows as f64 / f64::from(HEIGHT)) as usize;
            (col, row)
        })
        .collect();
    assert!(
        occupied.len() as f64 >= 0.8 * (cols * rows) as f64,
        "{} of {} cells hold a feature",
        occupied.len(),
        cols * rows
    );

    let mut closest_px = f64::INFINITY;
    for (i, a) in frame.features.iter().enumerate() {
        for b in &frame.features[i + 1..] {
            closest_px = closest_px.min(distance_px(a.left_px, b.left_px));
        }
    }
    assert!(
        closest_px >= params.min_distance_px,
        "features {closest_px} px apart"
    );
}

#[test]
fn wrong_image_size_and_invalid_parameters_are_refused_by_name() {
    let narrow = GrayImage {
        width: WIDTH - 1,
        height: HEIGHT,
        pixels: vec![0; ((WIDTH - 1) * HEIGHT) as usize],
    };
    let black = black_image();
    let mut frontend = frontend(FrontendParams::default());
    for (left, right, expected) in [(&narrow, &black, "left"), (&black, &narrow, "right")] {
        match frontend.process(0, left, right, None) {
            Err(FrontendError::ImageSize {
                camera,
                width,
                expected_width,
                ..
            }) => {
                assert_eq!(camera, expected);
                assert_eq!((width, expected_width), (WIDTH - 1, WIDTH));
            }
            other => panic!("a {expected} image of the wrong size gave {other:?}"),
        }
    }
    assert!(frontend.process(0, &black, &black, None).is_ok());

    let invalid = [
        (
            FrontendParams {
                grid_cols: 0,
                ..FrontendParams::default()
            },
            "grid_cols/grid_rows",
        ),
        (
            FrontendParams {
                max_features: 0,
                ..FrontendParams::default()
            },
            "max_features",
        ),
        (
            FrontendParams {
                forward_backward_threshold_px: f64::NAN,
                ..FrontendParams::default()
            },
            "forward_backward_threshold_px",
        ),
    ];
    for (params, expected) in invalid {
        match Frontend::new(rectified_rig(), params) {
            Err(FrontendError::InvalidParameter { field, .. }) => assert_eq!(field, expected),
            Err(other) => panic!("`{expected}` gave {other:?}"),
            Ok(_) => panic!("`{expected}` was accepted"),
        }
    }
}
