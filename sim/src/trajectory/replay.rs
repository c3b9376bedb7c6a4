//! Replay of a recorded flight: a robust smoothing-spline fit of its
//! positions (and yaw), shifted into the flight volume.

use std::f64::consts::TAU;

use muse_core::data::PoseStamped;
use nalgebra::{UnitQuaternion, Vector1, Vector3};
use serde::{Deserialize, Serialize};

use super::bspline::UniformBSpline;
use super::heading::{Domain, YawProfile, nearest_branch};
use super::{
    Derivatives, FlatState, FlightVolume, Heading, Trajectory, TrajectoryError, flat_state,
    require_positive,
};

/// Cut-off frequency of the fit's smoothness penalty, Hz. The penalty is
/// `integral (|a|^2 / w_c^4 + |j|^2 / w_c^6) dt` on acceleration `a` and
/// jerk `j`, `w_c = 2 pi f_c`, so a sinusoid at `f` is damped by
/// `1 / (1 + (f / f_c)^4 + (f / f_c)^6)` (0.4 % at 1 Hz): it barely touches
/// the flight and decides the shape where poses are missing. The
/// acceleration term keeps the bridge over a gap from overshooting when the
/// velocity at its ends is uncertain (jerk alone lets it swing wide).
const SMOOTHING_CUTOFF_HZ: f64 = 4.0;

/// Poses stamped within this of the first pose of their run are one bunch,
/// merged into one sample, ns. KAIST's recordings deliver poses in bursts
/// stamped tens of microseconds apart though centimetres apart in space;
/// EuRoC's are 5 ms apart, so none of them merge.
const BUNCH_WINDOW_NS: i64 = 2_000_000;

/// Floor of the residual scale of the robust fit, m: residuals up to
/// `1.345` times this count fully (motion capture is sub-millimetre
/// accurate, so a pose further off is most likely mis-stamped).
const MIN_RESIDUAL_SCALE_M: f64 = 5e-4;

/// Most Gauss-Newton steps of [`mean_rotation`].
const MEAN_ROTATION_STEPS: usize = 5;

/// Step at which the fitted path is sampled to find its bounding box, s (the
/// simulation's 1 kHz).
const EXTENT_STEP_S: f64 = 1e-3;

/// Fewest poses a fit accepts (one quintic span's worth).
const MIN_POSES: usize = 6;

/// Length of its horizontal part below which the recorded heading axis is
/// too steep to define a yaw (more than 60 degrees from level).
const MIN_HEADING_HORIZONTAL: f64 = 0.5;

/// How a replay chooses its yaw. Serialised snake_case: `heading =
/// "recorded"`, `"forward"` or `{ constant = { yaw_rad = 0.5 } }`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ReplayHeading {
    /// The recording's own heading: the yaw about world z of the body axis
    /// [`ReplayParams::recorded_forward_axis_body`], unwrapped and fitted
    /// with the same smoothing penalty as the position and the position
    /// fit's robust weights.
    #[default]
    Recorded,
    /// A fixed yaw, rad.
    Constant {
        /// Yaw, rad (default 0).
        #[serde(default)]
        yaw_rad: f64,
    },
    /// Along the horizontal velocity of the fitted path, as
    /// [`Heading::Forward`].
    Forward,
}

/// Scenario parameters of a replay. Omitted fields take the defaults:
/// recorded heading of body x, no skipped start, knots 0.15 s apart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayParams {
    /// Yaw source (default: recorded).
    pub heading: ReplayHeading,
    /// The body-frame axis whose heading is the recorded yaw, used with
    /// [`ReplayHeading::Recorded`] (default `[1, 0, 0]`, body x, for a
    /// body frame with x forward and z up). EuRoC's ground truth is in its
    /// IMU frame, which has x up: use `[0, 0, 1]` (the camera's optical
    /// axis, forward).
    pub recorded_forward_axis_body: [f64; 3],
    /// Seconds of the recording to skip (from its first pose); the replay's
    /// time 0 is the first pose kept.
    pub start_s: f64,
    /// Knot spacing of the smoothing spline, s (default 0.15); rounded so a
    /// whole number of spans covers the recording. Motion faster than about
    /// `1 / (2 spacing)` Hz is smoothed away.
    pub smoothing_knot_spacing_s: f64,
}

impl Default for ReplayParams {
    fn default() -> Self {
        Self {
            heading: ReplayHeading::Recorded,
            recorded_forward_axis_body: [1.0, 0.0, 0.0],
            start_s: 0.0,
            smoothing_knot_spacing_s: 0.15,
        }
    }
}

