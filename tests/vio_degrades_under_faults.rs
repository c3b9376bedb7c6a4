//! Each fault, injected into the same flight with the same seed, makes the
//! VIO drift more across the fault window than the clean run does (the
//! mildest, lighting flicker, on average over three seeds), and its
//! covariance shows it: it grows more over the window where the VIO loses
//! features (or IMU samples, or gates out time-shifted features), and its
//! NEES rises where the fault fools the VIO (an occluder whose features
//! move together).

mod common;

use std::sync::OnceLock;

use muse_estimator::data::PoseStamped;
use muse_estimator::metrics::nees::{nees, pose_error, reference_at_estimate_origin};
use muse_estimator::vio::odometry::VioParams;
use muse_scenarios::runner::{VioRun, run_vio};
use muse_scenarios::scenario::Scenario;

/// Flight length, seconds: the fault window sits in the middle.
const DURATION_S: f64 = 30.0;
/// The fault window, seconds.
const WINDOW_S: (f64, f64) = (12.0, 16.0);

/// Flies the shipped scenario `name` with the faults of `faults_toml` in the
/// window, with the scenario's own seed or `seed`.
fn fly(name: &str, faults_toml: &str, seed: Option<u64>) -> VioRun {
    let mut scenario = common::scenario_with_cameras(name);
    scenario.duration_s = DURATION_S;
    if let Some(seed) = seed {
        scenario.seed = seed;
    }
    if !faults_toml.is_empty() {
        let text = format!(
            "name = \"f\"\nduration_s = {DURATION_S}\n[trajectory]\nkind = \"hover\"\n[[faults]]\nstart_s = {}\nend_s = {}\n{faults_toml}",
            WINDOW_S.0, WINDOW_S.1
        );
        scenario.faults = Scenario::from_toml(&text, "faults", None)
            .unwrap_or_else(|e| panic!("{e}"))
            .faults;
    }
    run_vio(&scenario, &VioParams::default()).unwrap_or_else(|e| panic!("{e}"))
}

/// The clean flights, each flown once for all the tests.
fn clean(name: &str) -> &'static VioRun {
    static CIRCLE: OnceLock<VioRun> = OnceLock::new();
    static HOVER: OnceLock<VioRun> = OnceLock::new();
    let cell = if name == "circle" { &CIRCLE } else { &HOVER };
    cell.get_or_init(|| fly(name, "", None))
}

/// What a fault window did to a run.
#[derive(Debug)]
struct WindowEffect {
    /// Error of the motion the VIO estimated from the window's start to one
    /// second after its end (the drift the fault caused), m.
    drift_m: f64,
    /// Growth of the position standard deviation (square root of the
    /// position block's trace) over the same interval, m.
    sigma_growth_m: f64,
    /// Mean NEES of the estimates in the interval, the reference put on
    /// the estimate's first pose.
    nees: f64,
}

fn window_effect(run: &VioRun) -> WindowEffect {
    let reference = run.groundtruth_poses();
    let estimate = run.estimated_poses();
    let covariances: Vec<_> = run.estimates.iter().map(|e| e.covariance).collect();
    // The ground truth nearest each estimate (the time-offset fault moves
    // the image timestamps off the ground truth's).
    let nearest: Vec<PoseStamped> = estimate
        .iter()
        .map(|e| {
            let after = reference.partition_point(|r| r.timestamp_ns < e.timestamp_ns);
            let candidates = [after.saturating_sub(1), after.min(reference.len() - 1)];
            let best = candidates
                .into_iter()
                .min_by_key(|&i| reference[i].timestamp_ns.abs_diff(e.timestamp_ns))
                .expect("two candidates");
            reference[best]
        })
        .collect();
    let anchored =
        reference_at_estimate_origin(&nearest, &estimate).unwrap_or_else(|e| panic!("{e}"));
    let index_at = |t_s: f64| estimate.partition_point(|e| (e.timestamp_ns as f64) < t_s * 1e9);
    let (a, b) = (index_at(WINDOW_S.0), index_at(WINDOW_S.1 + 1.0));
    let motion =
        |poses: &[PoseStamped]| poses[a].world_from_body.inverse() * poses[b].world_from_body;
    let drift = motion(&nearest).inverse() * motion(&estimate);
    let sigma = |i: usize| covariances[i].fixed_view::<3, 3>(0, 0).trace().sqrt();
    let nees_values: Vec<f64> = (a..=b)
        .map(|i| {
            let error = pose_error(&anchored[i].world_from_body, &estimate[i].world_from_body);
            nees(&error, &covariances[i]).unwrap_or_else(|e| panic!("{e}"))
        })
        .collect();
    WindowEffect {
        drift_m: drift.translation.vector.norm(),
        sigma_growth_m: sigma(b) - sigma(a),
        nees: nees_values.iter().sum::<f64>() / nees_values.len() as f64,
    }
}

