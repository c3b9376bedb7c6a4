//! Strapdown inertial navigation: integrating IMU samples into the pose and
//! velocity of the IMU frame.
//!
//! Between two samples the angular rate and the world-frame acceleration are
//! taken to vary linearly. The rotation increment is the trapezoidal rule
//! plus the coning term `dt^2 / 12 * w_a x w_b` (the second-order solution
//! of the rotation-vector equation for a linear rate, Savage 1998), velocity
//! takes the trapezoidal rule and position the exact double integral of a
//! linear acceleration, so the scheme is second order in the sample period.

use nalgebra::Vector3;

use crate::data::ImuSample;
use crate::lie::{SE3, so3};

/// Magnitude of gravity, m/s^2, acting along world -z (the world is z up).
pub const GRAVITY_M_S2: f64 = 9.81;

/// The gravity vector in the z-up world frame, m/s^2.
pub fn gravity_world() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -GRAVITY_M_S2)
}

/// Pose and velocity of the IMU frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavState {
    /// `world_from_imu`.
    pub world_from_imu: SE3,
    /// Velocity of the IMU origin in the world frame, m/s.
    pub velocity_world: Vector3<f64>,
}

/// Advances `state`, valid at `from.timestamp_ns`, to `to.timestamp_ns`
/// with the bias-corrected samples at both ends (gyro rad/s and specific
/// force m/s^2, IMU frame).
pub fn propagate(state: &NavState, from: &ImuSample, to: &ImuSample) -> NavState {
    let dt = (to.timestamp_ns - from.timestamp_ns) as f64 * 1e-9;
    let rotation_from = state.world_from_imu.rotation;
    let coning = from.gyro.cross(&to.gyro) * (dt * dt / 12.0);
    let rotation_to = rotation_from * so3::exp(&(0.5 * (from.gyro + to.gyro) * dt + coning));
    let accel_from = rotation_from * from.accel + gravity_world();
    let accel_to = rotation_to * to.accel + gravity_world();
    let position_from = state.world_from_imu.translation.vector;
    let position_to =
        position_from + state.velocity_world * dt + (2.0 * accel_from + accel_to) * (dt * dt / 6.0);
    NavState {
        world_from_imu: SE3::from_parts(position_to.into(), rotation_to),
        velocity_world: state.velocity_world + 0.5 * (accel_from + accel_to) * dt,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lie::SO3;

    fn sample(timestamp_ns: i64, gyro: Vector3<f64>, accel: Vector3<f64>) -> ImuSample {
        ImuSample {
            timestamp_ns,
            gyro,
            accel,
        }
    }

    #[test]
    fn an_imu_at_rest_stays_put() {
        let level = NavState {
            world_from_imu: SE3::translation(1.0, 2.0, 3.0),
            velocity_world: Vector3::zeros(),
        };
        let at_rest = |t| sample(t, Vector3::zeros(), Vector3::new(0.0, 0.0, GRAVITY_M_S2));
        let mut state = level;
        for k in 0..2000 {
            state = propagate(
                &state,
                &at_rest(k * 5_000_000),
                &at_rest((k + 1) * 5_000_000),
            );
        }
        assert!(
            (state.world_from_imu.translation.vector - level.world_from_imu.translation.vector)
                .norm()
                < 1e-12
        );
        assert!(state.velocity_world.norm() < 1e-12);
    }

    #[test]
    fn constant_acceleration_is_integrated_exactly() {
        let start = NavState {
            world_from_imu: SE3::identity(),
            velocity_world: Vector3::new(1.0, 0.0, 0.0),
        };
        let f = Vector3::new(0.5, 0.0, GRAVITY_M_S2);
        let mut state = start;
        for k in 0..200 {
            state = propagate(
                &state,
                &sample(k * 5_000_000, Vector3::zeros(), f),
                &sample((k + 1) * 5_000_000, Vector3::zeros(), f),
            );
        }
        let t = 1.0;
        let expected = Vector3::new(t + 0.25 * t * t, 0.0, 0.0);
        assert!((state.world_from_imu.translation.vector - expected).norm() < 1e-12);
    }

    #[test]
    fn a_linearly_changing_rate_is_integrated_with_the_coning_term() {
        // Over one sample period the rate goes linearly from w_a to w_b, about
        // different axes; the exact rotation comes from fine integration.
        let (w_a, w_b) = (Vector3::new(2.0, 0.0, 0.5), Vector3::new(0.0, 3.0, -0.5));
        let dt = 0.005;
        let fine = 100_000;
        let mut exact = SO3::identity();
        for k in 0..fine {
            let s = (k as f64 + 0.5) / fine as f64;
            exact *= so3::exp(&((w_a + (w_b - w_a) * s) * (dt / fine as f64)));
        }
        let g = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let start = NavState {
            world_from_imu: SE3::identity(),
            velocity_world: Vector3::zeros(),
        };
        let state = propagate(&start, &sample(0, w_a, g), &sample(5_000_000, w_b, g));
        let error = state.world_from_imu.rotation.angle_to(&exact);
        let trapezoid_only = so3::exp(&(0.5 * (w_a + w_b) * dt)).angle_to(&exact);
        assert!(error < 5e-8, "{error}");
        assert!(
            trapezoid_only > 10.0 * error,
            "the coning term should matter: {trapezoid_only} vs {error}"
        );
    }

    #[test]
    fn a_constant_rate_turns_by_rate_times_time() {
        let mut state = NavState {
            world_from_imu: SE3::identity(),
            velocity_world: Vector3::zeros(),
        };
        let w = Vector3::new(0.0, 0.0, 0.5);
        let g = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        for k in 0..400 {
            state = propagate(
                &state,
                &sample(k * 5_000_000, w, g),
                &sample((k + 1) * 5_000_000, w, g),
            );
        }
        let expected = SO3::from_axis_angle(&Vector3::z_axis(), 1.0);
        assert!(state.world_from_imu.rotation.angle_to(&expected) < 1e-12);
    }
}
