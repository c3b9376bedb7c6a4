//! Sensor data types: the messages a VIO consumes, whether they come from the
//! simulator or from a recorded dataset.
//!
//! Time is `i64` nanoseconds (`timestamp_ns`), poses are `world_from_body`
//! ([`SE3`]: `point_in_world = world_from_body * point_in_body`), and geometry
//! is `f64` in SI units. File formats for these types live in
//! [`crate::formats`].

use std::path::PathBuf;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::lie::SE3;

/// One IMU measurement, as the sensor reports it (bias and noise included).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sample time, nanoseconds.
    pub timestamp_ns: i64,
    /// Angular velocity of the IMU frame relative to the inertial frame,
    /// expressed in the IMU frame, rad/s.
    pub gyro: Vector3<f64>,
    /// Specific force (acceleration minus gravity, so an IMU at rest reads
    /// about +9.81 m/s^2 upwards), expressed in the IMU frame, m/s^2.
    pub accel: Vector3<f64>,
}

/// A body pose at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseStamped {
    /// Pose time, nanoseconds.
    pub timestamp_ns: i64,
    /// Pose of the body in the world frame: `point_in_world =
    /// world_from_body * point_in_body`; translation in metres.
    pub world_from_body: SE3,
}

/// The full ground-truth state of the body at one instant, as EuRoC's
/// `state_groundtruth_estimate0` records it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruthState {
    /// State time, nanoseconds.
    pub timestamp_ns: i64,
    /// Pose of the body in the world frame; translation in metres.
    pub world_from_body: SE3,
    /// Velocity of the body origin, expressed in the world frame, m/s.
    pub velocity_world: Vector3<f64>,
    /// Gyroscope bias, IMU frame, rad/s: the gyro reads true rate + bias.
    pub gyro_bias: Vector3<f64>,
    /// Accelerometer bias, IMU frame, m/s^2: the accelerometer reads true
    /// specific force + bias.
    pub accel_bias: Vector3<f64>,
}

/// An 8-bit grayscale image held in memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Intensities, row-major from the top-left pixel, `width` bytes per row
    /// and no padding, so `pixels.len() == width * height`.
    pub pixels: Vec<u8>,
}

/// Where a camera image comes from: a file on disk (a recorded dataset,
/// loaded on demand) or a buffer already in memory (the simulator).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ImageSource {
    /// An image file, for example `mav0/cam0/data/<timestamp_ns>.png`.
    Path(PathBuf),
    /// A decoded image.
    Buffer(GrayImage),
}

/// A synchronised stereo pair.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoFrame {
    /// Exposure time of both images (mid-exposure), nanoseconds.
    pub timestamp_ns: i64,
    /// Left image (EuRoC `cam0`).
    pub left: ImageSource,
    /// Right image (EuRoC `cam1`).
    pub right: ImageSource,
}

/// Continuous-time IMU noise parameters in the Kalibr convention (see the
/// Kalibr wiki page "IMU Noise Model"): white measurement noise densities and
/// bias random-walk densities. `Default` gives the EuRoC ADIS16448 values
/// from the dataset's `imu0/sensor.yaml`.
///
/// In scenario files this is an `[imu]` table whose keys are the field names;
/// a missing key takes its default and an unknown key is an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuNoise {
    /// Gyroscope white-noise density, rad/s/sqrt(Hz) (Kalibr
    /// `gyroscope_noise_density`).
    pub gyro_noise_density: f64,
    /// Gyroscope bias random-walk density, rad/s^2/sqrt(Hz) (Kalibr
    /// `gyroscope_random_walk`).
    pub gyro_random_walk: f64,
    /// Accelerometer white-noise density, m/s^2/sqrt(Hz) (Kalibr
    /// `accelerometer_noise_density`).
    pub accel_noise_density: f64,
    /// Accelerometer bias random-walk density, m/s^3/sqrt(Hz) (Kalibr
    /// `accelerometer_random_walk`).
    pub accel_random_walk: f64,
}

