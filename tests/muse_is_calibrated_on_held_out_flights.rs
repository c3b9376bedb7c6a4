//! The shipped MUSE models (`models/muse-default`, non-zero-mean, and
//! `models/muse-zero-mean`, both trained on
//! `scenarios/suites/muse_train.toml`, the first validated on
//! `scenarios/suites/muse_val.toml`) on the held-out flights of
//! `scenarios/suites/muse_test.toml` (seeds and fault windows never used in
//! training): flown, rendered and run through the toy VIO here, then scored
//! on 100-frame chunks every 50 frames against the baselines.

mod common;

use std::path::Path;

use common::{rmse_ratio, score};
use muse_estimator::inference::evaluation::{evaluation_chunks, markdown_table, score_methods};
use muse_estimator::inference::predict::MuseEstimator;
use muse_estimator::records::flight::FlightRecord;

const MODEL: &str = "models/muse-default";
const ZERO_MEAN_MODEL: &str = "models/muse-zero-mean";

#[test]
fn muse_is_better_calibrated_than_the_baselines_and_does_no_harm() {
    // The non-zero-mean model against both baselines (ENCE below, LL
    // above); the zero-mean model's likelihood against the empirical
    // covariance's.
    let (estimator, empirical) = common::shipped_model(MODEL);
    let flights = common::suite_flights("scenarios/suites/muse_test.toml");
    assert!(
        flights.len() >= 6,
        "the held-out suite has {} runs",
        flights.len()
    );
    let (faulted, clean): (Vec<&FlightRecord>, Vec<&FlightRecord>) = flights
        .iter()
        .partition(|f| f.frames.iter().any(|frame| frame.fault_active));
    assert!(!faulted.is_empty() && !clean.is_empty());
    let mut results = Vec::new();
    for (subset, flights) in [
        ("all", flights.iter().collect::<Vec<_>>()),
        ("clean", clean),
        ("faulted", faulted),
    ] {
        let chunks = evaluation_chunks(&flights, estimator.config().spec.inputs);
        assert!(chunks.len() >= 10, "{subset}: {} chunks", chunks.len());
        let scores =
            score_methods(&estimator, Some(&empirical), &chunks).unwrap_or_else(|e| panic!("{e}"));
        println!(
            "{subset} held-out flights, {} chunks:\n{}",
            chunks.len(),
            markdown_table(&scores)
        );
        results.push((subset, scores));
    }
    let zero_mean =
        MuseEstimator::load(Path::new(ZERO_MEAN_MODEL)).unwrap_or_else(|e| panic!("{e}"));
    let all_flights: Vec<&FlightRecord> = flights.iter().collect();
    let chunks = evaluation_chunks(&all_flights, zero_mean.config().spec.inputs);
    let zero_mean_scores =
        score_methods(&zero_mean, Some(&empirical), &chunks).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "zero-mean model, all held-out flights:\n{}",
        markdown_table(&zero_mean_scores)
    );
    let [(_, all), (_, clean), (_, faulted)] = &results[..] else {
        unreachable!("three subsets")
    };
    let zero_mean = score("MUSE", &zero_mean_scores);
    let empirical_ll = score("empirical covariance", all)
        .metrics
        .mean_log_likelihood;
    assert!(
        zero_mean.metrics.mean_log_likelihood >= empirical_ll,
        "LL: zero-mean MUSE {} empirical {empirical_ll}",
        zero_mean.metrics.mean_log_likelihood
    );
    assert_eq!(
        zero_mean.metrics.translation_rmse_m,
        score("raw VIO + filter covariance", all)
            .metrics
            .translation_rmse_m,
        "a zero-mean model leaves the poses as they are"
    );
    let muse = score("MUSE", all);
    let filter = score("raw VIO + filter covariance", all);
    let empirical = score("empirical covariance", all);
    assert!(
        muse.metrics.ence < filter.metrics.ence && muse.metrics.ence < empirical.metrics.ence,
        "ENCE: MUSE {} filter {} empirical {}",
        muse.metrics.ence,
        filter.metrics.ence,
        empirical.metrics.ence
    );
    assert!(
        muse.metrics.mean_log_likelihood > filter.metrics.mean_log_likelihood
            && muse.metrics.mean_log_likelihood > empirical.metrics.mean_log_likelihood,
        "LL: MUSE {} filter {} empirical {}",
        muse.metrics.mean_log_likelihood,
        filter.metrics.mean_log_likelihood,
        empirical.metrics.mean_log_likelihood
    );
    // More consistent than the filter: the chunks' mean NEES nearer its
    // expectation of 6 (the filter's is about 11).
    let expected_nees = 6.0;
    assert!(
        (muse.metrics.mean_nees - expected_nees).abs()
            < (filter.metrics.mean_nees - expected_nees).abs(),
        "mean NEES: MUSE {} filter {}",
        muse.metrics.mean_nees,
        filter.metrics.mean_nees
    );
    let (clean_ratio, faulted_ratio) = (rmse_ratio(clean), rmse_ratio(faulted));
    println!("translation RMSE MUSE / raw VIO: clean {clean_ratio:.3}, faulted {faulted_ratio:.3}");
    assert!(
        clean_ratio <= 1.02,
        "MUSE makes clean flights worse: {clean_ratio:.3} x raw"
    );
    assert!(
        faulted_ratio <= 1.02,
        "MUSE makes faulted flights worse: {faulted_ratio:.3} x raw"
    );
}
