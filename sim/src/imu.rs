//! The IMU model in the Kalibr convention.
//!
//! Each axis of the gyroscope and accelerometer reads the true value plus a
//! bias plus white noise. The continuous-time noise densities of
//! [`ImuNoise`] become, at sample period `dt`, a discrete white-noise sigma
//! `density / sqrt(dt)` and a bias random-walk step sigma
//! `random_walk * sqrt(dt)` (Kalibr wiki, "IMU Noise Model").
//!
//! The accelerometer measures specific force: the true acceleration of the
//! IMU's origin minus gravity, in the IMU frame. Where the IMU sits off the
//! centre of mass, the lever arm adds `alpha x r + omega x (omega x r)`.

use nalgebra::{UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha12Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::dynamics::GRAVITY_M_S2;
use crate::dynamics::world::StepKinematics;
use muse_core::data::{ImuNoise, ImuSample};
use muse_core::lie::SE3;

/// Scenario parameters of the IMU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuSpec {
    /// Noise densities and bias random walks (Kalibr convention).
    pub noise: ImuNoise,
    /// Sample rate, Hz; must divide the physics rate.
    pub rate_hz: f64,
    /// Position of the body origin in the IMU frame (`imu_from_body`
    /// translation), m.
    pub imu_from_body_translation_m: [f64; 3],
    /// Rotation of `imu_from_body` as roll, pitch, yaw (extrinsic x-y-z), degrees.
    pub imu_from_body_rotation_rpy_deg: [f64; 3],
    /// Gyroscope bias at the start of the recording, rad/s (IMU frame).
    pub gyro_bias_initial_rad_s: [f64; 3],
    /// Accelerometer bias at the start of the recording, m/s^2 (IMU frame).
    pub accel_bias_initial_m_s2: [f64; 3],
    /// Standard deviation of the gyroscope's turn-on bias, rad/s: each
    /// flight adds a bias drawn from `N(0, sigma^2)` per axis (from the
    /// seed) to `gyro_bias_initial_rad_s`, as a real IMU starts each run
    /// with a different bias. 0 gives exactly the configured bias.
    pub gyro_bias_turn_on_sigma_rad_s: f64,
    /// Standard deviation of the accelerometer's turn-on bias, m/s^2, as
    /// `gyro_bias_turn_on_sigma_rad_s`.
    pub accel_bias_turn_on_sigma_m_s2: f64,
}

impl Default for ImuSpec {
    /// The EuRoC ADIS16448 at 200 Hz, mounted at the body origin, with
    /// turn-on biases of 0.005 rad/s and 0.05 m/s^2 (one sigma: a
    /// calibrated MEMS IMU; EuRoC's own biases reach several times that).
    fn default() -> Self {
        Self {
            noise: ImuNoise::default(),
            rate_hz: 200.0,
            imu_from_body_translation_m: [0.0; 3],
            imu_from_body_rotation_rpy_deg: [0.0; 3],
            gyro_bias_initial_rad_s: [0.0; 3],
            accel_bias_initial_m_s2: [0.0; 3],
            gyro_bias_turn_on_sigma_rad_s: 0.005,
            accel_bias_turn_on_sigma_m_s2: 0.05,
        }
    }
}

impl ImuSpec {
    /// The IMU extrinsic `imu_from_body`.
    pub fn imu_from_body(&self) -> SE3 {
        let [roll, pitch, yaw] = self.imu_from_body_rotation_rpy_deg.map(f64::to_radians);
        SE3::from_parts(
            Vector3::from(self.imu_from_body_translation_m).into(),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        )
    }
}

/// The biases the IMU had when it took a sample: the ground truth a VIO
/// would like to estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuBiases {
    /// Gyroscope bias, rad/s, IMU frame.
    pub gyro: Vector3<f64>,
    /// Accelerometer bias, m/s^2, IMU frame.
    pub accel: Vector3<f64>,
}