impl Default for ImuNoise {
    fn default() -> Self {
        Self {
            gyro_noise_density: 1.6968e-4,
            gyro_random_walk: 1.9393e-5,
            accel_noise_density: 2.0e-3,
            accel_random_walk: 3.0e-3,
        }
    }
}

impl ImuNoise {
    /// Standard deviation of the white noise on one gyro sample taken every
    /// `dt_s` seconds, rad/s: `gyro_noise_density / sqrt(dt_s)` (Kalibr's
    /// discretisation). `dt_s` must be positive.
    pub fn gyro_sigma_discrete(&self, dt_s: f64) -> f64 {
        self.gyro_noise_density / dt_s.sqrt()
    }

    /// Standard deviation of the gyro bias change over one step of `dt_s`
    /// seconds, rad/s: `gyro_random_walk * sqrt(dt_s)`. `dt_s` must be
    /// non-negative.
    pub fn gyro_bias_step_sigma(&self, dt_s: f64) -> f64 {
        self.gyro_random_walk * dt_s.sqrt()
    }

    /// Standard deviation of the white noise on one accelerometer sample taken
    /// every `dt_s` seconds, m/s^2: `accel_noise_density / sqrt(dt_s)`.
    /// `dt_s` must be positive.
    pub fn accel_sigma_discrete(&self, dt_s: f64) -> f64 {
        self.accel_noise_density / dt_s.sqrt()
    }

    /// Standard deviation of the accelerometer bias change over one step of
    /// `dt_s` seconds, m/s^2: `accel_random_walk * sqrt(dt_s)`. `dt_s` must
    /// be non-negative.
    pub fn accel_bias_step_sigma(&self, dt_s: f64) -> f64 {
        self.accel_random_walk * dt_s.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn imu_noise_default_is_euroc_adis16448() {
        let noise = ImuNoise::default();
        assert_eq!(noise.gyro_noise_density, 1.6968e-4);
        assert_eq!(noise.gyro_random_walk, 1.9393e-5);
        assert_eq!(noise.accel_noise_density, 2.0e-3);
        assert_eq!(noise.accel_random_walk, 3.0e-3);
    }

    #[test]
    fn discrete_sigmas_follow_kalibr_discretisation() {
        let noise = ImuNoise::default();
        let dt_s = 0.005;
        // Known answers at 200 Hz: sigma_d = sigma / sqrt(dt), sigma_bd = sigma_b * sqrt(dt).
        let cases = [
            (
                noise.gyro_sigma_discrete(dt_s),
                1.6968e-4 / 0.005_f64.sqrt(),
            ),
            (
                noise.gyro_bias_step_sigma(dt_s),
                1.9393e-5 * 0.005_f64.sqrt(),
            ),
            (noise.accel_sigma_discrete(dt_s), 2.0e-3 / 0.005_f64.sqrt()),
            (noise.accel_bias_step_sigma(dt_s), 3.0e-3 * 0.005_f64.sqrt()),
        ];
        for (got, want) in cases {
            assert!((got - want).abs() <= 1e-15 * want, "{got} vs {want}");
        }
        // Variance times dt recovers the density squared (the white-noise identity).
        let sigma = noise.accel_sigma_discrete(dt_s);
        assert!((sigma * sigma * dt_s - 4.0e-6).abs() < 1e-18);
        assert!((noise.gyro_sigma_discrete(dt_s) - 2.399637e-3).abs() < 1e-9);
    }

    #[test]
    fn imu_noise_table_fills_missing_keys_with_defaults() {
        let noise: ImuNoise = yaml_serde::from_str("gyro_noise_density: 0.5\n")
            .expect("a table with one known key parses");
        assert_eq!(
            noise,
            ImuNoise {
                gyro_noise_density: 0.5,
                ..ImuNoise::default()
            }
        );
    }

    #[test]
    fn imu_noise_table_rejects_unknown_keys() {
        let result = yaml_serde::from_str::<ImuNoise>("gyro_noise_densty: 0.5\n");
        let message = result.expect_err("a misspelt key is refused").to_string();
        assert!(message.contains("gyro_noise_densty"), "{message}");
    }
}