/// A recorded flight replayed: an open uniform quintic B-spline (C4) fitted
/// robustly to the recorded positions, then translated (never scaled, so
/// speeds and accelerations stay those of the real flight) so that the
/// centre of the fitted path's bounding box is the centre of the flight
/// volume on all three axes. Time runs from 0 (the first pose kept) to
/// [`Replay::duration_s`]; before and after, the vehicle holds the first or
/// last fitted position and yaw with zero derivatives.
///
/// The fit takes three steps.
///
/// 1. Poses stamped within 2 ms of the first of their run (a burst
///    delivered at once, as KAIST's recorder does, tens of microseconds
///    apart in time but centimetres apart in space) merge into one sample:
///    mean timestamp, mean position and the Karcher mean of their
///    orientations. Every sample, one pose or a bunch, then weighs the same.
/// 2. The position spline minimises a Huber loss of the samples' distances
///    to it plus a small acceleration and jerk penalty (cut-off 4 Hz), by
///    iteratively reweighted least squares: a sample within about 0.7 mm
///    (1.345 times the larger of the robust residual scale and 0.5 mm)
///    counts as in least squares, one further off pulls with a bounded
///    force. Poses whose timestamps are tens of milliseconds off (KAIST's
///    again) thus no longer bend the path into spikes of acceleration and
///    jerk, while a clean recording (EuRoC's) is fitted all but as by least
///    squares. Where poses are missing, the penalty alone shapes the path:
///    the bridge between the two sides that is smoothest in acceleration
///    and jerk.
/// 3. The recorded yaw, if used, is fitted with the same penalty and the
///    position fit's final weights: a pose stamped at the wrong time is
///    wrong in yaw as well.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    position: UniformBSpline<3>,
    yaw: YawProfile,
    shift_m: Vector3<f64>,
}

impl Replay {
    /// Fits `poses` (timestamps non-decreasing; `world_from_body` in the
    /// recording's world frame, z up) and shifts the fit into `volume`.
    /// Fails if the parameters are bad, fewer than 6 poses remain after
    /// `start_s`, a pose is not finite, the heading axis is too steep, or
    /// the fitted path is larger than the volume on some axis (the error
    /// gives both sizes).
    pub fn fit(
        poses: &[PoseStamped],
        params: &ReplayParams,
        volume: &FlightVolume,
    ) -> Result<Self, TrajectoryError> {
        volume.validate()?;
        let spacing = require_positive(
            "replay.smoothing_knot_spacing_s",
            params.smoothing_knot_spacing_s,
        )?;
        if !(params.start_s.is_finite() && params.start_s >= 0.0) {
            return Err(TrajectoryError::InvalidParameter {
                field: "replay.start_s",
                value: params.start_s.to_string(),
                expected: "a finite number >= 0, s",
            });
        }
        let axis = Vector3::from(params.recorded_forward_axis_body);
        let axis_norm = axis.norm();
        if !(axis_norm.is_finite() && axis_norm > 0.0) {
            return Err(TrajectoryError::InvalidParameter {
                field: "replay.recorded_forward_axis_body",
                value: format!("{:?}", params.recorded_forward_axis_body),
                expected: "a finite, non-zero body-frame vector",
            });
        }
        check_recording(poses)?;

        let first_ns = poses.first().map_or(0, |pose| pose.timestamp_ns);
        let skip = poses.partition_point(|pose| {
            pose.timestamp_ns.saturating_sub(first_ns) as f64 * 1e-9 < params.start_s
        });
        let kept = &poses[skip..];
        if kept.len() < MIN_POSES {
            return Err(TrajectoryError::TooFewSamples {
                got: kept.len(),
                needed: MIN_POSES,
            });
        }
        let start_ns = kept[0].timestamp_ns;
        let duration_s = kept[kept.len() - 1].timestamp_ns.saturating_sub(start_ns) as f64 * 1e-9;
        if duration_s <= 0.0 {
            return Err(TrajectoryError::SingularFit);
        }
        let samples = merge_bunches(kept, skip);
        let times: Vec<f64> = samples
            .iter()
            .map(|sample| sample.timestamp_ns.saturating_sub(start_ns) as f64 * 1e-9)
            .collect();
        let positions: Vec<Vector3<f64>> = samples.iter().map(|sample| sample.position).collect();
        // Every sample, bunch or single pose, stands for the same time.
        let equal_weights = vec![duration_s / samples.len() as f64; samples.len()];
        let cutoff_rad_s = TAU * SMOOTHING_CUTOFF_HZ;
        let penalties = [(2, cutoff_rad_s.powi(-4)), (3, cutoff_rad_s.powi(-6))];
        let (mut position, weights) = UniformBSpline::fit_huber(
            &times,
            &positions,
            &equal_weights,
            duration_s,
            spacing,
            &penalties,
            MIN_RESIDUAL_SCALE_M,
        )
        .map_err(|_| TrajectoryError::SingularFit)?;

        let (low, high) = bounding_box(&position);
        let extent = high - low;
        if (0..3).any(|i| extent[i] > volume.size()[i]) {
            return Err(TrajectoryError::RecordingDoesNotFit {
                extent_m: extent.into(),
                volume_size_m: volume.size().into(),
            });
        }
        let shift_m = volume.center() - 0.5 * (low + high);
        position.translate(&shift_m);

        let yaw = match params.heading {
            ReplayHeading::Recorded => {
                let yaws = recorded_yaw(
                    &samples,
                    &(axis / axis_norm),
                    params.recorded_forward_axis_body,
                )?;
                // The position fit's weights: a pose whose timestamp is off
                // is off in yaw as well.
                let spline =
                    UniformBSpline::fit(&times, &yaws, &weights, duration_s, spacing, &penalties)
                        .map_err(|_| TrajectoryError::SingularFit)?;
                YawProfile::Fitted(spline)
            }
            ReplayHeading::Constant { yaw_rad } => YawProfile::new(
                Heading::Constant { yaw_rad },
                Domain::Open(duration_s),
                |t| position.evaluate(t),
                "replay.heading",
            )?,
            ReplayHeading::Forward => YawProfile::new(
                Heading::Forward,
                Domain::Open(position.duration_s()),
                |t| clamped(&position, t),
                "replay.heading",
            )?,
        };
        Ok(Self {
            position,
            yaw,
            shift_m,
        })
    }

