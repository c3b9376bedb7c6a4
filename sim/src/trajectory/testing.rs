//! Checks shared by the trajectory tests.

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{FlatState, FlightVolume, Trajectory};

/// The flight volume of the default 7 x 5 x 3 m arena for the default
/// vehicle, as the scenarios build it: 5.0 x 3.0 x 2.3 m.
pub(crate) fn arena_volume() -> FlightVolume {
    FlightVolume {
        min: Vector3::new(-2.5, -1.5, 0.35),
        max: Vector3::new(2.5, 1.5, 2.65),
    }
}

/// Parses TOML text (the keys of one table) as a `T`.
pub(crate) fn from_toml<T: DeserializeOwned>(text: &str) -> Result<T, String> {
    toml::from_str(text).map_err(|error| error.to_string())
}

/// Asserts that `value` written as TOML reads back equal.
pub(crate) fn assert_toml_round_trip<T>(value: &T)
where
    T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug,
{
    let text = toml::to_string(value).unwrap_or_else(|error| panic!("{value:?}: {error}"));
    assert_eq!(from_toml::<T>(&text).as_ref(), Ok(value), "{text}");
}

/// Asserts that TOML text is refused as a `T` with an error naming `key`.
pub(crate) fn assert_toml_rejects_key<T: DeserializeOwned + std::fmt::Debug>(
    text: &str,
    key: &str,
) {
    match from_toml::<T>(text) {
        Err(message) => assert!(message.contains(key), "{key} not named in: {message}"),
        Ok(value) => panic!("{text} was accepted as {value:?}"),
    }
}

/// `count` times drawn uniformly in `[start, end]` from a seeded ChaCha8.
pub(crate) fn seeded_times(seed: u64, start: f64, end: f64, count: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count).map(|_| rng.random_range(start..end)).collect()
}

/// Wraps an angle to (-pi, pi].
pub(crate) fn wrap_angle(angle: f64) -> f64 {
    let wrapped = angle.rem_euclid(std::f64::consts::TAU);
    if wrapped > std::f64::consts::PI {
        wrapped - std::f64::consts::TAU
    } else {
        wrapped
    }
}

/// Samples at 1 kHz over `[0, duration_s]`.
pub(crate) fn sample_1khz(trajectory: &dyn Trajectory, duration_s: f64) -> Vec<FlatState> {
    (0..=(duration_s * 1000.0).round() as usize)
        .map(|k| trajectory.sample(k as f64 * 1e-3))
        .collect()
}

/// Central step of the finite differences, s.
const FD_STEP_S: f64 = 1e-5;

/// Asserts that each analytic derivative (velocity, acceleration, jerk,
/// snap, yaw rate, yaw acceleration) matches the central difference of the
/// quantity below it, `(f(t + h) - f(t - h)) / 2h` with `h = 1e-5 s`, at
/// every time: `max |numeric - analytic| <= tolerance * (1 + max |analytic|)`
/// per quantity, maxima over the times.
pub(crate) fn assert_derivatives_match_finite_differences(
    trajectory: &dyn Trajectory,
    times: &[f64],
    label: &str,
    tolerance: f64,
) {
    assert!(
        times.len() >= 100,
        "{label}: only {} sample times",
        times.len()
    );
    let names = [
        "velocity",
        "acceleration",
        "jerk",
        "snap",
        "yaw_rate",
        "yaw_acceleration",
    ];
    let mut worst_error = [0.0_f64; 6];
    let mut scale = [0.0_f64; 6];
    for &t in times {
        let before = trajectory.sample(t - FD_STEP_S);
        let at = trajectory.sample(t);
        let after = trajectory.sample(t + FD_STEP_S);
        let vector_pairs = [
            (before.position, after.position, at.velocity),
            (before.velocity, after.velocity, at.acceleration),
            (before.acceleration, after.acceleration, at.jerk),
            (before.jerk, after.jerk, at.snap),
        ];
        for (q, (lo, hi, analytic)) in vector_pairs.iter().enumerate() {
            let numeric: Vector3<f64> = (hi - lo) / (2.0 * FD_STEP_S);
            worst_error[q] = worst_error[q].max((numeric - analytic).norm());
            scale[q] = scale[q].max(analytic.norm());
        }
        let scalar_pairs = [
            (before.yaw, after.yaw, at.yaw_rate),
            (before.yaw_rate, after.yaw_rate, at.yaw_acceleration),
        ];
        for (q, (lo, hi, analytic)) in scalar_pairs.iter().enumerate() {
            let numeric = (hi - lo) / (2.0 * FD_STEP_S);
            worst_error[4 + q] = worst_error[4 + q].max((numeric - analytic).abs());
            scale[4 + q] = scale[4 + q].max(analytic.abs());
        }
    }
    for q in 0..6 {
        assert!(
            worst_error[q] <= tolerance * (1.0 + scale[q]),
            "{label}: {} differs from the finite difference by {:e} (max |analytic| {:e}, tolerance {tolerance:e})",
            names[q],
            worst_error[q],
            scale[q]
        );
    }
}

/// Asserts that, sampled at 1 kHz over `[0, duration_s]`, the yaw is
/// continuous (no step over 0.1 rad in 1 ms, so no 2 pi wraps) and within 5
/// degrees of the horizontal velocity direction whenever the horizontal
/// speed exceeds 0.5 m/s; at least `min_checked` samples must be that fast.
pub(crate) fn assert_heading_follows_velocity(
    trajectory: &dyn Trajectory,
    duration_s: f64,
    label: &str,
    min_checked: usize,
) {
    let samples = sample_1khz(trajectory, duration_s);
    let mut checked = 0;
    for (k, state) in samples.iter().enumerate() {
        if k > 0 {
            let step = (state.yaw - samples[k - 1].yaw).abs();
            assert!(
                step < 0.1,
                "{label}: yaw jumps by {step} rad at t = {} s",
                k as f64 * 1e-3
            );
        }
        let v = state.velocity;
        if v.x.hypot(v.y) > 0.5 {
            let error = wrap_angle(state.yaw - v.y.atan2(v.x)).abs();
            assert!(
                error < 5f64.to_radians(),
                "{label}: heading {} deg off the velocity at t = {} s",
                error.to_degrees(),
                k as f64 * 1e-3
            );
            checked += 1;
        }
    }
    assert!(
        checked >= min_checked,
        "{label}: only {checked} samples faster than 0.5 m/s"
    );
}

/// Mean speed over `[0, period_s]`: the length of the 1 kHz polyline over
/// the time, m/s.
pub(crate) fn mean_speed(trajectory: &dyn Trajectory, period_s: f64) -> f64 {
    let steps = (period_s * 1000.0).round() as usize;
    let length: f64 = (0..steps)
        .map(|k| {
            let a = trajectory
                .sample(period_s * k as f64 / steps as f64)
                .position;
            let b = trajectory
                .sample(period_s * (k + 1) as f64 / steps as f64)
                .position;
            (b - a).norm()
        })
        .sum();
    length / period_s
}
