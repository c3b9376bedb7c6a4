//! The shipped `models/muse-miscalibrated-rig` (trained on
//! `scenarios/suites/muse_train_miscalibrated.toml`) on the held-out flights
//! of `scenarios/suites/muse_test_miscalibrated.toml`: the held-out flights
//! of `muse_test.toml` flown by a rig whose written camera-IMU calibration is
//! off by a degree. The VIO drifts on all but one of them (KAIST infinite
//! turns too little for the calibration to matter); MUSE's mean removes
//! at least the paper's 30 % of the drift over the suite, and its
//! likelihood is above both baselines'.

mod common;

use common::{rmse_ratio, score};
use muse_estimator::inference::evaluation::{evaluation_chunks, markdown_table, score_methods};

const MODEL: &str = "models/muse-miscalibrated-rig";
const RAW: &str = "raw VIO + filter covariance";

#[test]
fn muse_removes_most_of_the_drift_of_a_miscalibrated_rig() {
    let (estimator, empirical) = common::shipped_model(MODEL);
    let inputs = estimator.config().spec.inputs;
    let flights = common::suite_flights("scenarios/suites/muse_test_miscalibrated.toml");
    assert!(flights.len() >= 6, "the suite has {} runs", flights.len());
    for flight in &flights {
        let chunks = evaluation_chunks(&[flight], inputs);
        let scores =
            score_methods(&estimator, Some(&empirical), &chunks).unwrap_or_else(|e| panic!("{e}"));
        println!(
            "{}: raw VIO RMSE {:.4} m, MUSE / raw {:.3}",
            flight.name,
            score(RAW, &scores).metrics.translation_rmse_m,
            rmse_ratio(&scores)
        );
    }
    let all: Vec<_> = flights.iter().collect();
    let chunks = evaluation_chunks(&all, inputs);
    let scores =
        score_methods(&estimator, Some(&empirical), &chunks).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "held-out flights of the miscalibrated rig, {} chunks:\n{}",
        chunks.len(),
        markdown_table(&scores)
    );
    // The paper's target; this model reaches about 0.61 (README).
    let ratio = rmse_ratio(&scores);
    assert!(
        ratio <= 0.7,
        "MUSE / raw VIO RMSE {ratio:.3} over all chunks"
    );
    let muse = score("MUSE", &scores);
    for baseline in [RAW, "empirical covariance"] {
        let baseline = score(baseline, &scores);
        assert!(
            muse.metrics.mean_log_likelihood > baseline.metrics.mean_log_likelihood,
            "LL: MUSE {} {} {}",
            muse.metrics.mean_log_likelihood,
            baseline.method,
            baseline.metrics.mean_log_likelihood
        );
    }
}