    /// Length of the replay (first to last pose kept), s.
    pub fn duration_s(&self) -> f64 {
        self.position.duration_s()
    }

    /// Translation added to the recorded positions to place them in the
    /// flight volume: `world = recorded + shift_m`, m.
    pub fn shift_m(&self) -> Vector3<f64> {
        self.shift_m
    }
}

impl Trajectory for Replay {
    fn sample(&self, t_s: f64) -> FlatState {
        let d = clamped(&self.position, t_s);
        flat_state(&d, self.yaw.evaluate(t_s, &d))
    }
}

/// The spline's derivatives at `t_s` inside its domain; outside, its end
/// position with zero derivatives.
fn clamped(spline: &UniformBSpline<3>, t_s: f64) -> Derivatives<3> {
    let mut d = spline.evaluate(t_s);
    if !(0.0..=spline.duration_s()).contains(&t_s) {
        for derivative in &mut d[1..] {
            *derivative = Vector3::zeros();
        }
    }
    d
}

/// Checks timestamps never decrease and every pose is finite.
fn check_recording(poses: &[PoseStamped]) -> Result<(), TrajectoryError> {
    for (index, pose) in poses.iter().enumerate() {
        let translation = pose.world_from_body.translation.vector;
        let rotation = pose.world_from_body.rotation.coords;
        if !translation
            .iter()
            .chain(rotation.iter())
            .all(|v| v.is_finite())
        {
            return Err(TrajectoryError::NonFinitePose { index });
        }
        if index > 0 && pose.timestamp_ns < poses[index - 1].timestamp_ns {
            return Err(TrajectoryError::TimestampsDecrease {
                index,
                timestamp_ns: pose.timestamp_ns,
            });
        }
    }
    Ok(())
}

/// Lowest and highest corner of the box the spline sweeps, sampled every
/// [`EXTENT_STEP_S`] (between samples it can bulge out by about
/// `|a| step^2 / 8`, a micrometre).
fn bounding_box(spline: &UniformBSpline<3>) -> (Vector3<f64>, Vector3<f64>) {
    let duration = spline.duration_s();
    let steps = (duration / EXTENT_STEP_S).ceil() as usize;
    (0..=steps).fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(low, high), k| {
            let p = spline.evaluate(duration * k as f64 / steps as f64)[0];
            (low.inf(&p), high.sup(&p))
        },
    )
}

/// Unwrapped yaw of the body axis `axis_body` (unit) for each sample: the
/// heading about world z of `world_from_body * axis_body`. `axis_given`
/// only serves the error.
fn recorded_yaw(
    samples: &[Sample],
    axis_body: &Vector3<f64>,
    axis_given: [f64; 3],
) -> Result<Vec<Vector1<f64>>, TrajectoryError> {
    let mut previous = 0.0;
    samples
        .iter()
        .enumerate()
        .map(|(k, sample)| {
            let forward = sample.world_from_body * axis_body;
            let horizontal = forward.x.hypot(forward.y);
            if horizontal < MIN_HEADING_HORIZONTAL {
                return Err(TrajectoryError::RecordedHeadingUndefined {
                    axis: axis_given,
                    index: sample.index,
                    horizontal,
                });
            }
            let yaw = forward.y.atan2(forward.x);
            previous = if k == 0 {
                yaw
            } else {
                nearest_branch(yaw, previous)
            };
            Ok(Vector1::new(previous))
        })
        .collect()
}

/// One sample of the fit: a bunch of poses stamped within
/// [`BUNCH_WINDOW_NS`] of its first, merged.
#[derive(Debug, Clone, PartialEq)]
struct Sample {
    /// Mean timestamp of the bunch, ns.
    timestamp_ns: i64,
    /// Mean position of the bunch, recording's world frame, m.
    position: Vector3<f64>,
    /// Mean orientation of the bunch, body to world.
    world_from_body: UnitQuaternion<f64>,
    /// Index of the bunch's first pose in the whole recording (for errors).
    index: usize,
}

