//! Flights with a known, learnable VIO error, built in memory: for tests of
//! the training loop and for benchmarks, where rendering and running the
//! VIO would only cost time.
//!
//! The truth flies a circle of radius 1 m at 1 m height with a slow yaw;
//! the VIO sees every displacement scaled by `1 + scale_error` (a
//! mis-scaled odometry), so that within a window the error is
//! `rho_i ~ -scale_error x R_s^T (p_i - p_s)` (in the window's frame): a
//! function of the odometry input
//! that MUSE can learn, plus white noise of `noise_m` (m) on the position
//! and of `0.1 noise_m` (rad) on the attitude.

use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::records::flight::{FlightRecord, FrameRecord, IMU_CHANNELS, IMU_SAMPLES_PER_FRAME};

/// A synthetic flight of `frames` frames at 20 Hz (see the module doc).
pub fn mis_scaled_flight(
    name: &str,
    frames: usize,
    scale_error: f64,
    noise_m: f64,
    seed: u64,
) -> FlightRecord {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let frames = (0..frames)
        .map(|i| {
            let t = i as f64 * 0.05;
            let position = Vector3::new(t.cos(), t.sin(), 1.0);
            let rotation = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2 * t);
            let noise = Vector3::from_fn(|_, _| noise_m * rng.random_range(-1.0..1.0));
            let world_from_body_true =
                Isometry3::from_parts(Translation3::from(position), rotation);
            let tilt = UnitQuaternion::from_scaled_axis(Vector3::from_fn(|_, _| {
                0.1 * noise_m * rng.random_range(-1.0..1.0)
            }));
            let world_from_body_vio = Isometry3::from_parts(
                Translation3::from(position * (1.0 + scale_error) + noise),
                tilt * rotation,
            );
            FrameRecord {
                timestamp_ns: i as i64 * 50_000_000,
                world_from_body_vio,
                vio_covariance: Matrix6::identity() * (1e-6 * (1.0 + 0.1 * i as f64)),
                world_from_body_true,
                image_statistics: std::array::from_fn(|_| rng.random_range(0.0..1.0)),
                imu: [[0.0; IMU_CHANNELS]; IMU_SAMPLES_PER_FRAME]
                    .map(|slot| slot.map(|_| rng.random_range(-1.0..1.0))),
                image_features: std::array::from_fn(|_| rng.random_range(0.0..2.0)),
                imu_features: std::array::from_fn(|_| rng.random_range(0.0..2.0)),
                fault_active: false,
            }
        })
        .collect();
    FlightRecord {
        name: name.to_string(),
        frames,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::flight::IMAGE_STATISTICS_DIM;
    use crate::records::window::{StreamInputs, cut_window};

    #[test]
    fn mis_scaled_flight_error_follows_the_displacement() {
        let flight = mis_scaled_flight("a", 120, 0.05, 0.0, 1);
        let window = cut_window(&flight, 10, 100, StreamInputs::PRETRAINED);
        let frame = 60;
        let start = flight.frames[10].world_from_body_true;
        let displacement = start.rotation.inverse()
            * (flight.frames[10 + frame]
                .world_from_body_true
                .translation
                .vector
                - start.translation.vector);
        let rho = window.errors[frame].fixed_rows::<3>(0).into_owned();
        assert!(
            (rho + displacement * 0.05).norm() < 1e-9,
            "rho {rho} vs displacement {displacement}"
        );
        assert_eq!(
            flight.frames[0].image_statistics.len(),
            IMAGE_STATISTICS_DIM
        );
    }
}
