//! The IMU is consistent with the ground truth: integrating the noise-free,
//! bias-free IMU from the true initial state reproduces the ground-truth
//! position within 1 cm over 10 s of flight.

mod common;

use muse_core::data::ImuNoise;
use muse_core::inertial::{NavState, propagate};

const DURATION_S: f64 = 10.0;
const MAX_ERROR_M: f64 = 0.01;

fn assert_integrates_to_groundtruth(name: &str) {
    let mut scenario = common::scenario(name);
    scenario.duration_s = DURATION_S;
    scenario.imu.noise = ImuNoise {
        gyro_noise_density: 0.0,
        gyro_random_walk: 0.0,
        accel_noise_density: 0.0,
        accel_random_walk: 0.0,
    };
    scenario.imu.gyro_bias_turn_on_sigma_rad_s = 0.0;
    scenario.imu.accel_bias_turn_on_sigma_m_s2 = 0.0;
    let recording = common::fly_in_memory(&scenario);
    let truth = &recording.groundtruth;
    assert!(truth.len() > 1000);
    let mut state = NavState {
        world_from_imu: truth[0].world_from_body,
        velocity_world: truth[0].velocity_world,
    };
    let mut worst = 0.0f64;
    for (k, pair) in recording.imu.windows(2).enumerate() {
        state = propagate(&state, &pair[0], &pair[1]);
        let expected = &truth[k + 1];
        assert_eq!(expected.timestamp_ns, pair[1].timestamp_ns);
        let error = (state.world_from_imu.translation.vector
            - expected.world_from_body.translation.vector)
            .norm();
        worst = worst.max(error);
    }
    let rotation_error = state
        .world_from_imu
        .rotation
        .angle_to(&truth[truth.len() - 1].world_from_body.rotation);
    println!(
        "{name}: worst position error {:.3} mm over {DURATION_S} s, final rotation error {:.2e} rad",
        worst * 1e3,
        rotation_error
    );
    assert!(worst < MAX_ERROR_M, "{name}: {worst} m");
}

#[test]
fn circle_imu_integrates_to_groundtruth() {
    assert_integrates_to_groundtruth("circle");
}

#[test]
fn figure8_imu_integrates_to_groundtruth() {
    assert_integrates_to_groundtruth("figure8");
}

#[test]
fn replayed_euroc_imu_integrates_to_groundtruth() {
    assert_integrates_to_groundtruth("replay_euroc_mh_05");
}