/// The IMU of one flight: extrinsic, noise and the biases' random walk.
pub struct ImuModel {
    noise: ImuNoise,
    dt_s: f64,
    imu_from_body: SE3,
    /// Position of the IMU origin in the body frame, m.
    imu_in_body: Vector3<f64>,
    biases: ImuBiases,
    rng: ChaCha12Rng,
}

impl ImuModel {
    /// An IMU sampling every `1 / spec.rate_hz` seconds with its own random
    /// stream derived from `seed`.
    pub fn new(spec: &ImuSpec, seed: u64) -> Self {
        let imu_from_body = spec.imu_from_body();
        let mut rng = ChaCha12Rng::seed_from_u64(seed);
        rng.set_stream(IMU_RNG_STREAM);
        let mut model = Self {
            noise: spec.noise,
            dt_s: 1.0 / spec.rate_hz,
            imu_in_body: imu_from_body.inverse().translation.vector,
            imu_from_body,
            biases: ImuBiases {
                gyro: Vector3::from(spec.gyro_bias_initial_rad_s),
                accel: Vector3::from(spec.accel_bias_initial_m_s2),
            },
            rng,
        };
        let gyro_turn_on = spec.gyro_bias_turn_on_sigma_rad_s * model.standard_normal3();
        let accel_turn_on = spec.accel_bias_turn_on_sigma_m_s2 * model.standard_normal3();
        model.biases.gyro += gyro_turn_on;
        model.biases.accel += accel_turn_on;
        model
    }

    /// The biases the next sample will carry.
    pub fn biases(&self) -> ImuBiases {
        self.biases
    }

    /// The noise-free reading (gyro rad/s, specific force m/s^2, both in the
    /// IMU frame) for the body's kinematics.
    pub fn ideal_reading(&self, kinematics: &StepKinematics) -> (Vector3<f64>, Vector3<f64>) {
        let body_from_world = kinematics.world_from_body.rotation.inverse();
        let omega = kinematics.angular_velocity_body;
        let alpha = kinematics.angular_acceleration_body;
        let r = self.imu_in_body;
        let specific_force_body = body_from_world
            * (kinematics.acceleration_world + Vector3::new(0.0, 0.0, GRAVITY_M_S2))
            + alpha.cross(&r)
            + omega.cross(&omega.cross(&r));
        let rotation = self.imu_from_body.rotation;
        (rotation * omega, rotation * specific_force_body)
    }

    /// Takes one sample at `timestamp_ns`: the ideal reading plus the
    /// current biases and white noise; then the biases walk one step.
    /// Returns the sample and the biases it carried.
    pub fn sample(
        &mut self,
        kinematics: &StepKinematics,
        timestamp_ns: i64,
    ) -> (ImuSample, ImuBiases) {
        let (gyro_true, accel_true) = self.ideal_reading(kinematics);
        let carried = self.biases;
        let gyro_sigma = self.noise.gyro_sigma_discrete(self.dt_s);
        let accel_sigma = self.noise.accel_sigma_discrete(self.dt_s);
        let gyro = gyro_true + carried.gyro + gyro_sigma * self.standard_normal3();
        let accel = accel_true + carried.accel + accel_sigma * self.standard_normal3();
        let gyro_step = self.noise.gyro_bias_step_sigma(self.dt_s);
        let accel_step = self.noise.accel_bias_step_sigma(self.dt_s);
        let gyro_walk = gyro_step * self.standard_normal3();
        let accel_walk = accel_step * self.standard_normal3();
        self.biases.gyro += gyro_walk;
        self.biases.accel += accel_walk;
        (
            ImuSample {
                timestamp_ns,
                gyro,
                accel,
            },
            carried,
        )
    }

    fn standard_normal3(&mut self) -> Vector3<f64> {
        Vector3::new(
            self.rng.sample(StandardNormal),
            self.rng.sample(StandardNormal),
            self.rng.sample(StandardNormal),
        )
    }
}

/// The ChaCha stream the IMU draws from, so that other consumers of the
/// scenario seed (random trajectories, cameras, faults) never share draws
/// with it.
const IMU_RNG_STREAM: u64 = 1;

