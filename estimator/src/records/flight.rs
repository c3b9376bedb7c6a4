//! One flight as frame-aligned records: what MUSE learns from and runs on.
//!
//! [`load_flight`] builds a [`FlightRecord`] from a run folder as `muse
//! generate` writes it (an EuRoC ASL `mav0/` folder with ground truth, and
//! `faults.csv` beside it): it runs the toy VIO over the stereo frames and,
//! for each frame the VIO gives an estimate for, adds the ground truth at the
//! frame time, the image statistics ([`crate::network::image_statistics`]), the IMU
//! samples since the previous record and whether a fault is active.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix6, Translation3};

use crate::network::encoders::FeatureEncoders;
use crate::network::encoders::inertial::{
    INERTIAL_FEATURE_DIM, INERTIAL_WINDOW_NS, INERTIAL_WINDOW_SAMPLES, ImuWindow,
};
use crate::network::encoders::keypoint::{KEYPOINT_FEATURE_DIM, Thumbnail};
use crate::network::image_statistics::{CameraStatistics, image_statistics};
use muse_core::data::PoseStamped;
use muse_core::data::{GroundTruthState, ImuSample};
use muse_core::formats::FormatError;
use muse_core::formats::covariance::PoseCovariance;
use muse_core::formats::euroc::{EurocPaths, read_groundtruth_csv};
use muse_core::formats::faults::{FaultRecord, read_faults_csv};
use muse_core::formats::image::read_gray_png;
use muse_core::lie::SE3;
use muse_vio::dataset::{DatasetError, VioInput, load_euroc};
use muse_vio::odometry::{ImuFeed, Vio, VioError, VioEstimate, VioParams};

/// Length of the per-frame image-statistics feature vector
/// ([`FrameRecord::image_statistics`]).
pub const IMAGE_STATISTICS_DIM: usize = 16;

/// IMU samples kept per frame: the samples in `(t_{i-1}, t_i]`, resampled
/// to a fixed count (200 Hz IMU, 20 Hz camera: 10 a frame).
pub const IMU_SAMPLES_PER_FRAME: usize = 10;

/// Channels of one IMU sample in [`FrameRecord::imu`]: gyro xyz (rad/s),
/// accelerometer xyz (m/s^2), validity (1 when a real sample backs the
/// slot, 0 in a dropout gap).
pub const IMU_CHANNELS: usize = 7;

/// What is known at one camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// Frame time, ns.
    pub timestamp_ns: i64,
    /// The VIO's `world_from_body` (the VIO's gravity-aligned world).
    pub world_from_body_vio: SE3,
    /// The VIO's covariance of its pose error, MUSE convention
    /// (`T_true = exp(xi) T_hat`, `xi = [rho; phi]`, m and rad, VIO world).
    pub vio_covariance: Matrix6<f64>,
    /// Ground-truth `world_from_body` at the frame time (the simulator's or
    /// mocap's world, which differs from the VIO's by a rigid transform).
    pub world_from_body_true: SE3,
    /// Hand-built image statistics of the stereo pair and the VIO's track
    /// statistics; layout documented where it is computed.
    pub image_statistics: [f32; IMAGE_STATISTICS_DIM],
    /// IMU samples between the previous frame and this one, body frame.
    pub imu: [[f32; IMU_CHANNELS]; IMU_SAMPLES_PER_FRAME],
    /// The frozen keypoint encoder's features of the stereo pair
    /// ([`crate::network::encoders::keypoint`]).
    pub image_features: [f32; KEYPOINT_FEATURE_DIM],
    /// The frozen inertial encoder's features of the last second of IMU
    /// samples ([`crate::network::encoders::inertial`]).
    pub imu_features: [f32; INERTIAL_FEATURE_DIM],
    /// Whether any injected fault is active at this frame (from the
    /// dataset's `faults.csv`); for reporting, never a model input.
    pub fault_active: bool,
}

/// One flight: its name (the run folder) and its frames in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightRecord {
    /// Name of the flight, unique within a dataset (used to split train and
    /// validation by flight).
    pub name: String,
    /// Frames in increasing time.
    pub frames: Vec<FrameRecord>,
}

/// Name of the fault timeline in a run folder (beside `mav0/`).
pub const FAULTS_FILE: &str = "faults.csv";

/// How far before the first record its IMU window reaches, ns: one camera
/// period at 20 Hz, as every later record's window spans.
pub const FIRST_FRAME_IMU_WINDOW_NS: i64 = 50_000_000;

