//! The geometric controller flies the shipped trajectories: the ground
//! truth (the rapier body) stays within 5 cm RMS of the reference after the
//! first second, and a yaw-forward heading stays along the velocity.

mod common;

use muse_scenarios::generate::tracking_rmse_m;
use muse_sim::flight::Recording;

const MAX_RMSE_M: f64 = 0.05;

fn assert_tracks(name: &str, duration_s: Option<f64>) -> Recording {
    let mut scenario = common::scenario(name);
    if let Some(d) = duration_s {
        scenario.duration_s = d;
    }
    let recording = common::fly_in_memory(&scenario);
    let groundtruth: Vec<_> = recording
        .groundtruth
        .iter()
        .map(|s| muse_core::data::PoseStamped {
            timestamp_ns: s.timestamp_ns,
            world_from_body: s.world_from_body,
        })
        .collect();
    assert_eq!(groundtruth.len(), recording.reference.len());
    let rmse = tracking_rmse_m(&groundtruth, &recording.reference, 1.0).unwrap();
    println!("{name}: position RMSE after 1 s = {:.2} cm", rmse * 100.0);
    assert!(rmse < MAX_RMSE_M, "{name}: RMSE {rmse} m");
    recording
}

/// Largest angle (degrees) between the body's heading (x axis projected on
/// the floor) and the horizontal velocity, over states faster than 0.5 m/s.
fn worst_heading_error_deg(recording: &Recording) -> (f64, usize) {
    let mut worst = 0.0f64;
    let mut count = 0;
    for state in &recording.groundtruth {
        let v = state.velocity_world;
        if v.xy().norm() <= 0.5 {
            continue;
        }
        let x = state.world_from_body.rotation * nalgebra::Vector3::x();
        let heading = x.y.atan2(x.x);
        let course = v.y.atan2(v.x);
        let error = (heading - course + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        worst = worst.max(error.abs().to_degrees());
        count += 1;
    }
    (worst, count)
}

#[test]
fn circle_is_tracked_and_heads_forward() {
    let recording = assert_tracks("circle", Some(30.0));
    let (worst, count) = worst_heading_error_deg(&recording);
    assert!(count > 1000, "only {count} fast states");
    assert!(worst < 5.0, "heading off the velocity by {worst} degrees");
}

#[test]
fn figure8_is_tracked_and_heads_forward() {
    let recording = assert_tracks("figure8", Some(30.0));
    let (worst, count) = worst_heading_error_deg(&recording);
    assert!(count > 1000, "only {count} fast states");
    assert!(worst < 5.0, "heading off the velocity by {worst} degrees");
}

#[test]
fn random_loop_is_tracked_and_heads_forward() {
    let recording = assert_tracks("random", Some(30.0));
    let (worst, count) = worst_heading_error_deg(&recording);
    assert!(count > 500, "only {count} fast states");
    assert!(worst < 5.0, "heading off the velocity by {worst} degrees");
}

#[test]
fn square_is_tracked() {
    assert_tracks("square", Some(30.0));
}

#[test]
fn replayed_euroc_vicon_room_flight_is_tracked() {
    assert_tracks("replay_euroc_v1_01", None);
}

#[test]
fn replayed_euroc_machine_hall_flight_is_tracked() {
    assert_tracks("replay_euroc_mh_05", None);
}

#[test]
fn replayed_kaist_flights_are_tracked() {
    for name in ["replay_kaist_circle_head", "replay_kaist_square_fast"] {
        assert_tracks(name, Some(60.0));
    }
}
