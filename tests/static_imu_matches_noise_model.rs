//! At rest on the floor, the simulated IMU reads gravity in its own frame
//! plus its bias, and its white noise has the density the scenario asks for
//! (read off the overlapping Allan deviation at tau = 0.05 s, where white
//! noise dominates the bias random walk by two orders of magnitude).

mod common;

use nalgebra::Vector3;

use muse_core::inertial::GRAVITY_M_S2;
use muse_core::metrics::allan::white_noise_density;

/// Flight length: 40 000 samples at 200 Hz put the Allan estimate's
/// relative standard error near 1 %, far inside the 10 % bound.
const DURATION_S: f64 = 200.0;

#[test]
fn static_imu_reads_gravity_plus_bias_and_the_configured_noise_density() {
    let mut scenario = common::scenario("static");
    scenario.duration_s = DURATION_S;
    scenario.imu.gyro_bias_initial_rad_s = [0.002, -0.001, 0.003];
    scenario.imu.accel_bias_initial_m_s2 = [0.05, -0.02, 0.1];
    scenario.imu.imu_from_body_rotation_rpy_deg = [3.0, -2.0, 30.0];
    let recording = common::fly_in_memory(&scenario);
    let noise = scenario.imu.noise;
    let dt = 1.0 / scenario.imu.rate_hz;
    assert_eq!(
        recording.imu.len(),
        (DURATION_S * scenario.imu.rate_hz) as usize
    );
    assert_eq!(recording.imu.len(), recording.groundtruth.len());

    // Gravity as the IMU sees it: the rotation of world into the IMU frame
    // applied to the upward specific force of an object at rest.
    let imu_from_world = scenario.imu.imu_from_body().rotation
        * recording.groundtruth[0].world_from_body.rotation.inverse();
    let gravity_in_imu = imu_from_world * Vector3::new(0.0, 0.0, GRAVITY_M_S2);
    let n = recording.imu.len() as f64;
    let unbiased_accel: Vector3<f64> = recording
        .imu
        .iter()
        .zip(&recording.groundtruth)
        .map(|(s, g)| {
            assert_eq!(s.timestamp_ns, g.timestamp_ns);
            s.accel - g.accel_bias
        })
        .sum::<Vector3<f64>>()
        / n;
    let sigma_of_mean = noise.accel_sigma_discrete(dt) / n.sqrt();
    for axis in 0..3 {
        let deviation = (unbiased_accel[axis] - gravity_in_imu[axis]).abs();
        println!(
            "accel axis {axis}: mean - gravity = {deviation:.2e} m/s^2 (3 sigma = {:.2e})",
            3.0 * sigma_of_mean
        );
        assert!(
            deviation < 3.0 * sigma_of_mean,
            "axis {axis}: {deviation} vs 3 sigma {}",
            3.0 * sigma_of_mean
        );
    }

    for axis in 0..3 {
        let gyro: Vec<f64> = recording.imu.iter().map(|s| s.gyro[axis]).collect();
        let accel: Vec<f64> = recording.imu.iter().map(|s| s.accel[axis]).collect();
        let gyro_density = white_noise_density(&gyro, dt, 0.05).unwrap();
        let accel_density = white_noise_density(&accel, dt, 0.05).unwrap();
        let gyro_ratio = gyro_density / noise.gyro_noise_density;
        let accel_ratio = accel_density / noise.accel_noise_density;
        println!(
            "axis {axis}: gyro density {gyro_density:.4e} ({gyro_ratio:.3}x), accel density {accel_density:.4e} ({accel_ratio:.3}x)"
        );
        assert!(
            (gyro_ratio - 1.0).abs() < 0.1,
            "gyro axis {axis}: {gyro_ratio}"
        );
        assert!(
            (accel_ratio - 1.0).abs() < 0.1,
            "accel axis {axis}: {accel_ratio}"
        );
    }
}

#[test]
fn the_vehicle_at_rest_does_not_move() {
    let mut scenario = common::scenario("static");
    scenario.duration_s = 20.0;
    let recording = common::fly_in_memory(&scenario);
    let first = recording.groundtruth[0].world_from_body;
    for state in &recording.groundtruth {
        let moved = (state.world_from_body.translation.vector - first.translation.vector).norm();
        assert!(moved < 1e-9, "moved {moved} m at {} ns", state.timestamp_ns);
        assert!(state.velocity_world.norm() < 1e-9);
    }
}
