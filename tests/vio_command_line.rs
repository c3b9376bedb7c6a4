//! `muse vio` and `muse score` as a user runs them: on a dataset
//! generated from a real EuRoC flight (V1_01, replayed from the trajectory
//! in `data/trajectories`) and rewritten the way the real EuRoC files are
//! laid out (CRLF line endings, a space after each comma), and with errors
//! that name the file.

mod common;

use std::path::Path;

use common::{muse, text};

use muse_core::formats::covariance::read_covariance_csv;
use muse_core::formats::tum::read_tum;

/// `muse generate --scenario SCENARIO --duration DURATION_S --out OUT`,
/// which must succeed.
fn generate(scenario: &str, duration_s: &str, out: &Path) {
    let output = muse(&[
        "generate",
        "--scenario",
        scenario,
        "--duration",
        duration_s,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));
}

/// Rewrites every `data.csv` under `root` with CRLF line endings and a space
/// after each comma, as some EuRoC downloads have them.
fn rewrite_like_euroc(root: &Path) {
    for sensor in ["imu0", "cam0", "cam1", "state_groundtruth_estimate0"] {
        let path = root.join("mav0").join(sensor).join("data.csv");
        let text = std::fs::read_to_string(&path).unwrap();
        let rewritten: String = text
            .lines()
            .map(|line| format!("{}\r\n", line.replace(',', ", ").replace(",  ", ", ")))
            .collect();
        std::fs::write(&path, rewritten).unwrap();
    }
}

#[test]
fn vio_runs_on_a_euroc_style_folder_and_score_reports_ate_and_nees() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("v1_01");
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/replay_euroc_v1_01.toml");
    generate(scenario.to_str().unwrap(), "8", &dataset);
    rewrite_like_euroc(&dataset);
    let estimate = dir.path().join("estimate.tum");
    let covariance = dir.path().join("estimate_cov.csv");
    let output = muse(&[
        "vio",
        "--dataset",
        dataset.to_str().unwrap(),
        "--out",
        estimate.to_str().unwrap(),
        "--cov",
        covariance.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));
    let poses = read_tum(&estimate).unwrap();
    let covariances = read_covariance_csv(&covariance).unwrap();
    // 8 s at 20 Hz: every frame gives a pose once the first second has
    // initialised the VIO (the window's frames included).
    assert_eq!(poses.len(), 160, "{}", text(&output));
    assert_eq!(covariances.len(), poses.len());
    assert!(
        poses
            .iter()
            .zip(&covariances)
            .all(|(p, c)| p.timestamp_ns == c.timestamp_ns)
    );

    let groundtruth = dataset.join("mav0/state_groundtruth_estimate0/data.csv");
    let output = muse(&[
        "score",
        "--gt",
        groundtruth.to_str().unwrap(),
        "--est",
        estimate.to_str().unwrap(),
        "--cov",
        covariance.to_str().unwrap(),
        "--rpe-m",
        "0.5",
    ]);
    let report = text(&output);
    assert!(output.status.success(), "{report}");
    println!("{report}");
    let ate_line = report
        .lines()
        .find(|l| l.starts_with("ATE (SE3 aligned)"))
        .expect(&report);
    let ate_m: f64 = ate_line
        .split_whitespace()
        .nth(4)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no ATE in {ate_line}"));
    assert!(ate_m < 0.05, "{report}");
    assert!(report.contains("NEES (6 DoF"), "{report}");
    assert!(report.contains("RPE over   0.5 m"), "{report}");
}