/// How the VIO's covariance must show the fault.
enum Shows {
    /// It grows more than in the clean run: the VIO sees the fault.
    Growth,
    /// The NEES rises: the fault fools the VIO (a walking person's
    /// features move consistently, so they pass the motion check).
    Inconsistency,
}

fn assert_worse(name: &str, kind: &str, faults_toml: &str, shows: Shows) {
    let clean = window_effect(clean(name));
    let faulted = window_effect(&fly(name, faults_toml, None));
    println!("{kind}: clean {clean:.4?}, faulted {faulted:.4?}");
    assert!(
        faulted.drift_m > clean.drift_m,
        "{kind}: drift over the window {:.4} m is not worse than the clean {:.4} m",
        faulted.drift_m,
        clean.drift_m
    );
    assert_covariance_shows(kind, &clean, &faulted, shows);
}

/// Asserts that the faulted run's covariance shows the fault as `shows`
/// says, against the clean run's.
fn assert_covariance_shows(kind: &str, clean: &WindowEffect, faulted: &WindowEffect, shows: Shows) {
    match shows {
        Shows::Growth => assert!(
            faulted.sigma_growth_m > clean.sigma_growth_m,
            "{kind}: the position sigma grew by {:.4} m, no more than the clean {:.4} m",
            faulted.sigma_growth_m,
            clean.sigma_growth_m
        ),
        Shows::Inconsistency => assert!(
            faulted.nees > clean.nees,
            "{kind}: mean NEES {:.2} over the window is not above the clean {:.2}",
            faulted.nees,
            clean.nees
        ),
    }
}

#[test]
fn motion_blur() {
    assert_worse(
        "circle",
        "motion_blur",
        "kind = \"motion_blur\"\nintensity = 1.0\nmax_exposure_ms = 40.0\n",
        Shows::Growth,
    );
}

#[test]
fn lighting_blackout() {
    assert_worse(
        "circle",
        "lighting blackout",
        "kind = \"lighting\"\nmode = \"blackout\"\n",
        Shows::Growth,
    );
}

/// Flicker down to a tenth of the light, at 5 Hz: the VIO tracks through
/// most of it, so on one flight the extra drift can hide inside the spread
/// the seed alone gives the clean drift (on the circle's own seed 1 it is
/// 3.28 cm flickered against 3.31 cm clean), but over flights it is worse
/// (seeds 1 to 11: worse on 10, by 1.5 cm on average, against clean drifts
/// of 0.4 to 3.9 cm). So this test compares the mean over seeds 1 to 3;
/// the covariance grows more on each flight (about twice the clean growth).
#[test]
fn lighting_flicker() {
    const SEEDS: [u64; 3] = [1, 2, 3];
    let flicker = "kind = \"lighting\"\nmode = \"flicker\"\nfrequency_hz = 5.0\nintensity = 0.9\n";
    let own_seed = common::scenario_with_cameras("circle").seed;
    let effects: Vec<(WindowEffect, WindowEffect)> = SEEDS
        .iter()
        .map(|&seed| {
            let clean = match seed == own_seed {
                true => window_effect(clean("circle")),
                false => window_effect(&fly("circle", "", Some(seed))),
            };
            let faulted = window_effect(&fly("circle", flicker, Some(seed)));
            let kind = format!("lighting flicker, seed {seed}");
            println!("{kind}: clean {clean:.4?}, faulted {faulted:.4?}");
            assert_covariance_shows(&kind, &clean, &faulted, Shows::Growth);
            (clean, faulted)
        })
        .collect();
    let mean_drift = |pick: fn(&(WindowEffect, WindowEffect)) -> f64| {
        effects.iter().map(pick).sum::<f64>() / effects.len() as f64
    };
    let (clean, faulted) = (mean_drift(|e| e.0.drift_m), mean_drift(|e| e.1.drift_m));
    assert!(
        faulted > clean,
        "mean drift over seeds {SEEDS:?}: flickered {faulted:.4} m is not worse than clean {clean:.4} m"
    );
}

#[test]
fn occluder() {
    // In the hover the walk crosses the whole view; the circling vehicle
    // would turn away from it within a second.
    assert_worse(
        "hover",
        "occluder",
        "kind = \"occluder\"\ndistance_m = 1.0\nspan_m = 3.0\n",
        Shows::Inconsistency,
    );
}

#[test]
fn imu_dropout() {
    assert_worse(
        "circle",
        "imu_dropout",
        "kind = \"imu_dropout\"\nintensity = 0.5\nburst_s = 0.2\n",
        Shows::Growth,
    );
}

#[test]
fn camera_imu_time_offset() {
    assert_worse(
        "circle",
        "camera_imu_time_offset",
        "kind = \"camera_imu_time_offset\"\nintensity = 1.0\nmax_offset_ms = 20.0\n",
        Shows::Growth,
    );
}
