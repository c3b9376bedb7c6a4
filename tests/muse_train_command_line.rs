//! `muse train` and `muse eval` as a user runs them on a small generated
//! dataset: two short flights train a model on the filter's covariance for
//! one epoch into a model folder whose config records the switches,
//! `--resume` carries it on for a second epoch, `muse eval` scores it on
//! the dataset, `muse recalibrate` fits its covariance recalibration on the
//! validation flight (dropped by a further `--resume`; a dataset without
//! that flight is refused), `--validation` trains on all of one dataset
//! and keeps the epoch best on another (refused when they share a flight),
//! and a bad switch value is refused before anything is written.

mod common;

use std::path::Path;

use common::{muse, text};

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn train_writes_a_resumable_model_that_eval_scores() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for (name, seed) in [("circle_a", "1"), ("circle_b", "2")] {
        let run = dir.path().join(name);
        let output = muse(&[
            "generate",
            "--scenario",
            "circle",
            "--duration",
            "7",
            "--seed",
            seed,
            "--out",
            run.to_str().unwrap(),
        ]);
        assert!(output.status.success(), "{}", text(&output));
        runs.push(run);
    }
    let dataset = dir.path().join("ds");
    let output = muse(&[
        "dataset",
        "--runs",
        runs[0].to_str().unwrap(),
        runs[1].to_str().unwrap(),
        "--out",
        dataset.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));

    let model = dir.path().join("model");
    let train = |epochs: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--data",
            dataset.to_str().unwrap(),
            "--out",
            model.to_str().unwrap(),
            "--epochs",
            epochs,
            "--covariance-base",
            "filter",
            "--seed",
            "0",
        ];
        args.extend_from_slice(extra);
        muse(&args)
    };
    let output = train("1", &[]);
    let report = text(&output);
    assert!(output.status.success(), "{report}");
    assert!(report.contains("validation: circle_b"), "{report}");
    let config = json(&model.join("config.json"));
    assert_eq!(config["covariance_base"], "filter");
    assert_eq!(config["mode"], "non-zero-mean");
    for file in ["model.safetensors", "last.safetensors", "empirical.json"] {
        assert!(model.join(file).exists(), "{file} missing");
    }
    let history = |model: &Path| {
        json(&model.join("training.json"))["history"]
            .as_array()
            .map_or(0, Vec::len)
    };
    assert_eq!(history(&model), 1);

    let output = train("2", &["--resume"]);
    assert!(output.status.success(), "{}", text(&output));
    assert_eq!(history(&model), 2, "--resume adds the second epoch");

    let output = muse(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--dataset",
        dataset.to_str().unwrap(),
    ]);
    let report = text(&output);
    assert!(output.status.success(), "{report}");
    assert!(report.contains("| MUSE |"), "{report}");
    assert!(report.contains("| empirical covariance |"), "{report}");

    let recalibrate = |data: &Path, extra: &[&str]| {
        let mut args = vec![
            "recalibrate",
            "--model",
            model.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        muse(&args)
    };
    let recalibration = || {
        let config = json(&model.join("config.json"));
        let part = |name: &str| {
            config["normalisation"]["recalibration"][name]
                .as_f64()
                .unwrap_or_else(|| panic!("recalibration.{name} in config.json"))
        };
        (part("scale"), part("cross_covariance"))
    };
    assert_eq!(recalibration(), (1.0, 1.0), "training does not recalibrate");
    let output = recalibrate(&dataset, &[]);
    assert!(output.status.success(), "{}", text(&output));
    let (scale, cross) = recalibration();
    assert_eq!(scale, 1.0, "the scale is only fitted with --scale");
    assert!(
        (0.0..=1.0).contains(&cross),
        "cross-covariance factor {cross}"
    );
    let output = recalibrate(&dataset, &["--scale"]);
    assert!(output.status.success(), "{}", text(&output));
    let fitted = recalibration();
    assert!(fitted.0 > 0.0 && fitted.0 != 1.0, "scale {}", fitted.0);
    let output = recalibrate(&dataset, &["--scale"]);
    assert!(output.status.success(), "{}", text(&output));
    assert_eq!(
        recalibration(),
        fitted,
        "a refit starts from the network's covariances"
    );
    let output = train("3", &["--resume"]);
    assert!(output.status.success(), "{}", text(&output));
    assert_eq!(
        recalibration(),
        (1.0, 1.0),
        "a resumed training drops the recalibration of the weights before"
    );
    let output = recalibrate(&dataset, &["--scale"]);
    assert!(output.status.success(), "{}", text(&output));
    let fitted = recalibration();
    let without_validation = dir.path().join("ds_a");
    let output = muse(&[
        "dataset",
        "--runs",
        runs[0].to_str().unwrap(),
        "--out",
        without_validation.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));
    let output = recalibrate(&without_validation, &[]);
    let report = text(&output);
    assert!(!output.status.success(), "{report}");
    assert!(report.contains("no flight circle_b"), "{report}");
    assert_eq!(
        recalibration(),
        fitted,
        "a refused recalibration leaves config.json"
    );

    // Validation flights of their own: all of --data trains, and the
    // validation dataset is the one to recalibrate on.
    let validation = dir.path().join("ds_b");
    let output = muse(&[
        "dataset",
        "--runs",
        runs[1].to_str().unwrap(),
        "--out",
        validation.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));
    let separate = dir.path().join("separate");
    let train_separate = |validation: &Path| {
        muse(&[
            "train",
            "--data",
            without_validation.to_str().unwrap(),
            "--validation",
            validation.to_str().unwrap(),
            "--out",
            separate.to_str().unwrap(),
            "--epochs",
            "1",
        ])
    };
    let output = train_separate(&validation);
    let report = text(&output);
    assert!(output.status.success(), "{report}");
    assert!(
        report.contains("on 1 flights (validation: circle_b)"),
        "{report}"
    );
    let state = json(&separate.join("training.json"));
    assert_eq!(state["training_flights"], serde_json::json!(["circle_a"]));
    let output = muse(&[
        "recalibrate",
        "--model",
        separate.to_str().unwrap(),
        "--data",
        validation.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));
    let output = train_separate(&without_validation);
    let report = text(&output);
    assert!(!output.status.success(), "{report}");
    assert!(
        report.contains("circle_a") && report.contains("both"),
        "{report}"
    );
    // A validation dataset of other encoders' features is refused, naming it.
    let manifest_path = validation.join("manifest.json");
    let mut manifest = json(&manifest_path);
    manifest["encoders"] = "other encoders".into();
    std::fs::write(&manifest_path, manifest.to_string()).unwrap();
    let output = train_separate(&validation);
    let report = text(&output);
    assert!(!output.status.success(), "{report}");
    assert!(
        report.contains("ds_b") && report.contains("other encoders"),
        "{report}"
    );

    let refused = dir.path().join("refused");
    let output = muse(&[
        "train",
        "--data",
        dataset.to_str().unwrap(),
        "--out",
        refused.to_str().unwrap(),
        "--covariance-base",
        "sideways",
    ]);
    let report = text(&output);
    assert!(!output.status.success(), "{report}");
    assert!(report.contains("sideways"), "{report}");
    assert!(
        report.contains("free") && report.contains("filter"),
        "{report}"
    );
    assert!(!refused.exists());
}