/// Merges each run of poses stamped within [`BUNCH_WINDOW_NS`] of the run's
/// first pose into one [`Sample`]: mean timestamp, mean position and the
/// Karcher mean of the orientations ([`mean_rotation`]). `poses` start at
/// index `first_index` of the recording.
fn merge_bunches(poses: &[PoseStamped], first_index: usize) -> Vec<Sample> {
    let mut samples = Vec::with_capacity(poses.len());
    let mut rotations = Vec::new();
    let mut start = 0;
    while start < poses.len() {
        let opened_ns = poses[start].timestamp_ns;
        let end = start
            + poses[start..]
                .iter()
                .take_while(|pose| pose.timestamp_ns - opened_ns < BUNCH_WINDOW_NS)
                .count();
        let bunch = &poses[start..end];
        let count = bunch.len() as i64;
        let offset_ns: i64 = bunch.iter().map(|pose| pose.timestamp_ns - opened_ns).sum();
        rotations.clear();
        rotations.extend(bunch.iter().map(|pose| pose.world_from_body.rotation));
        samples.push(Sample {
            timestamp_ns: opened_ns + offset_ns / count,
            position: bunch
                .iter()
                .map(|pose| pose.world_from_body.translation.vector)
                .sum::<Vector3<f64>>()
                / count as f64,
            world_from_body: mean_rotation(&rotations),
            index: first_index + start,
        });
        start = end;
    }
    samples
}