/// Errors of [`load_flight`].
#[derive(Debug, thiserror::Error)]
pub enum FlightLoadError {
    /// The EuRoC folder cannot be read or the VIO refused it.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The ground truth, `faults.csv` or an image cannot be read.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// The VIO refused a frame or a sample.
    #[error(transparent)]
    Vio(#[from] VioError),
    /// A frame lies outside the time span of the ground truth.
    #[error(
        "{path}: the frame at {timestamp_ns} ns is outside the ground truth's span [{first_ns}, {last_ns}] ns"
    )]
    OutsideGroundTruth {
        /// The ground-truth file.
        path: PathBuf,
        /// The frame time, ns.
        timestamp_ns: i64,
        /// First ground-truth time, ns.
        first_ns: i64,
        /// Last ground-truth time, ns.
        last_ns: i64,
    },
    /// The IMU log is too short to tell its sample period.
    #[error("{path}: {count} IMU sample(s), at least 2 are needed to tell the IMU period")]
    TooFewImuSamples {
        /// The IMU file.
        path: PathBuf,
        /// Samples it holds.
        count: usize,
    },
    /// The run folder's path ends without a name (such as `..`).
    /// No pose of an external VIO lies within [`EXTERNAL_MATCH_NS`] of a
    /// camera frame.
    #[error(
        "none of the {poses} external pose(s) is within 5 ms of one of the {frames} camera frame(s)"
    )]
    NoMatchingPoses {
        /// External poses given.
        poses: usize,
        /// Frames of the flight.
        frames: usize,
    },
    /// [`flight_name`] found no name for the run folder (given path): its
    /// path, even canonicalised, ends in no component (`/`), the folder
    /// cannot be canonicalised, or its name is not UTF-8.
    #[error("{0}: the run folder has no name to call the flight by")]
    Unnamed(PathBuf),
}

/// Frames (or IMU windows) the frozen encoders take at a time.
const ENCODER_BATCH: usize = 64;