#[cfg(test)]
mod tests {
    use super::*;

    fn at_rest() -> StepKinematics {
        StepKinematics {
            world_from_body: SE3::identity(),
            velocity_world: Vector3::zeros(),
            acceleration_world: Vector3::zeros(),
            angular_velocity_body: Vector3::zeros(),
            angular_acceleration_body: Vector3::zeros(),
        }
    }

    #[test]
    fn level_imu_at_rest_reads_gravity_up_and_no_rotation() {
        let model = ImuModel::new(&ImuSpec::default(), 1);
        let (gyro, accel) = model.ideal_reading(&at_rest());
        assert_eq!(gyro, Vector3::zeros());
        assert!((accel - Vector3::new(0.0, 0.0, GRAVITY_M_S2)).norm() < 1e-12);
    }

    #[test]
    fn rotated_mount_sees_gravity_in_its_own_frame() {
        let spec = ImuSpec {
            imu_from_body_rotation_rpy_deg: [90.0, 0.0, 0.0],
            ..ImuSpec::default()
        };
        let (_, accel) = ImuModel::new(&spec, 1).ideal_reading(&at_rest());
        assert!(
            (accel - Vector3::new(0.0, -GRAVITY_M_S2, 0.0)).norm() < 1e-12,
            "{accel}"
        );
    }

    #[test]
    fn lever_arm_adds_centripetal_acceleration() {
        let spec = ImuSpec {
            imu_from_body_translation_m: [-0.1, 0.0, 0.0],
            ..ImuSpec::default()
        };
        let spin = StepKinematics {
            angular_velocity_body: Vector3::new(0.0, 0.0, 2.0),
            ..at_rest()
        };
        let (_, accel) = ImuModel::new(&spec, 1).ideal_reading(&spin);
        // IMU 0.1 m along body +x spinning at 2 rad/s: -w^2 r = -0.4 m/s^2 along x.
        assert!(
            (accel - Vector3::new(-0.4, 0.0, GRAVITY_M_S2)).norm() < 1e-12,
            "{accel}"
        );
    }

    #[test]
    fn samples_carry_the_initial_bias_and_are_reproducible() {
        let spec = ImuSpec {
            gyro_bias_initial_rad_s: [0.01, -0.02, 0.03],
            gyro_bias_turn_on_sigma_rad_s: 0.0,
            ..ImuSpec::default()
        };
        let mut a = ImuModel::new(&spec, 42);
        let mut b = ImuModel::new(&spec, 42);
        let (sa, biases) = a.sample(&at_rest(), 0);
        let (sb, _) = b.sample(&at_rest(), 0);
        assert_eq!(sa, sb);
        assert_eq!(biases.gyro, Vector3::new(0.01, -0.02, 0.03));
        let mut c = ImuModel::new(&spec, 43);
        assert_ne!(c.sample(&at_rest(), 0).0, sa);
    }

    #[test]
    fn turn_on_biases_are_drawn_per_seed_with_their_sigma() {
        let spec = ImuSpec::default();
        let draws: Vec<ImuBiases> = (0..2000)
            .map(|seed| ImuModel::new(&spec, seed).biases())
            .collect();
        assert_eq!(
            ImuModel::new(&spec, 7).biases(),
            ImuModel::new(&spec, 7).biases()
        );
        for axis in 0..3 {
            let rms = |values: Vec<f64>| {
                (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt()
            };
            let gyro = rms(draws.iter().map(|b| b.gyro[axis]).collect());
            let accel = rms(draws.iter().map(|b| b.accel[axis]).collect());
            // 2000 draws: the RMS is within 5 % of sigma at about 3 sigma.
            assert!(
                (gyro / spec.gyro_bias_turn_on_sigma_rad_s - 1.0).abs() < 0.05,
                "{gyro}"
            );
            assert!(
                (accel / spec.accel_bias_turn_on_sigma_m_s2 - 1.0).abs() < 0.05,
                "{accel}"
            );
        }
    }
}
