//! The toy VIO on fault-free 60 s flights: drift within 1 % of the
//! distance flown, and a covariance whose mean NEES lies within a factor
//! of 3 of the consistent value 6.

mod common;

use muse_core::metrics::evaluation::{EvaluationOptions, evaluate};
use muse_scenarios::runner::run_vio;
use muse_vio::odometry::VioParams;

/// Flight length, seconds.
const DURATION_S: f64 = 60.0;

fn assert_tracks(name: &str) {
    let mut scenario = common::scenario_with_cameras(name);
    scenario.duration_s = DURATION_S;
    let run = run_vio(&scenario, &VioParams::default()).unwrap_or_else(|e| panic!("{e}"));
    let covariances: Vec<_> = run
        .estimates
        .iter()
        .map(|e| (e.timestamp_ns, e.covariance))
        .collect();
    let evaluation = evaluate(
        &run.groundtruth_poses(),
        &run.estimated_poses(),
        Some(&covariances),
        &EvaluationOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    let nees = evaluation.nees.as_ref().expect("covariances were given");
    let keyframes = run.estimates.iter().filter(|e| e.keyframe).count();
    println!(
        "{name}: {} poses ({keyframes} keyframes) over {:.1} m, ATE {:.3} m ({:.2} %), origin-aligned {:.3} m, mean NEES {:.2} (median {:.2})",
        evaluation.pairs,
        evaluation.distance_m,
        evaluation.ate_se3.rmse,
        100.0 * evaluation.ate_se3.rmse / evaluation.distance_m,
        evaluation.ate_origin.rmse,
        nees.mean,
        nees.median,
    );
    for chunk in nees.per_pose.chunks(100) {
        print!("{:.1} ", chunk.iter().sum::<f64>() / chunk.len() as f64);
    }
    println!();
    assert!(
        evaluation.duration_s > 55.0,
        "{name}: {:.1} s evaluated",
        evaluation.duration_s
    );
    assert!(
        evaluation.ate_se3.rmse < 0.01 * evaluation.distance_m,
        "{name}: ATE {:.3} m over {:.1} m",
        evaluation.ate_se3.rmse,
        evaluation.distance_m
    );
    assert!(
        (2.0..=18.0).contains(&nees.mean),
        "{name}: mean NEES {:.2} is not within a factor of 3 of 6",
        nees.mean
    );
}

#[test]
fn circle() {
    assert_tracks("circle");
}

#[test]
fn figure8() {
    assert_tracks("figure8");
}

#[test]
fn random() {
    assert_tracks("random");
}

#[test]
fn replay_euroc_v1_01() {
    assert_tracks("replay_euroc_v1_01");
}

#[test]
fn replay_euroc_mh_05() {
    assert_tracks("replay_euroc_mh_05");
}
