//! `muse pretrain` as a user runs it: two short generated runs pretrain
//! each frozen encoder into an encoder folder whose weights load as a set
//! and whose report beats the input-blind baseline on the held-out run;
//! one run alone is refused before anything is written.

mod common;

use common::{muse, text};

use muse_estimator::network::encoders::FeatureEncoders;
use muse_estimator::network::encoders::pretrain::PretrainReport;

/// A short circle at a fixed speed and heading, so that the body-frame
/// velocity turns with the centripetal acceleration; `seed` and `radius`
/// vary it.
fn scenario(name: &str, seed: u64, radius_m: f64) -> String {
    format!(
        r#"
name = "{name}"
duration_s = 6.0
seed = {seed}

[trajectory]
kind = "circle"
center_m = [0.0, 0.0, 1.5]
radius_m = {radius_m}
speed_m_s = 1.2
heading = {{ constant = {{ yaw_rad = 0.0 }} }}
"#
    )
}

fn report(path: &std::path::Path) -> PretrainReport {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn pretrain_writes_encoders_that_load_and_beat_the_blind_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for (name, seed, radius) in [("a_circle", 1, 1.0), ("b_circle", 2, 1.4)] {
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, scenario(name, seed, radius)).unwrap();
        let run = dir.path().join(name);
        let output = muse(&[
            "generate",
            "--scenario",
            file.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
        ]);
        assert!(output.status.success(), "{}", text(&output));
        runs.push(run.to_str().unwrap().to_string());
    }
    let out = dir.path().join("encoders");
    for (encoder, epochs, extra) in [
        ("inertial", 4, ["--stride-ms", "20"]),
        ("keypoint", 8, ["--every", "1"]),
    ] {
        let epochs_text = epochs.to_string();
        let mut args = vec!["pretrain", encoder, "--runs", &runs[0], &runs[1]];
        args.extend(["--out", out.to_str().unwrap(), "--epochs", &epochs_text]);
        args.extend(extra);
        let output = muse(&args);
        let report_text = text(&output);
        assert!(output.status.success(), "{report_text}");
        println!("{report_text}");
        let report = report(&out.join(format!("{encoder}.json")));
        assert_eq!(report.validation_runs, vec!["b_circle".to_string()]);
        assert_eq!(report.history.len(), epochs);
        assert!(
            report.best_validation_loss < report.baseline_validation_loss,
            "{encoder}: {} vs baseline {}",
            report.best_validation_loss,
            report.baseline_validation_loss
        );
    }
    let loaded = FeatureEncoders::load(&out).unwrap_or_else(|e| panic!("{e}"));
    assert!(loaded.identity().starts_with("fnv1a64:"));

    let lonely = dir.path().join("lonely");
    let output = muse(&[
        "pretrain",
        "inertial",
        "--runs",
        &runs[0],
        "--out",
        lonely.to_str().unwrap(),
    ]);
    assert!(!output.status.success());
    assert!(
        text(&output).contains("at least 2 run folders"),
        "{}",
        text(&output)
    );
    assert!(!lonely.exists(), "nothing is written for a refused command");
}
