//! Camera faults reach the dataset as a real recording would show them:
//! dropped frames are missing from `data.csv`, a camera-IMU time offset
//! shifts the image stamps, an extrinsic error is in the written `T_BS`
//! (not in the images), extra read noise shows in the images, and
//! `faults.csv` lists every fault interval.

mod common;

use muse_core::formats::euroc::{EurocCamera, EurocPaths, read_camera_csv};
use muse_core::formats::faults::read_faults_csv;
use muse_core::formats::image::read_gray_png;
use muse_core::formats::yaml::read_sensor_yaml;
use muse_scenarios::generate::generate;
use muse_scenarios::scenario::Scenario;

const FAULTS: &str = r#"
[[faults]]
kind = "frame_drop"
start_s = 1.0
end_s = 1.5
[[faults]]
kind = "camera_imu_time_offset"
start_s = 2.0
end_s = 2.5
intensity = 0.5
max_offset_ms = 20.0
[[faults]]
kind = "extrinsic_error"
start_s = 0.0
end_s = 3.0
rotation_deg = [0.0, 0.0, 2.0]
translation_m = [0.01, 0.0, 0.0]
[[faults]]
kind = "image_noise"
start_s = 2.6
end_s = 3.0
max_read_noise_factor = 20.0
"#;

fn hover(faults: &str) -> Scenario {
    let mut scenario = common::scenario_with_cameras("hover");
    scenario.duration_s = 3.0;
    let text =
        format!("name = \"hover\"\nduration_s = 3.0\n[trajectory]\nkind = \"hover\"\n{faults}");
    scenario.faults = Scenario::from_toml(&text, "faults", None).unwrap().faults;
    scenario
}

#[test]
fn camera_faults_show_in_the_written_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let (clean_dir, faulted_dir) = (dir.path().join("clean"), dir.path().join("faulted"));
    let scenario = hover(FAULTS);
    generate(&hover(""), &clean_dir, false, &mut |_| {}).unwrap();
    generate(&scenario, &faulted_dir, false, &mut |_| {}).unwrap();
    let (clean, faulted) = (EurocPaths::new(&clean_dir), EurocPaths::new(&faulted_dir));

    for camera in [EurocCamera::Cam0, EurocCamera::Cam1] {
        let stamps: Vec<i64> = read_camera_csv(faulted.camera_csv(camera))
            .unwrap()
            .into_iter()
            .map(|(t, _)| t)
            .collect();
        let clean_stamps: Vec<i64> = read_camera_csv(clean.camera_csv(camera))
            .unwrap()
            .into_iter()
            .map(|(t, _)| t)
            .collect();
        assert_eq!(clean_stamps.len(), 60);
        assert!(
            stamps
                .iter()
                .all(|t| !(1_000_000_000..1_500_000_000).contains(t)),
            "{camera:?}: dropped frames present"
        );
        assert_eq!(stamps.len(), 50, "{camera:?}: ten frames dropped");
        for frame in [2_000_000_000i64, 2_250_000_000, 2_450_000_000] {
            assert!(
                stamps.contains(&(frame + 10_000_000)),
                "{camera:?}: frame {frame} should be stamped 10 ms late"
            );
        }
        assert!(stamps.contains(&2_500_000_000) && stamps.contains(&1_950_000_000));
    }

    let written = read_sensor_yaml(faulted.camera_sensor_yaml(EurocCamera::Cam0))
        .unwrap()
        .body_from_sensor;
    let true_extrinsic = read_sensor_yaml(clean.camera_sensor_yaml(EurocCamera::Cam0))
        .unwrap()
        .body_from_sensor;
    let error = true_extrinsic.inverse() * written;
    assert!(
        (error.rotation.angle().to_degrees() - 2.0).abs() < 1e-6,
        "{}",
        error.rotation.angle().to_degrees()
    );
    assert!((error.translation.vector.norm() - 0.01).abs() < 1e-9);
    let image =
        |paths: &EurocPaths, t: i64| paths.camera_image(EurocCamera::Cam0, &format!("{t}.png"));
    assert_eq!(
        std::fs::read(image(&clean, 500_000_000)).unwrap(),
        std::fs::read(image(&faulted, 500_000_000)).unwrap(),
        "the extrinsic error is in the calibration only, not the images"
    );

    // Same scene, same noise draws: only the read noise differs inside the window.
    let rms_difference = |t: i64| {
        let (a, b) = (
            read_gray_png(image(&clean, t)).unwrap(),
            read_gray_png(image(&faulted, t)).unwrap(),
        );
        let squares: f64 = a
            .pixels
            .iter()
            .zip(&b.pixels)
            .map(|(p, q)| (*p as f64 - *q as f64).powi(2))
            .sum();
        (squares / a.pixels.len() as f64).sqrt()
    };
    let (before, during) = (rms_difference(2_550_000_000), rms_difference(2_800_000_000));
    println!(
        "RMS difference from the clean images: before the noise fault {before:.2} DN, during it {during:.2} DN"
    );
    assert_eq!(before, 0.0);
    // Read noise 6 e- times 20 on a 10 000 e- well: about 3 DN RMS.
    assert!(during > 2.0, "image noise should show: {during} DN");
    let records = read_faults_csv(faulted_dir.join("faults.csv")).unwrap();
    let kinds: Vec<&str> = records.iter().map(|r| r.kind.as_str()).collect();
    assert_eq!(
        kinds,
        [
            "extrinsic_error",
            "frame_drop",
            "camera_imu_time_offset",
            "image_noise"
        ]
    );
    assert_eq!(
        (records[1].start_ns, records[1].end_ns),
        (1_000_000_000, 1_500_000_000)
    );
    assert!(
        read_faults_csv(clean_dir.join("faults.csv"))
            .unwrap()
            .is_empty()
    );
}

#[test]
fn an_invalid_fault_schedule_names_the_fault_and_field() {
    let scenario = hover("[[faults]]\nkind = \"imu_dropout\"\nstart_s = 2.0\nend_s = 9.0\n");
    let message = scenario.build().err().unwrap().to_string();
    assert!(message.contains("faults[0].end_s"), "{message}");
    let text = "name = \"t\"\nduration_s = 3.0\n[trajectory]\nkind = \"hover\"\n[[faults]]\nkind = \"sunspots\"\nstart_s = 0.0\nend_s = 1.0\n";
    let message = Scenario::from_toml(text, "bad.toml", None)
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("bad.toml") && message.contains("sunspots"),
        "{message}"
    );
}
