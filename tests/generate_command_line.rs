//! `muse generate` as a user runs it: the default scenario, the refusal to
//! overwrite, and errors that name the file and line.

mod common;

use std::path::Path;

use common::{muse, text};

#[test]
fn default_scenario_writes_a_euroc_dataset_readable_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let output = muse(&[
        "generate",
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "3",
    ]);
    assert!(output.status.success(), "{}", text(&output));
    assert!(text(&output).contains("tracking RMSE"), "{}", text(&output));
    let paths = muse_core::formats::euroc::EurocPaths::new(&out);
    let imu = muse_core::formats::euroc::read_imu_csv(paths.imu_csv()).unwrap();
    let truth = muse_core::formats::euroc::read_groundtruth_csv(paths.groundtruth_csv()).unwrap();
    assert_eq!(imu.len(), 600);
    assert_eq!(truth.len(), 600);
    let tum = muse_core::formats::tum::read_tum(out.join("groundtruth.tum")).unwrap();
    assert_eq!(tum.len(), 600);
    let yaml = muse_core::formats::yaml::read_kalibr_imu_yaml(out.join("imu.yaml")).unwrap();
    assert_eq!(yaml.update_rate_hz, 200.0);
    let frames = muse_core::formats::euroc::read_camera_csv(
        paths.camera_csv(muse_core::formats::euroc::EurocCamera::Cam1),
    )
    .unwrap();
    assert_eq!(frames.len(), 60, "three seconds of stereo at 20 Hz");
    for file in [
        "scenario.toml",
        "trajectory.svg",
        "mav0/imu0/sensor.yaml",
        "mav0/cam0/sensor.yaml",
        "faults.csv",
    ] {
        assert!(out.join(file).exists(), "{file}");
    }
}

#[test]
fn a_non_empty_output_folder_is_kept_without_force_and_replaced_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let refused = muse(&[
        "generate",
        "--scenario",
        "hover",
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "1",
    ]);
    assert!(!refused.status.success());
    assert!(text(&refused).contains("--force"), "{}", text(&refused));
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    let forced = muse(&[
        "generate",
        "--scenario",
        "hover",
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "1",
        "--force",
    ]);
    assert!(forced.status.success(), "{}", text(&forced));
    assert!(!out.join("notes.txt").exists());
    assert!(out.join("mav0/imu0/data.csv").exists());
}

#[test]
fn a_bad_scenario_file_is_reported_with_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("bad.toml");
    std::fs::write(&scenario, "name = \"bad\"\nduration_s = 2.0\n[trajectory]\nkind = \"hover\"\n[imu]\nrate_hertz = 100\n").unwrap();
    let out = dir.path().join("out");
    let output = muse(&[
        "generate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!output.status.success());
    let message = text(&output);
    assert!(
        message.contains("bad.toml")
            && message.contains("line 6")
            && message.contains("rate_hertz"),
        "{message}"
    );
    assert!(
        !Path::new(&out).exists(),
        "nothing is written for a bad scenario"
    );
}

#[test]
fn an_unknown_scenario_name_lists_the_built_in_ones() {
    let dir = tempfile::tempdir().unwrap();
    let output = muse(&[
        "generate",
        "--scenario",
        "loop-de-loop",
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert!(!output.status.success());
    let message = text(&output);
    assert!(
        message.contains("loop-de-loop") && message.contains("figure8"),
        "{message}"
    );
}

#[test]
fn render_writes_both_eyes_side_by_side() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frame.png");
    let output = muse(&[
        "render",
        "--scenario",
        "hover",
        "--time",
        "2.0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));
    let image = muse_core::formats::image::read_gray_png(&out).unwrap();
    assert_eq!((image.width, image.height), (2 * 376, 240));
    let mean = image.pixels.iter().map(|&p| p as f64).sum::<f64>() / image.pixels.len() as f64;
    assert!(
        mean > 20.0 && mean < 235.0,
        "a well exposed frame, mean {mean}"
    );
    let outside = muse(&[
        "render",
        "--scenario",
        "hover",
        "--time",
        "99",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !outside.status.success() && text(&outside).contains("--time 99"),
        "{}",
        text(&outside)
    );
}
