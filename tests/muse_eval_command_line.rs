//! `muse eval` as a plugin user runs it: another VIO's poses and
//! covariances on a run (here `muse vio`'s files, read back as any VIO's)
//! are corrected by the shipped model into a TUM trajectory and a
//! covariance file, with the metrics table and the reliability diagram;
//! the same poses without their covariances are refused (the model
//! corrects the VIO's covariance), and so is a model trained on other
//! encoders' features, naming both fingerprints.

mod common;

use std::path::Path;

use common::{muse, text};
use muse_core::formats::covariance::read_covariance_csv;
use muse_core::formats::tum::read_tum;

fn model() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/muse-default")
}

#[test]
fn eval_corrects_an_external_vio_and_refuses_a_model_of_other_encoders() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("circle_run");
    let output = muse(&[
        "generate",
        "--scenario",
        "circle",
        "--duration",
        "8",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));
    let estimate = dir.path().join("other_vio.tum");
    let covariance = dir.path().join("other_vio_cov.csv");
    let output = muse(&[
        "vio",
        "--dataset",
        run.to_str().unwrap(),
        "--out",
        estimate.to_str().unwrap(),
        "--cov",
        covariance.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));

    let model = model();
    // `muse eval` of the shipped model on the other VIO's poses, with or
    // without their covariances.
    let eval_external = |with_covariances: bool, out: &Path| {
        let mut args = vec![
            "eval",
            "--model",
            model.to_str().unwrap(),
            "--dataset",
            run.to_str().unwrap(),
            "--vio",
            estimate.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        if with_covariances {
            args.extend(["--cov", covariance.to_str().unwrap()]);
        }
        muse(&args)
    };
    let out = dir.path().join("corrected");
    let output = eval_external(true, &out);
    let report = text(&output);
    assert!(output.status.success(), "{report}");
    println!("{report}");
    assert!(report.contains("| MUSE |"), "{report}");
    assert!(
        report.contains("| raw VIO + filter covariance |"),
        "{report}"
    );
    let poses = read_tum(&estimate).unwrap();
    let corrected = read_tum(out.join("circle_run.tum")).unwrap();
    let corrected_covariances = read_covariance_csv(out.join("circle_run_cov.csv")).unwrap();
    assert_eq!(
        corrected.len(),
        poses.len(),
        "one corrected pose per VIO pose"
    );
    assert_eq!(corrected_covariances.len(), corrected.len());
    for (c, p) in corrected.iter().zip(&poses) {
        assert_eq!(c.timestamp_ns, p.timestamp_ns);
        let moved =
            (c.world_from_body.translation.vector - p.world_from_body.translation.vector).norm();
        assert!(
            moved < 0.5,
            "a correction of {moved} m at {} ns",
            c.timestamp_ns
        );
    }
    // The first pose anchors the trajectory (its error is zero by
    // definition); every later one carries a proper covariance.
    assert_eq!(corrected_covariances[0].covariance.norm(), 0.0);
    for (k, c) in corrected_covariances.iter().enumerate().skip(1) {
        let eigenvalues = c.covariance.symmetric_eigenvalues();
        assert!(
            eigenvalues.min() > 0.0,
            "covariance {k} at {} ns is not positive definite: {eigenvalues}",
            c.timestamp_ns
        );
    }
    let metrics = std::fs::read_to_string(out.join("metrics.md")).unwrap();
    assert!(metrics.contains("| MUSE |"), "{metrics}");
    assert!(metrics.contains("MUSE RMV / RMSE (ratio) |"), "{metrics}");
    assert!(
        metrics.contains("| translation NEES (3 DoF) |"),
        "{metrics}"
    );
    let bins = metrics.lines().filter(|l| l.starts_with("| 10 |")).count();
    assert_eq!(bins, 1, "the tenth ENCE bin's row: {metrics}");
    let diagram = std::fs::read_to_string(out.join("calibration.svg")).unwrap();
    for method in [
        "MUSE (ENCE",
        "raw VIO + filter covariance (ENCE",
        "empirical covariance (ENCE",
    ] {
        assert!(
            diagram.contains(method),
            "{method} missing from the diagram"
        );
    }

    // The shipped model predicts its covariance relative to the VIO's: the
    // same poses without their covariances are refused, nothing written.
    let bare = dir.path().join("without_covariances");
    let output = eval_external(false, &bare);
    let report = text(&output);
    assert!(!output.status.success(), "{report}");
    assert!(report.contains("no --cov was given"), "{report}");
    assert!(!bare.exists());

    let other = dir.path().join("other_model");
    std::fs::create_dir(&other).unwrap();
    for file in ["model.safetensors", "empirical.json"] {
        std::fs::copy(model.join(file), other.join(file)).unwrap();
    }
    let config = std::fs::read_to_string(model.join("config.json")).unwrap();
    let mut config: serde_json::Value = serde_json::from_str(&config).unwrap();
    config["encoders"] = serde_json::Value::String("fnv1a64:0000000000000000".into());
    std::fs::write(other.join("config.json"), config.to_string()).unwrap();
    let output = muse(&[
        "eval",
        "--model",
        other.to_str().unwrap(),
        "--dataset",
        run.to_str().unwrap(),
    ]);
    let report = text(&output);
    assert!(!output.status.success(), "{report}");
    assert!(
        report.contains("trained on features of the encoders fnv1a64:0000000000000000"),
        "{report}"
    );
}
