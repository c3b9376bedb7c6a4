//! Each fault, injected into the same flight with the same seed, makes the
//! VIO drift more across the fault window than the clean run does (the
//! two it partly rides out, lighting flicker and a camera-IMU time offset,
//! on average over three seeds), and its
//! covariance shows it: it grows more over the window, as the VIO loses
//! features (or IMU samples, or gates out time-shifted features, or the
//! features an occluder hides and those its edge gives a wrong depth).

mod common;

use std::sync::OnceLock;

use muse_core::data::PoseStamped;
use muse_core::metrics::nees::{nees, pose_error, reference_at_estimate_origin};
use muse_scenarios::runner::{VioRun, run_vio};
use muse_scenarios::scenario::Scenario;
use muse_vio::odometry::VioParams;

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

/// Seeds of the circle: the first is the scenario's own (the faults judged
/// on one flight), all of them for those judged on the mean over flights.
const SEEDS: [u64; 3] = [1, 2, 3];

/// The clean flight of `name` with `seed` (the hover's own, or one of
/// [`SEEDS`] for the circle), each flown once for all the tests.
fn clean(name: &str, seed: u64) -> &'static VioRun {
    static HOVER: OnceLock<VioRun> = OnceLock::new();
    static CIRCLES: [OnceLock<VioRun>; SEEDS.len()] = [const { OnceLock::new() }; SEEDS.len()];
    let cell = match name {
        "circle" => {
            let index = SEEDS.iter().position(|&s| s == seed);
            &CIRCLES[index.unwrap_or_else(|| panic!("the circle is flown with SEEDS, not {seed}"))]
        }
        _ => &HOVER,
    };
    cell.get_or_init(|| fly(name, "", Some(seed)))
}

/// What a fault window did to a run.
struct WindowEffect {
    /// Error of the motion the VIO estimated from the window's start to one
    /// second after its end (the drift the fault caused), m.
    drift_m: f64,
    /// Growth of the position standard deviation (square root of the
    /// position block's trace) over the same interval, m.
    sigma_growth_m: f64,
    /// Mean NEES of the estimates in the interval, the reference put on
    /// the estimate's first pose (printed, for the README's table).
    nees: f64,
}

impl std::fmt::Display for WindowEffect {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "drift {:.4} m, sigma growth {:.4} m, mean NEES {:.2}",
            self.drift_m, self.sigma_growth_m, self.nees
        )
    }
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
    let index_at = |t_s: f64| estimate.partition_point(|e| (e.timestamp_ns as f64) < t_s * 1e9);
    let (a, b) = (index_at(WINDOW_S.0), index_at(WINDOW_S.1 + 1.0));
    let motion =
        |poses: &[PoseStamped]| poses[a].world_from_body.inverse() * poses[b].world_from_body;
    let drift = motion(&nearest).inverse() * motion(&estimate);
    let sigma = |i: usize| covariances[i].fixed_view::<3, 3>(0, 0).trace().sqrt();
    let anchored =
        reference_at_estimate_origin(&nearest, &estimate).unwrap_or_else(|e| panic!("{e}"));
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

/// Asserts that the fault makes the flight `name` (its own seed) drift more
/// over the window and its covariance grow more.
fn assert_worse(name: &str, kind: &str, faults_toml: &str) {
    let seed = common::scenario_with_cameras(name).seed;
    let clean = window_effect(clean(name, seed));
    let faulted = window_effect(&fly(name, faults_toml, None));
    println!("{kind}: clean {clean}; faulted {faulted}");
    assert!(
        faulted.drift_m > clean.drift_m,
        "{kind}: drift over the window {:.4} m is not worse than the clean {:.4} m",
        faulted.drift_m,
        clean.drift_m
    );
    assert_covariance_grows(kind, &clean, &faulted);
}

/// Asserts that the fault makes the circle drift more over the window on
/// the mean over [`SEEDS`], and its covariance grow more on each flight.
fn assert_worse_on_average(kind: &str, faults_toml: &str) {
    let effects: Vec<(WindowEffect, WindowEffect)> = SEEDS
        .iter()
        .map(|&seed| {
            let clean = window_effect(clean("circle", seed));
            let faulted = window_effect(&fly("circle", faults_toml, Some(seed)));
            let kind = format!("{kind}, seed {seed}");
            println!("{kind}: clean {clean}; faulted {faulted}");
            assert_covariance_grows(&kind, &clean, &faulted);
            (clean, faulted)
        })
        .collect();
    let mean_drift = |pick: fn(&(WindowEffect, WindowEffect)) -> f64| {
        effects.iter().map(pick).sum::<f64>() / effects.len() as f64
    };
    let (clean, faulted) = (mean_drift(|e| e.0.drift_m), mean_drift(|e| e.1.drift_m));
    println!("{kind}: mean drift over seeds {SEEDS:?}: clean {clean:.4} m, faulted {faulted:.4} m");
    assert!(
        faulted > clean,
        "{kind}: mean drift over seeds {SEEDS:?} {faulted:.4} m is not worse than clean {clean:.4} m"
    );
}

/// Asserts that the faulted run's position sigma grows more over the
/// window than the clean run's.
fn assert_covariance_grows(kind: &str, clean: &WindowEffect, faulted: &WindowEffect) {
    assert!(
        faulted.sigma_growth_m > clean.sigma_growth_m,
        "{kind}: the position sigma grew by {:.4} m, no more than the clean {:.4} m",
        faulted.sigma_growth_m,
        clean.sigma_growth_m
    );
}

#[test]
fn motion_blur() {
    assert_worse(
        "circle",
        "motion_blur",
        "kind = \"motion_blur\"\nintensity = 1.0\nmax_exposure_ms = 40.0\n",
    );
}

#[test]
fn lighting_blackout() {
    assert_worse(
        "circle",
        "lighting blackout",
        "kind = \"lighting\"\nmode = \"blackout\"\n",
    );
}

/// Flicker down to a tenth of the light, at 5 Hz: the VIO tracks through
/// most of it, so on one flight the extra drift can hide inside the spread
/// the seed alone gives the clean drift (seed 3: 2.95 cm flickered against
/// 3.17 cm clean), but over flights it is worse (seeds 1 to 3: 2.99 against
/// 2.24 cm on average; with the VIO before its depth check, over seeds 1
/// to 11, worse on 10, by 1.5 cm on average). The covariance grows more
/// on each flight (about twice the clean growth).
#[test]
fn lighting_flicker() {
    assert_worse_on_average(
        "lighting flicker",
        "kind = \"lighting\"\nmode = \"flicker\"\nfrequency_hz = 5.0\nintensity = 0.9\n",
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
    );
}

#[test]
fn imu_dropout() {
    assert_worse(
        "circle",
        "imu_dropout",
        "kind = \"imu_dropout\"\nintensity = 0.5\nburst_s = 0.2\n",
    );
}

/// A 20 ms offset: the VIO gates out the features it shifts most (and
/// the depth check more), so on one flight the extra drift can be small
/// (seed 1: 2.23 against 2.22 cm; seeds 2 and 3: 3.87 against 1.34, 5.44
/// against 3.17 cm), and the test compares the mean over seeds.
#[test]
fn camera_imu_time_offset() {
    assert_worse_on_average(
        "camera_imu_time_offset",
        "kind = \"camera_imu_time_offset\"\nintensity = 1.0\nmax_offset_ms = 20.0\n",
    );
}