/// `muse vio` on a 2 s hover generated into `dir`, into `dir/estimate.tum`,
/// with the `extra` arguments, after `prepare` had the dataset and the
/// estimate's path: the output, and the estimate's path.
fn vio_on_hover(
    dir: &Path,
    prepare: impl FnOnce(&Path, &Path),
    extra: &[&str],
) -> (std::process::Output, std::path::PathBuf) {
    let dataset = dir.join("hover");
    generate("hover", "2", &dataset);
    let estimate = dir.join("estimate.tum");
    prepare(&dataset, &estimate);
    let mut args = vec![
        "vio",
        "--dataset",
        dataset.to_str().unwrap(),
        "--out",
        estimate.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    (muse(&args), estimate)
}

#[test]
fn vio_names_the_missing_file_and_keeps_an_existing_output() {
    let dir = tempfile::tempdir().unwrap();
    let (output, estimate) = vio_on_hover(
        dir.path(),
        |dataset, estimate| {
            std::fs::remove_file(dataset.join("mav0/cam1/sensor.yaml")).unwrap();
            std::fs::write(estimate, "# an earlier result\n").unwrap();
        },
        &[],
    );
    assert!(!output.status.success());
    assert!(
        text(&output).contains("cam1/sensor.yaml"),
        "{}",
        text(&output)
    );
    assert_eq!(
        std::fs::read_to_string(&estimate).unwrap(),
        "# an earlier result\n"
    );
}

#[test]
fn vio_names_a_setting_out_of_range_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("vio.toml");
    std::fs::write(&params, "depth_gate_chi2 = -1.0\n").unwrap();
    let (output, estimate) = vio_on_hover(
        dir.path(),
        |_, _| {},
        &["--params", params.to_str().unwrap()],
    );
    assert!(!output.status.success());
    assert!(
        text(&output).contains("vio.depth_gate_chi2 = -1 is invalid"),
        "{}",
        text(&output)
    );
    assert!(!estimate.exists());
}

#[test]
fn score_names_the_bad_line_of_a_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("gt.tum");
    let estimate = dir.path().join("est.tum");
    std::fs::write(&reference, "0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n").unwrap();
    std::fs::write(&estimate, "0.0 0 0 0 0 0 0 1\n0.1 1 zero 0 0 0 0 1\n").unwrap();
    let output = muse(&[
        "score",
        "--gt",
        reference.to_str().unwrap(),
        "--est",
        estimate.to_str().unwrap(),
    ]);
    assert!(!output.status.success());
    let message = text(&output);
    assert!(message.contains("est.tum:2:7"), "{message}");
}

/// Writes a TUM trajectory of `count` poses 0.1 s apart on a helix of
/// radius 2 m (0.5 m between poses), shifted by `offset_m` along x.
fn write_helix(path: &Path, count: usize, offset_m: f64) {
    let lines: String = (0..count)
        .map(|k| {
            let angle = k as f64 * 0.25;
            format!(
                "{:.1} {} {} {} 0 0 0 1\n",
                k as f64 * 0.1,
                2.0 * angle.cos() + offset_m,
                2.0 * angle.sin(),
                0.05 * k as f64
            )
        })
        .collect();
    std::fs::write(path, lines).unwrap();
}

#[test]
fn evaluate_is_refused_with_a_hint_and_score_takes_its_arguments() {
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("gt.tum");
    let estimate = dir.path().join("est.tum");
    write_helix(&reference, 60, 0.0);
    write_helix(&estimate, 60, 0.01);
    let args = [
        "--gt",
        reference.to_str().unwrap(),
        "--est",
        estimate.to_str().unwrap(),
        "--rpe-m",
        "1,2",
    ];

    let refused = muse(&[&["evaluate"], &args[..]].concat());
    let message = text(&refused);
    assert_eq!(refused.status.code(), Some(2), "{message}");
    assert!(
        message.contains("`muse evaluate` was renamed `muse score`"),
        "{message}"
    );
    assert!(
        message.contains("`muse eval` runs a MUSE model"),
        "{message}"
    );
    assert!(message.contains("muse score --gt "), "{message}");
    assert!(!message.contains("ATE"), "{message}");
    let help = muse(&["evaluate", "--help"]);
    assert_eq!(help.status.code(), Some(2), "{}", text(&help));
    assert!(
        text(&help).contains("renamed `muse score`"),
        "{}",
        text(&help)
    );

    let scored = muse(&[&["score"], &args[..]].concat());
    let report = text(&scored);
    assert!(scored.status.success(), "{report}");
    assert!(report.contains("60 associated poses"), "{report}");
    assert!(report.contains("ATE (SE3 aligned)"), "{report}");
    assert!(report.contains("RPE over   2.0 m"), "{report}");
}