/// Loads one flight from a run folder (`run_dir/mav0/...`, optional
/// `run_dir/faults.csv`): runs the VIO with `params` over the stereo frames
/// and makes one [`FrameRecord`] per VIO estimate (frames of a VIO that has
/// not initialised yet have none); `progress(done, total)` after each
/// stereo frame. The flight is named after the run folder.
///
/// Per record:
/// - the VIO's pose and covariance as the VIO gives them;
/// - `world_from_body_true`: the ground truth
///   (`mav0/state_groundtruth_estimate0/data.csv`) at the frame time,
///   translation interpolated linearly and rotation by slerp between the
///   two states around it; a frame outside the ground truth's span is an
///   error;
/// - the image statistics of the frame's stereo pair and the VIO's tracks;
/// - the IMU samples in `(t_prev, t]` (`t_prev` the previous record's time,
///   or [`FIRST_FRAME_IMU_WINDOW_NS`] before the first record) resampled to
///   [`IMU_SAMPLES_PER_FRAME`] slots at `t_prev + (k + 1) (t - t_prev) / N`,
///   each taking the nearest sample of the interval; a slot with no sample
///   within 1.5 IMU periods (the median sample spacing of the log) is zeros
///   with validity 0;
/// - `image_features`: `encoders`' keypoint features of the frame's
///   thumbnails;
/// - `imu_features`: `encoders`' inertial features of the samples in
///   `(t - 1 s, t]`, resampled to 200 slots as above;
/// - `fault_active`: whether any interval `[start, end)` of `faults.csv`
///   holds the frame time. A missing `faults.csv` means no faults; a
///   malformed one is an error.
pub fn load_flight(
    run_dir: &Path,
    params: &VioParams,
    encoders: &FeatureEncoders,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<FlightRecord, FlightLoadError> {
    let name = flight_name(run_dir)?;
    let paths = EurocPaths::new(run_dir);
    let input = load_euroc(run_dir)?;
    let imu_period_ns =
        imu_period_ns(&input.imu).ok_or_else(|| FlightLoadError::TooFewImuSamples {
            path: paths.imu_csv(),
            count: input.imu.len(),
        })?;
    let groundtruth_path = paths.groundtruth_csv();
    let groundtruth = read_groundtruth_csv(&groundtruth_path)?;
    let faults = read_faults_if_present(&run_dir.join(FAULTS_FILE))?;
    let observed = run_vio_observing_images(&input, params, progress)?;
    let mut image_features = Vec::with_capacity(observed.len());
    for chunk in observed.chunks(ENCODER_BATCH) {
        let pairs: Vec<(Thumbnail, Thumbnail)> = chunk
            .iter()
            .map(|f| (f.left_thumbnail.clone(), f.right_thumbnail.clone()))
            .collect();
        image_features.extend(encoders.keypoint.stereo_features(&pairs));
    }
    let mut imu_features = Vec::with_capacity(observed.len());
    for chunk in observed.chunks(ENCODER_BATCH) {
        let windows: Vec<ImuWindow> = chunk
            .iter()
            .map(|f| {
                let t = f.estimate.timestamp_ns;
                resample_imu::<INERTIAL_WINDOW_SAMPLES>(
                    &input.imu,
                    t - INERTIAL_WINDOW_NS,
                    t,
                    imu_period_ns,
                )
                .to_vec()
            })
            .collect();
        imu_features.extend(encoders.inertial.features(&windows, encoders.device()));
    }
    let mut frames = Vec::with_capacity(observed.len());
    let mut previous_ns = None;
    for ((frame, image_features), imu_features) in
        observed.iter().zip(image_features).zip(imu_features)
    {
        let t = frame.estimate.timestamp_ns;
        let from_ns = previous_ns.unwrap_or(t - FIRST_FRAME_IMU_WINDOW_NS);
        previous_ns = Some(t);
        frames.push(FrameRecord {
            timestamp_ns: t,
            world_from_body_vio: frame.estimate.world_from_body,
            vio_covariance: frame.estimate.covariance,
            world_from_body_true: groundtruth_at(&groundtruth, t, &groundtruth_path)?,
            image_statistics: image_statistics(
                &frame.left,
                &frame.right,
                &frame.estimate.tracks,
                frame.estimate.motion_inlier_ratio,
                frame.estimate.keyframe,
            ),
            imu: resample_imu(&input.imu, from_ns, t, imu_period_ns),
            image_features,
            imu_features,
            fault_active: fault_active(&faults, t),
        });
    }
    Ok(FlightRecord { name, frames })
}

/// The name [`load_flight`] gives the flight of `run_dir`: the folder's
/// last path component, or that of its canonical path (for `.` and the
/// like).
pub fn flight_name(run_dir: &Path) -> Result<String, FlightLoadError> {
    let unnamed = || FlightLoadError::Unnamed(run_dir.to_path_buf());
    let name = match run_dir.file_name() {
        Some(name) => name.to_os_string(),
        None => run_dir
            .canonicalize()
            .ok()
            .and_then(|path| path.file_name().map(|n| n.to_os_string()))
            .ok_or_else(unnamed)?,
    };
    name.into_string().map_err(|_| unnamed())
}

/// A VIO estimate with the statistics and thumbnails of its frame's
/// images.
struct ObservedFrame {
    estimate: VioEstimate,
    left: CameraStatistics,
    right: CameraStatistics,
    left_thumbnail: Thumbnail,
    right_thumbnail: Thumbnail,
}

/// [`muse_vio::dataset::run_vio`], also taking the statistics and the
/// thumbnail of each image it decodes (so each PNG is decoded once), and
/// pairing every estimate with its frame's.
fn run_vio_observing_images(
    input: &VioInput,
    params: &VioParams,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<ObservedFrame>, FlightLoadError> {
    let mut vio = Vio::new(input.calibration.clone(), params.clone())?;
    let mut imu = ImuFeed::new(&input.imu);
    let mut statistics = Vec::with_capacity(input.frames.len());
    let mut estimates = Vec::with_capacity(input.frames.len());
    for (done, frame) in input.frames.iter().enumerate() {
        imu.push_through(&mut vio, frame.timestamp_ns)?;
        let left = read_gray_png(&frame.left)?;
        let right = read_gray_png(&frame.right)?;
        statistics.push(Some((
            CameraStatistics::of(&left),
            CameraStatistics::of(&right),
            Thumbnail::of(&left),
            Thumbnail::of(&right),
        )));
        estimates.extend(vio.push_frame(frame.timestamp_ns, &left, &right)?);
        progress(done + 1, input.frames.len());
    }
    // Estimates carry their frame's time, and frames are in time order.
    Ok(estimates
        .into_iter()
        .filter_map(|estimate| {
            let index = input
                .frames
                .binary_search_by_key(&estimate.timestamp_ns, |f| f.timestamp_ns)
                .ok()?;
            // Each frame has at most one estimate: its thumbnails move out.
            let (left, right, left_thumbnail, right_thumbnail) = statistics[index].take()?;
            Some(ObservedFrame {
                estimate,
                left,
                right,
                left_thumbnail,
                right_thumbnail,
            })
        })
        .collect())
}

/// The IMU's sample period, ns: the median spacing of consecutive samples
/// (robust to dropout gaps); `None` with fewer than 2 samples.
pub(crate) fn imu_period_ns(samples: &[ImuSample]) -> Option<i64> {
    let mut spacings: Vec<i64> = samples
        .windows(2)
        .map(|pair| pair[1].timestamp_ns - pair[0].timestamp_ns)
        .collect();
    if spacings.is_empty() {
        return None;
    }
    let middle = spacings.len() / 2;
    Some(*spacings.select_nth_unstable(middle).1)
}

/// The samples in `(from_ns, to_ns]` resampled to `N` slots at `from_ns +
/// (k + 1) (to_ns - from_ns) / N`: each slot takes the interval's sample
/// nearest to its time (the earlier on a tie), or zeros with validity 0
/// when none is within 1.5 `period_ns`. Channels as [`IMU_CHANNELS`]
/// describes. A frame's record takes [`IMU_SAMPLES_PER_FRAME`] slots.
pub(crate) fn resample_imu<const N: usize>(
    samples: &[ImuSample],
    from_ns: i64,
    to_ns: i64,
    period_ns: i64,
) -> [[f32; IMU_CHANNELS]; N] {
    let start = samples.partition_point(|s| s.timestamp_ns <= from_ns);
    let end = samples.partition_point(|s| s.timestamp_ns <= to_ns);
    let interval = &samples[start..end.max(start)];
    let slots = N as i64;
    let mut resampled = [[0.0; IMU_CHANNELS]; N];
    for (k, slot) in resampled.iter_mut().enumerate() {
        let slot_ns = from_ns + (to_ns - from_ns) * (k as i64 + 1) / slots;
        let Some(sample) = nearest_sample(interval, slot_ns) else {
            continue;
        };
        // Within 1.5 periods, in integers: 2 |dt| <= 3 period.
        if 2 * (sample.timestamp_ns - slot_ns).abs() <= 3 * period_ns {
            let (g, a) = (sample.gyro, sample.accel);
            *slot = [g.x, g.y, g.z, a.x, a.y, a.z, 1.0].map(|v| v as f32);
        }
    }
    resampled
}

/// The sample of the time-ordered `samples` nearest to `t_ns` (the earlier
/// on a tie); `None` for no samples.
fn nearest_sample(samples: &[ImuSample], t_ns: i64) -> Option<&ImuSample> {
    let after = samples.partition_point(|s| s.timestamp_ns < t_ns);
    let before = after.checked_sub(1).and_then(|i| samples.get(i));
    match (before, samples.get(after)) {
        (Some(b), Some(a)) if a.timestamp_ns - t_ns < t_ns - b.timestamp_ns => Some(a),
        (Some(b), _) => Some(b),
        (None, a) => a,
    }
}

/// The ground-truth `world_from_body` at `timestamp_ns`: translation
/// interpolated linearly and rotation by slerp between the states around
/// it; an error (naming `path`) outside the states' span.
fn groundtruth_at(
    states: &[GroundTruthState],
    timestamp_ns: i64,
    path: &Path,
) -> Result<SE3, FlightLoadError> {
    let outside = || FlightLoadError::OutsideGroundTruth {
        path: path.to_path_buf(),
        timestamp_ns,
        first_ns: states.first().map_or(0, |s| s.timestamp_ns),
        last_ns: states.last().map_or(0, |s| s.timestamp_ns),
    };
    let after = states.partition_point(|s| s.timestamp_ns < timestamp_ns);
    let next = states.get(after).ok_or_else(outside)?;
    if next.timestamp_ns == timestamp_ns {
        return Ok(next.world_from_body);
    }
    let previous = after
        .checked_sub(1)
        .and_then(|i| states.get(i))
        .ok_or_else(outside)?;
    let (a, b) = (&previous.world_from_body, &next.world_from_body);
    let s = (timestamp_ns - previous.timestamp_ns) as f64
        / (next.timestamp_ns - previous.timestamp_ns) as f64;
    let translation = a.translation.vector.lerp(&b.translation.vector, s);
    // `try_slerp` takes the shorter way round and gives `None` only for
    // rotations equal to within the epsilon, where `a`'s is the answer.
    let rotation = a
        .rotation
        .try_slerp(&b.rotation, s, 1e-12)
        .unwrap_or(a.rotation);
    Ok(SE3::from_parts(Translation3::from(translation), rotation))
}

/// The fault intervals of `path`; none when the file does not exist.
fn read_faults_if_present(path: &Path) -> Result<Vec<FaultRecord>, FormatError> {
    if path.exists() {
        read_faults_csv(path)
    } else {
        Ok(Vec::new())
    }
}

/// Whether any fault interval `[start, end)` holds `timestamp_ns`.
fn fault_active(faults: &[FaultRecord], timestamp_ns: i64) -> bool {
    faults
        .iter()
        .any(|f| f.start_ns <= timestamp_ns && timestamp_ns < f.end_ns)
}

/// Largest time between a camera frame and an external VIO pose taken for
/// it, ns.
pub const EXTERNAL_MATCH_NS: i64 = 5_000_000;

/// The pose in `poses` (sorted by time) nearest to `t`, if within
/// [`EXTERNAL_MATCH_NS`].
fn nearest_pose(poses: &[PoseStamped], t: i64) -> Option<usize> {
    let after = poses.partition_point(|p| p.timestamp_ns < t);
    [after.checked_sub(1), Some(after)]
        .into_iter()
        .flatten()
        .filter(|&k| k < poses.len() && (poses[k].timestamp_ns - t).abs() <= EXTERNAL_MATCH_NS)
        .min_by_key(|&k| (poses[k].timestamp_ns - t).abs())
}

/// `flight` with another VIO's poses (and covariances, MUSE convention) in
/// place of the toy VIO's: the plugin use of MUSE on any VIO. Each frame
/// takes the pose nearest in time within 5 ms and keeps its sensor
/// features; frames without one are dropped. Without covariances the
/// covariance is zero (a constant input; the filter-covariance baseline is
/// then meaningless). A covariance is matched by its pose's timestamp.
pub fn with_external_estimates(
    flight: &FlightRecord,
    poses: &[PoseStamped],
    covariances: Option<&[PoseCovariance]>,
) -> Result<FlightRecord, FlightLoadError> {
    let mut poses = poses.to_vec();
    poses.sort_by_key(|p| p.timestamp_ns);
    let frames: Vec<FrameRecord> = flight
        .frames
        .iter()
        .filter_map(|frame| {
            let pose = &poses[nearest_pose(&poses, frame.timestamp_ns)?];
            let covariance = match covariances {
                Some(all) => {
                    all.iter()
                        .find(|c| c.timestamp_ns == pose.timestamp_ns)?
                        .covariance
                }
                None => Matrix6::zeros(),
            };
            Some(FrameRecord {
                world_from_body_vio: pose.world_from_body,
                vio_covariance: covariance,
                ..frame.clone()
            })
        })
        .collect();
    if frames.is_empty() {
        return Err(FlightLoadError::NoMatchingPoses {
            poses: poses.len(),
            frames: flight.frames.len(),
        });
    }
    Ok(FlightRecord {
        name: flight.name.clone(),
        frames,
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::{UnitQuaternion, Vector3};

    use super::*;

    const PERIOD_NS: i64 = 5_000_000;

    /// A sample at `t_ms` whose channels encode the time, so that a test can
    /// tell which sample filled a slot.
    fn sample(t_ms: i64) -> ImuSample {
        let t = t_ms as f64;
        ImuSample {
            timestamp_ns: t_ms * 1_000_000,
            gyro: Vector3::new(t, t + 0.25, t + 0.5),
            accel: Vector3::new(-t, 9.75, t * 0.5),
        }
    }

    fn samples_every_5_ms(from_ms: i64, to_ms: i64, skip: impl Fn(i64) -> bool) -> Vec<ImuSample> {
        (from_ms..=to_ms)
            .step_by(5)
            .filter(|t| !skip(*t))
            .map(sample)
            .collect()
    }

    fn state(t_ns: i64, world_from_body: SE3) -> GroundTruthState {
        GroundTruthState {
            timestamp_ns: t_ns,
            world_from_body,
            velocity_world: Vector3::zeros(),
            gyro_bias: Vector3::zeros(),
            accel_bias: Vector3::zeros(),
        }
    }

    fn fault(start_ns: i64, end_ns: i64) -> FaultRecord {
        FaultRecord {
            start_ns,
            end_ns,
            kind: "lighting".into(),
            intensity: 1.0,
            parameters: String::new(),
        }
    }

    #[test]
    fn imu_slots_on_the_sample_grid_take_the_samples_exactly() {
        let samples = samples_every_5_ms(0, 200, |_| false);
        let slots =
            resample_imu::<IMU_SAMPLES_PER_FRAME>(&samples, 50_000_000, 100_000_000, PERIOD_NS);
        for (k, slot) in slots.iter().enumerate() {
            let t_ms = 55 + 5 * k as i64;
            let s = sample(t_ms);
            let expected = [
                s.gyro.x, s.gyro.y, s.gyro.z, s.accel.x, s.accel.y, s.accel.z, 1.0,
            ];
            assert_eq!(*slot, expected.map(|v| v as f32), "slot {k} at {t_ms} ms");
        }
    }

    #[test]
    fn imu_dropout_gap_gives_validity_zero_beyond_one_and_a_half_periods() {
        // Samples at 65..=85 ms are missing: the slots at 70, 75 and 80 ms are
        // 10 ms or more from any sample, those at 65 and 85 ms borrow the
        // neighbour 5 ms away.
        let samples = samples_every_5_ms(0, 200, |t| (65..=85).contains(&t));
        let slots =
            resample_imu::<IMU_SAMPLES_PER_FRAME>(&samples, 50_000_000, 100_000_000, PERIOD_NS);
        let validity: Vec<f32> = slots.iter().map(|s| s[IMU_CHANNELS - 1]).collect();
        assert_eq!(validity, [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        assert_eq!(slots[3], [0.0; IMU_CHANNELS]);
        assert_eq!(
            slots[2][0], 60.0,
            "the slot at 65 ms takes the sample at 60 ms"
        );
        assert_eq!(
            slots[6][0], 90.0,
            "the slot at 85 ms takes the sample at 90 ms"
        );
    }

    #[test]
    fn imu_slots_use_only_samples_inside_the_frame_interval() {
        // Nothing in (50, 100] ms: every slot is empty even though samples at
        // 50 and 105 ms are within 1.5 periods of the end slots.
        let samples = vec![sample(50), sample(105)];
        let slots =
            resample_imu::<IMU_SAMPLES_PER_FRAME>(&samples, 50_000_000, 100_000_000, PERIOD_NS);
        assert_eq!(slots, [[0.0; IMU_CHANNELS]; IMU_SAMPLES_PER_FRAME]);
        assert_eq!(resample_imu(&[], 0, 50_000_000, PERIOD_NS), slots);
    }

    #[test]
    fn imu_period_is_the_median_spacing_despite_a_gap() {
        let samples = samples_every_5_ms(0, 200, |t| (65..=85).contains(&t));
        assert_eq!(imu_period_ns(&samples), Some(PERIOD_NS));
        assert_eq!(imu_period_ns(&samples[..1]), None);
    }

    #[test]
    fn groundtruth_interpolates_position_linearly_and_rotation_by_slerp() {
        let path = Path::new("gt.csv");
        let a = SE3::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2),
        );
        let b = SE3::from_parts(
            Translation3::new(3.0, -2.0, 3.5),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
        );
        let states = [state(1_000, a), state(2_000, b)];
        // A quarter of the way: position a + (b - a) / 4, yaw 0.2 + 0.8 / 4.
        let pose = groundtruth_at(&states, 1_250, path).unwrap();
        assert!((pose.translation.vector - Vector3::new(1.5, 1.0, 3.125)).norm() < 1e-12);
        let expected = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4);
        assert!(pose.rotation.angle_to(&expected) < 1e-12);
        assert_eq!(groundtruth_at(&states, 1_000, path).unwrap(), a);
        assert_eq!(groundtruth_at(&states, 2_000, path).unwrap(), b);
    }

    #[test]
    fn groundtruth_slerp_takes_the_short_way_for_a_sign_flipped_quaternion() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.0, 0.3);
        let flipped = UnitQuaternion::new_unchecked(-q.into_inner());
        let states = [
            state(0, SE3::from_parts(Translation3::identity(), q)),
            state(10, SE3::from_parts(Translation3::identity(), flipped)),
        ];
        let pose = groundtruth_at(&states, 5, Path::new("gt.csv")).unwrap();
        assert!(pose.rotation.angle_to(&q) < 1e-12);
    }

    #[test]
    fn frame_outside_the_groundtruth_is_an_error_naming_the_file() {
        let states = [state(1_000, SE3::identity()), state(2_000, SE3::identity())];
        for t in [999, 2_001] {
            let message = groundtruth_at(&states, t, Path::new("mav0/gt/data.csv"))
                .unwrap_err()
                .to_string();
            assert!(
                message.starts_with("mav0/gt/data.csv: the frame at"),
                "{message}"
            );
            assert!(message.contains("[1000, 2000] ns"), "{message}");
        }
    }

    #[test]
    fn fault_flag_covers_start_but_not_end() {
        let faults = [fault(100, 200), fault(150, 300), fault(500, 600)];
        let flags: Vec<bool> = [99, 100, 199, 200, 299, 300, 499, 500, 600]
            .iter()
            .map(|t| fault_active(&faults, *t))
            .collect();
        assert_eq!(
            flags,
            [false, true, true, true, true, false, false, true, false]
        );
        assert!(!fault_active(&[], 100));
    }

    #[test]
    fn missing_faults_file_is_no_faults_but_a_malformed_one_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(FAULTS_FILE);
        assert!(read_faults_if_present(&path).unwrap().is_empty());
        std::fs::write(
            &path,
            "#start [ns],end [ns],kind,intensity,parameters\n100,50,lighting,0.5,\n",
        )
        .unwrap();
        let message = read_faults_if_present(&path).unwrap_err().to_string();
        assert!(message.contains("faults.csv:2"), "{message}");
    }

    #[test]
    fn flight_is_named_after_its_run_folder() {
        assert_eq!(flight_name(Path::new("runs/circle_3")).unwrap(), "circle_3");
        assert_eq!(
            flight_name(Path::new("runs/circle_3/")).unwrap(),
            "circle_3"
        );
        let dir = tempfile::tempdir().unwrap();
        let inside = dir.path().join("hover").join("..").join("square");
        std::fs::create_dir_all(&inside).unwrap();
        assert_eq!(flight_name(&inside).unwrap(), "square");
        assert!(flight_name(Path::new("/")).is_err());
    }

    #[test]
    fn external_poses_replace_the_vio_by_nearest_time_and_unmatched_frames_are_dropped() {
        let flight = crate::records::synthetic::mis_scaled_flight("ext", 4, 0.0, 0.0, 1);
        let shifted = |k: usize, offset_ns: i64| PoseStamped {
            timestamp_ns: flight.frames[k].timestamp_ns + offset_ns,
            world_from_body: SE3::translation(k as f64, 0.0, 0.0),
        };
        // Frame 1 has none within 5 ms; frame 3's is 4 ms late.
        let poses = vec![
            shifted(3, 4_000_000),
            shifted(0, 0),
            shifted(1, 6_000_000),
            shifted(2, -1_000_000),
        ];
        let covariances: Vec<PoseCovariance> = poses
            .iter()
            .map(|p| PoseCovariance {
                timestamp_ns: p.timestamp_ns,
                covariance: Matrix6::identity() * p.world_from_body.translation.x,
            })
            .collect();
        let replaced =
            with_external_estimates(&flight, &poses, Some(&covariances)).expect("matches");
        let kept: Vec<i64> = replaced.frames.iter().map(|f| f.timestamp_ns).collect();
        assert_eq!(
            kept,
            vec![
                flight.frames[0].timestamp_ns,
                flight.frames[2].timestamp_ns,
                flight.frames[3].timestamp_ns
            ]
        );
        assert_eq!(replaced.frames[2].world_from_body_vio.translation.x, 3.0);
        assert_eq!(replaced.frames[2].vio_covariance, Matrix6::identity() * 3.0);
        assert_eq!(
            replaced.frames[1].world_from_body_true,
            flight.frames[2].world_from_body_true
        );
        let without = with_external_estimates(&flight, &poses, None).expect("matches");
        assert_eq!(without.frames[0].vio_covariance, Matrix6::zeros());
        let far = vec![shifted(0, 25_000_000)];
        assert!(matches!(
            with_external_estimates(&flight, &far, None),
            Err(FlightLoadError::NoMatchingPoses {
                poses: 1,
                frames: 4
            })
        ));
    }
}