/// The Karcher (geodesic L2) mean of nearby rotations: the rotation `R`
/// with `sum_i log(R^-1 R_i) = 0`, by Gauss-Newton from the first rotation
/// (Moakher, "Means and averaging in the group of rotations", SIAM J.
/// Matrix Anal. Appl. 24, 2002). For a bunch spread over a few degrees one
/// step is exact to a fraction of a microradian; it stops once a step turns
/// by less than a nanoradian, or after [`MEAN_ROTATION_STEPS`] steps.
fn mean_rotation(rotations: &[UnitQuaternion<f64>]) -> UnitQuaternion<f64> {
    let mut mean = rotations[0];
    for _ in 0..MEAN_ROTATION_STEPS {
        let step = rotations
            .iter()
            .map(|rotation| (mean.inverse() * rotation).scaled_axis())
            .sum::<Vector3<f64>>()
            / rotations.len() as f64;
        mean *= UnitQuaternion::from_scaled_axis(step);
        if step.norm() < 1e-9 {
            break;
        }
    }
    mean
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;
    use std::time::Instant;

    use muse_core::formats::tum::read_tum;
    use muse_core::lie::SE3;
    use nalgebra::{Translation3, UnitQuaternion};

    use super::*;
    use crate::trajectory::testing::{
        arena_volume, assert_derivatives_match_finite_differences, assert_heading_follows_velocity,
        assert_toml_rejects_key, assert_toml_round_trip, from_toml, sample_1khz, seeded_times,
        wrap_angle,
    };

    /// A recording of `data/trajectories/`, the flight volume it is
    /// replayed in (m), and the body axis that points forward in it.
    struct Recording {
        file: &'static str,
        volume_size_m: [f64; 3],
        forward_axis_body: [f64; 3],
    }

    /// Size of the flight volume of the default 7 x 5 x 3 m arena, m.
    const ARENA_VOLUME_SIZE_M: [f64; 3] = [5.0, 3.0, 2.3];

    /// EuRoC's body frame is its IMU's, x up and z along the camera; KAIST's
    /// is x forward, z up. The machine hall needs a hall, the Vicon room a
    /// room somewhat larger than the 7 x 5 x 3 m arena, KAIST fits the arena.
    const RECORDINGS: [Recording; 7] = [
        Recording {
            file: "euroc_mav_MH_01_easy.txt",
            volume_size_m: [22.0, 20.0, 4.0],
            forward_axis_body: [0.0, 0.0, 1.0],
        },
        Recording {
            file: "euroc_mav_MH_05_difficult.txt",
            volume_size_m: [22.0, 20.0, 4.0],
            forward_axis_body: [0.0, 0.0, 1.0],
        },
        Recording {
            file: "euroc_mav_V1_01_easy.txt",
            volume_size_m: [8.0, 7.0, 2.4],
            forward_axis_body: [0.0, 0.0, 1.0],
        },
        Recording {
            file: "kaist_vio_circle.txt",
            volume_size_m: ARENA_VOLUME_SIZE_M,
            forward_axis_body: [1.0, 0.0, 0.0],
        },
        Recording {
            file: "kaist_vio_circle_head.txt",
            volume_size_m: ARENA_VOLUME_SIZE_M,
            forward_axis_body: [1.0, 0.0, 0.0],
        },
        Recording {
            file: "kaist_vio_infinite.txt",
            volume_size_m: ARENA_VOLUME_SIZE_M,
            forward_axis_body: [1.0, 0.0, 0.0],
        },
        Recording {
            file: "kaist_vio_square_fast.txt",
            volume_size_m: ARENA_VOLUME_SIZE_M,
            forward_axis_body: [1.0, 0.0, 0.0],
        },
    ];

    fn load(file: &str) -> Vec<PoseStamped> {
        let path = format!(
            concat!(env!("CARGO_MANIFEST_DIR"), "/../data/trajectories/{}"),
            file
        );
        read_tum(&path).unwrap_or_else(|error| panic!("{error}"))
    }

    /// A volume of the given size, centred over the origin, 0.5 m above
    /// the floor.
    fn volume(size_m: [f64; 3]) -> FlightVolume {
        FlightVolume {
            min: Vector3::new(-size_m[0] / 2.0, -size_m[1] / 2.0, 0.5),
            max: Vector3::new(size_m[0] / 2.0, size_m[1] / 2.0, 0.5 + size_m[2]),
        }
    }

    fn params_for(recording: &Recording, heading: ReplayHeading) -> ReplayParams {
        ReplayParams {
            heading,
            recorded_forward_axis_body: recording.forward_axis_body,
            ..ReplayParams::default()
        }
    }

    fn seconds_since_first(poses: &[PoseStamped], pose: &PoseStamped) -> f64 {
        (pose.timestamp_ns - poses[0].timestamp_ns) as f64 * 1e-9
    }

    fn extent(points: impl Iterator<Item = Vector3<f64>>) -> Vector3<f64> {
        let (low, high) = points.fold(
            (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            ),
            |(low, high), p| (low.inf(&p), high.sup(&p)),
        );
        high - low
    }

    #[test]
    fn replay_of_each_real_recording_fits_its_poses_and_keeps_their_extent() {
        assert_eq!(RECORDINGS.len(), 7);
        for recording in &RECORDINGS {
            let poses = load(recording.file);
            assert!(
                poses.len() > 1000,
                "{}: {} poses",
                recording.file,
                poses.len()
            );
            let flight_volume = volume(recording.volume_size_m);
            let started = Instant::now();
            let replay = Replay::fit(
                &poses,
                &params_for(recording, ReplayHeading::Recorded),
                &flight_volume,
            )
            .unwrap_or_else(|error| panic!("{}: {error}", recording.file));
            let fit_ms = started.elapsed().as_secs_f64() * 1e3;

            let mut squared_error = 0.0;
            let mut yaw_errors = Vec::with_capacity(poses.len());
            for pose in &poses {
                let state = replay.sample(seconds_since_first(&poses, pose));
                let recorded = pose.world_from_body.translation.vector + replay.shift_m();
                let error = (state.position - recorded).norm();
                squared_error += error * error;
                let forward =
                    pose.world_from_body.rotation * Vector3::from(recording.forward_axis_body);
                yaw_errors.push(wrap_angle(state.yaw - forward.y.atan2(forward.x)).abs());
            }
            let rmse_m = (squared_error / poses.len() as f64).sqrt();
            let yaw_rms =
                (yaw_errors.iter().map(|e| e * e).sum::<f64>() / poses.len() as f64).sqrt();
            yaw_errors.sort_by(f64::total_cmp);
            let yaw_p99 = yaw_errors[poses.len() * 99 / 100];
            let worst_yaw_error = yaw_errors[poses.len() - 1];

            let samples = sample_1khz(&replay, replay.duration_s());
            let recorded_extent =
                extent(poses.iter().map(|p| p.world_from_body.translation.vector));
            let fitted_extent = extent(samples.iter().map(|s| s.position));
            let top = |f: fn(&FlatState) -> f64| samples.iter().map(f).fold(0.0, f64::max);
            let (speed, acceleration, jerk, snap) = (
                top(|s| s.velocity.norm()),
                top(|s| s.acceleration.norm()),
                top(|s| s.jerk.norm()),
                top(|s| s.snap.norm()),
            );
            eprintln!(
                "{}: {} poses, {:.1} s, fit {fit_ms:.0} ms; RMSE {:.2} mm; yaw RMS {:.2} deg, 99th percentile \
                 {:.2} deg, max {:.2} deg; extent {:.3} x {:.3} x {:.3} m (recorded \
                 {:.3} x {:.3} x {:.3}); max |v| {speed:.2} m/s, |a| {acceleration:.2} m/s^2, |j| {jerk:.1} m/s^3, \
                 |s| {snap:.0} m/s^4, |yaw rate| {:.2} rad/s",
                recording.file,
                poses.len(),
                replay.duration_s(),
                rmse_m * 1e3,
                yaw_rms.to_degrees(),
                yaw_p99.to_degrees(),
                worst_yaw_error.to_degrees(),
                fitted_extent.x,
                fitted_extent.y,
                fitted_extent.z,
                recorded_extent.x,
                recorded_extent.y,
                recorded_extent.z,
                top(|s| s.yaw_rate.abs()),
            );
            // Motion-capture data: EuRoC's Leica/Vicon is millimetre
            // accurate and cleanly stamped. KAIST's poses come in bursts
            // with timestamps tens of milliseconds off and gaps of up to
            // 1.2 s; the robust fit follows the consistently stamped poses,
            // so its RMSE over all poses, and its largest yaw errors (up to
            // 10 degrees, at bursts whose yaw turns by 6 degrees within half
            // a millisecond), measure the stamps more than the fit. Its
            // dynamics are a gentle flight's, and the bridges over gaps stay
            // within 2 cm of the recorded extent.
            let euroc = recording.file.starts_with("euroc");
            let (rmse_bound, extent_bound) = if euroc { (0.005, 0.01) } else { (0.02, 0.02) };
            assert!(rmse_m < rmse_bound, "{}: RMSE {rmse_m} m", recording.file);
            if !euroc {
                assert!(
                    acceleration < 6.0 && jerk < 40.0,
                    "{}: |a| {acceleration} m/s^2, |j| {jerk} m/s^3",
                    recording.file
                );
            }
            assert!(
                yaw_rms < 1f64.to_radians(),
                "{}: yaw RMS {} deg",
                recording.file,
                yaw_rms.to_degrees()
            );
            let yaw_bound = if euroc { 2f64 } else { 3f64 }.to_radians();
            let yaw_checked = if euroc { worst_yaw_error } else { yaw_p99 };
            assert!(
                yaw_checked < yaw_bound,
                "{}: yaw off by {} deg",
                recording.file,
                yaw_checked.to_degrees()
            );
            for axis in 0..3 {
                assert!(
                    (fitted_extent[axis] - recorded_extent[axis]).abs() < extent_bound,
                    "{}: extent {} vs recorded {} on axis {axis}",
                    recording.file,
                    fitted_extent[axis],
                    recorded_extent[axis]
                );
            }
            assert!(
                samples.iter().all(|s| flight_volume.contains(&s.position)),
                "{} leaves the volume",
                recording.file
            );
        }
    }

    #[test]
    fn machine_hall_flight_does_not_fit_the_arena_and_says_how_big_it_is() {
        let poses = load("euroc_mav_MH_05_difficult.txt");
        let arena = FlightVolume {
            min: Vector3::new(-3.5, -2.5, 0.0),
            max: Vector3::new(3.5, 2.5, 3.0),
        };
        let params = params_for(&RECORDINGS[1], ReplayHeading::Recorded);
        match Replay::fit(&poses, &params, &arena) {
            Err(
                error @ TrajectoryError::RecordingDoesNotFit {
                    extent_m,
                    volume_size_m,
                },
            ) => {
                assert!(
                    (extent_m[0] - 19.1).abs() < 0.2 && (extent_m[1] - 17.4).abs() < 0.2,
                    "{extent_m:?}"
                );
                assert!((extent_m[2] - 3.4).abs() < 0.2, "{extent_m:?}");
                assert_eq!(volume_size_m, [7.0, 5.0, 3.0]);
                let message = error.to_string();
                assert!(
                    message.contains("needs an arena whose flight volume is at least 19."),
                    "{message}"
                );
            }
            other => panic!("expected the recording not to fit, got {other:?}"),
        }
    }

    #[test]
    fn machine_hall_replay_has_plausible_drone_dynamics() {
        let poses = load("euroc_mav_MH_05_difficult.txt");
        let replay = Replay::fit(
            &poses,
            &params_for(&RECORDINGS[1], ReplayHeading::Recorded),
            &volume([22.0, 20.0, 4.0]),
        )
        .expect("the hall fits");
        let samples = sample_1khz(&replay, replay.duration_s());
        let top = |f: fn(&FlatState) -> f64| samples.iter().map(f).fold(0.0, f64::max);
        let (speed, acceleration, jerk) = (
            top(|s| s.velocity.norm()),
            top(|s| s.acceleration.norm()),
            top(|s| s.jerk.norm()),
        );
        assert!(
            speed < 5.0 && acceleration < 10.0 && jerk < 150.0,
            "|v| {speed}, |a| {acceleration}, |j| {jerk}"
        );
    }

    #[test]
    fn replay_derivatives_match_finite_differences_for_every_heading() {
        let headings = [
            ReplayHeading::Recorded,
            ReplayHeading::Forward,
            ReplayHeading::Constant { yaw_rad: 1.0 },
        ];
        for index in [1, 6] {
            let recording = &RECORDINGS[index];
            let poses = load(recording.file);
            for heading in headings {
                let replay = Replay::fit(
                    &poses,
                    &params_for(recording, heading),
                    &volume(recording.volume_size_m),
                )
                .expect("fits its volume");
                let times = seeded_times(6, 0.0, replay.duration_s(), 2000);
                assert_derivatives_match_finite_differences(&replay, &times, recording.file, 1e-4);
            }
        }
    }

    #[test]
    fn replay_forward_heading_follows_the_velocity() {
        for index in [1, 2, 6] {
            let recording = &RECORDINGS[index];
            let poses = load(recording.file);
            let replay = Replay::fit(
                &poses,
                &params_for(recording, ReplayHeading::Forward),
                &volume(recording.volume_size_m),
            )
            .expect("fits its volume");
            assert_heading_follows_velocity(&replay, replay.duration_s(), recording.file, 1000);
        }
    }

    #[test]
    fn replay_starts_after_start_s_and_holds_still_outside_its_time() {
        let recording = &RECORDINGS[2];
        let poses = load(recording.file);
        let params = ReplayParams {
            start_s: 10.0,
            ..params_for(recording, ReplayHeading::Recorded)
        };
        let replay = Replay::fit(&poses, &params, &volume(recording.volume_size_m))
            .expect("fits its volume");
        let total = seconds_since_first(&poses, &poses[poses.len() - 1]);
        assert!(
            (replay.duration_s() - (total - 10.0)).abs() < 0.06,
            "{} of {total}",
            replay.duration_s()
        );
        // Time 0 is the first pose at or after 10 s.
        let first_kept = poses
            .iter()
            .find(|p| seconds_since_first(&poses, p) >= 10.0)
            .expect("a pose after 10 s");
        let start = replay.sample(0.0);
        assert!(
            (start.position - (first_kept.world_from_body.translation.vector + replay.shift_m()))
                .norm()
                < 0.01
        );
        let end = replay.sample(replay.duration_s());
        for t in [replay.duration_s() + 1e-6, replay.duration_s() + 100.0] {
            let held = replay.sample(t);
            assert_eq!(held.position, end.position);
            assert_eq!(held.yaw, end.yaw);
            assert_eq!(
                [held.velocity, held.acceleration, held.jerk, held.snap],
                [Vector3::zeros(); 4]
            );
            assert_eq!([held.yaw_rate, held.yaw_acceleration], [0.0, 0.0]);
        }
        let before = replay.sample(-1.0);
        assert_eq!(before.position, start.position);
        assert_eq!(before.velocity, Vector3::zeros());
    }

    #[test]
    fn euroc_body_x_points_up_so_its_heading_is_refused() {
        let poses = load("euroc_mav_V1_01_easy.txt");
        match Replay::fit(&poses, &ReplayParams::default(), &volume([8.0, 7.0, 2.4])) {
            Err(error @ TrajectoryError::RecordedHeadingUndefined { .. }) => {
                assert!(
                    error
                        .to_string()
                        .contains("replay.recorded_forward_axis_body"),
                    "{error}"
                );
            }
            other => panic!("expected an undefined heading, got {other:?}"),
        }
    }

    /// A straight flight along +x at 1 m/s, 100 Hz, yaw `PI / 2`.
    fn straight_flight(count: usize) -> Vec<PoseStamped> {
        (0..count)
            .map(|i| PoseStamped {
                timestamp_ns: 1_000_000_000 + i as i64 * 10_000_000,
                world_from_body: SE3::from_parts(
                    Translation3::new(i as f64 * 0.01, 0.0, 1.0),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, PI / 2.0),
                ),
            })
            .collect()
    }

    #[test]
    fn replay_of_a_straight_flight_is_straight_and_centred() {
        let flight_volume = arena_volume();
        let replay = Replay::fit(
            &straight_flight(200),
            &ReplayParams::default(),
            &flight_volume,
        )
        .expect("fits");
        let times = seeded_times(8, 0.0, replay.duration_s(), 200);
        assert_derivatives_match_finite_differences(&replay, &times, "straight", 1e-6);
        for &t in &times {
            let state = replay.sample(t);
            assert!(
                (state.velocity - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-6,
                "t {t}: {}",
                state.velocity
            );
            assert!((state.yaw - PI / 2.0).abs() < 1e-9);
        }
        let middle = replay.sample(replay.duration_s() / 2.0).position;
        assert!((middle - flight_volume.center()).norm() < 1e-6, "{middle}");
    }

    #[test]
    fn bad_recordings_and_parameters_are_refused_and_named() {
        let flight_volume = arena_volume();
        let flight = straight_flight(50);
        let fit = |poses: &[PoseStamped], params: &ReplayParams| {
            Replay::fit(poses, params, &flight_volume)
        };
        let bad_spacing = ReplayParams {
            smoothing_knot_spacing_s: 0.0,
            ..ReplayParams::default()
        };
        assert!(matches!(
            fit(&flight, &bad_spacing),
            Err(TrajectoryError::InvalidParameter {
                field: "replay.smoothing_knot_spacing_s",
                ..
            })
        ));
        let bad_start = ReplayParams {
            start_s: -1.0,
            ..ReplayParams::default()
        };
        assert!(matches!(
            fit(&flight, &bad_start),
            Err(TrajectoryError::InvalidParameter {
                field: "replay.start_s",
                ..
            })
        ));
        let late_start = ReplayParams {
            start_s: 0.46,
            ..ReplayParams::default()
        };
        assert_eq!(
            fit(&flight, &late_start).err(),
            Some(TrajectoryError::TooFewSamples { got: 4, needed: 6 })
        );
        assert_eq!(
            fit(&[], &ReplayParams::default()).err(),
            Some(TrajectoryError::TooFewSamples { got: 0, needed: 6 })
        );
        let mut shuffled = flight.clone();
        shuffled.swap(10, 11);
        assert_eq!(
            fit(&shuffled, &ReplayParams::default()).err(),
            Some(TrajectoryError::TimestampsDecrease {
                index: 11,
                timestamp_ns: flight[10].timestamp_ns
            })
        );
        let mut broken = flight.clone();
        broken[7].world_from_body.translation.x = f64::NAN;
        assert_eq!(
            fit(&broken, &ReplayParams::default()).err(),
            Some(TrajectoryError::NonFinitePose { index: 7 })
        );
    }

    #[test]
    fn replay_options_read_from_scenario_toml() {
        // The keys of a scenario's [trajectory.options] table.
        let text = "heading = \"recorded\"\nrecorded_forward_axis_body = [0.0, 0.0, 1.0]\n";
        let read: ReplayParams = from_toml(text).expect("the scenario's keys");
        assert_eq!(
            read,
            ReplayParams {
                recorded_forward_axis_body: [0.0, 0.0, 1.0],
                ..ReplayParams::default()
            }
        );
        assert_eq!(from_toml::<ReplayParams>(""), Ok(ReplayParams::default()));
        let headings = [
            ("\"forward\"", ReplayHeading::Forward),
            (
                "{ constant = { yaw_rad = 0.5 } }",
                ReplayHeading::Constant { yaw_rad: 0.5 },
            ),
            ("\"recorded\"", ReplayHeading::Recorded),
        ];
        for (written, heading) in headings {
            let params: ReplayParams =
                from_toml(&format!("heading = {written}\nstart_s = 2.5\n")).expect(written);
            assert_eq!(params.heading, heading, "{written}");
            assert_eq!(params.start_s, 2.5);
            assert_toml_round_trip(&params);
        }
        assert_toml_rejects_key::<ReplayParams>("knot_spacing_s = 0.1\n", "knot_spacing_s");
        assert_toml_rejects_key::<ReplayParams>("heading = \"backward\"\n", "backward");
    }

    /// A pose at `t_s` seconds (from 1000 s) on a 1 m circle flown at 1 m/s,
    /// 1.5 m up, heading along the velocity.
    fn on_circle(t_s: f64, stamp_s: f64) -> PoseStamped {
        PoseStamped {
            timestamp_ns: ((1000.0 + stamp_s) * 1e9).round() as i64,
            world_from_body: SE3::from_parts(
                Translation3::new(t_s.cos(), t_s.sin(), 1.5),
                UnitQuaternion::from_euler_angles(0.0, 0.0, t_s + PI / 2.0),
            ),
        }
    }

    #[test]
    fn bunched_poses_merge_into_one_sample_and_spaced_ones_do_not() {
        let bunch = [
            on_circle(0.1, 0.0),
            on_circle(0.2, 0.0001),
            on_circle(0.3, 0.0005),
            // 5 ms later: EuRoC's spacing, its own sample.
            on_circle(0.4, 0.0055),
        ];
        let samples = merge_bunches(&bunch, 7);
        assert_eq!(samples.len(), 2);
        let merged = &samples[0];
        assert_eq!(merged.timestamp_ns, 1_000_000_200_000);
        let mean_position = (0..3)
            .map(|k| bunch[k].world_from_body.translation.vector)
            .sum::<Vector3<f64>>()
            / 3.0;
        assert!((merged.position - mean_position).norm() < 1e-12);
        // Yaws 0.1, 0.2, 0.3 (plus pi / 2) about one axis average to 0.2.
        let expected = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2 + PI / 2.0);
        assert!(merged.world_from_body.angle_to(&expected) < 1e-12);
        assert_eq!((merged.index, samples[1].index), (7, 10));
        assert_eq!(
            samples[1].position,
            bunch[3].world_from_body.translation.vector
        );
    }

    #[test]
    fn karcher_mean_of_spread_rotations_balances_their_logs() {
        let mean_of = [
            UnitQuaternion::from_euler_angles(0.1, -0.05, 1.0),
            UnitQuaternion::from_euler_angles(-0.04, 0.08, 1.1),
            UnitQuaternion::from_euler_angles(0.02, 0.01, 0.95),
        ];
        let mean = mean_rotation(&mean_of);
        let balance: Vector3<f64> = mean_of
            .iter()
            .map(|rotation| (mean.inverse() * rotation).scaled_axis())
            .sum();
        assert!(balance.norm() < 1e-9, "{balance}");
    }

    #[test]
    fn replay_of_bursty_stamps_keeps_the_flight_gentle() {
        // A 60 s circle (1 m/s, 1 m/s^2) recorded at 50 Hz as KAIST's
        // recorder does: now and then the poses of 80 ms arrive in one
        // burst stamped within half a millisecond of its last, and a second
        // goes missing.
        let mut poses = Vec::new();
        let mut k = 0;
        while k < 3000 {
            let t = 0.02 * k as f64;
            if k % 47 == 20 {
                let release = 0.02 * (k + 3) as f64;
                for j in 0..4 {
                    poses.push(on_circle(0.02 * (k + j) as f64, release + 1e-4 * j as f64));
                }
                k += 4;
            } else if k == 1500 {
                k += 50;
            } else {
                poses.push(on_circle(t, t));
                k += 1;
            }
        }
        let replay =
            Replay::fit(&poses, &ReplayParams::default(), &arena_volume()).expect("fits the arena");
        let samples = sample_1khz(&replay, replay.duration_s());
        let worst_acceleration = samples
            .iter()
            .skip(1000)
            .take(samples.len() - 2000)
            .map(|s| s.acceleration.norm())
            .fold(0.0, f64::max);
        assert!(
            (worst_acceleration - 1.0).abs() < 0.15,
            "|a| up to {worst_acceleration} m/s^2 on a 1 m/s^2 circle"
        );
        // Off the bursts, the fit is the circle.
        let worst_error = (100..2900)
            .map(|k| {
                let t = 0.02 * k as f64;
                (replay.sample(t).position
                    - replay.shift_m()
                    - on_circle(t, t).world_from_body.translation.vector)
                    .norm()
            })
            .fold(0.0, f64::max);
        assert!(worst_error < 0.005, "{worst_error} m off the circle");
    }
}
