//! `muse dataset` as a user runs it: a generated flight with a lighting
//! fault and an IMU dropout becomes a dataset whose frames carry the
//! fault flags, finite features and the dropout as invalid IMU slots, and
//! which reads back with `read_dataset`.

mod common;

use common::{muse, text};

use muse_estimator::network::encoders::FeatureEncoders;
use muse_estimator::records::dataset::{read_dataset, read_manifest};
use muse_estimator::records::flight::IMU_CHANNELS;

const DURATION_S: f64 = 6.0;
const LIGHTING_NS: std::ops::Range<i64> = 3_000_000_000..4_000_000_000;
const DROPOUT_NS: std::ops::Range<i64> = 4_500_000_000..4_800_000_000;

/// The built-in circle, shortened, with a lighting step (gain 0.4) over
/// [3, 4) s and every IMU sample lost over [4.5, 4.8) s.
const SCENARIO: &str = r#"
name = "circle_faults"
duration_s = 6.0
seed = 3

[trajectory]
kind = "circle"
center_m = [0.0, 0.0, 1.5]
radius_m = 1.2
speed_m_s = 1.5
heading = "forward"

[[faults]]
kind = "lighting"
start_s = 3.0
end_s = 4.0
intensity = 0.6

[[faults]]
kind = "imu_dropout"
start_s = 4.5
end_s = 4.8
intensity = 1.0
"#;

#[test]
fn dataset_command_writes_flights_that_read_back_with_features_and_fault_flags() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("circle_faults.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let run = dir.path().join("circle_faults");
    let output = muse(&[
        "generate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));

    let dataset = dir.path().join("ds");
    let output = muse(&[
        "dataset",
        "--runs",
        run.to_str().unwrap(),
        "--out",
        dataset.to_str().unwrap(),
    ]);
    let report = text(&output);
    assert!(output.status.success(), "{report}");
    println!("{report}");
    assert!(report.contains("circle_faults: "), "{report}");

    let manifest = read_manifest(&dataset).unwrap();
    let flights = read_dataset(&dataset).unwrap();
    assert_eq!(flights.len(), 1);
    let flight = &flights[0];
    assert_eq!(flight.name, "circle_faults");
    // 20 Hz: every frame from the first on gets a record once the VIO's
    // first second has initialised it (the window's frames included).
    let frames = &flight.frames;
    let expected = (DURATION_S * 20.0) as usize;
    assert!(
        frames.len() + 5 >= expected && frames.len() <= expected,
        "{} frames of {expected}",
        frames.len()
    );
    assert_eq!(manifest.flights[0].frames, frames.len());

    for frame in frames {
        let t = frame.timestamp_ns;
        assert_eq!(
            frame.fault_active,
            LIGHTING_NS.contains(&t) || DROPOUT_NS.contains(&t),
            "at {t} ns"
        );
        assert!(
            frame
                .image_statistics
                .iter()
                .all(|v| v.is_finite() && v.abs() < 10.0),
            "at {t} ns: {:?}",
            frame.image_statistics
        );
        assert!(
            frame.imu.iter().flatten().all(|v| v.is_finite()),
            "at {t} ns"
        );
        assert!(
            frame.vio_covariance.iter().all(|v| v.is_finite()),
            "at {t} ns"
        );
        let error_m = (frame.world_from_body_true.translation.vector
            - frames[0].world_from_body_true.translation.vector)
            .norm();
        assert!(error_m < 5.0, "the ground truth stays in the room");
    }
    // Frames well inside the dropout have no IMU sample at all; frames well
    // outside have all ten.
    let validity = |t_ns: i64| {
        let frame = frames.iter().find(|f| f.timestamp_ns == t_ns).unwrap();
        frame
            .imu
            .iter()
            .map(|slot| slot[IMU_CHANNELS - 1])
            .sum::<f32>()
    };
    assert_eq!(validity(4_650_000_000), 0.0);
    assert_eq!(validity(2_000_000_000), 10.0);
    // The lighting step darkens both images.
    let mean_left = |t_ns: i64| {
        frames
            .iter()
            .find(|f| f.timestamp_ns == t_ns)
            .unwrap()
            .image_statistics[0]
    };
    assert!(mean_left(3_500_000_000) < 0.8 * mean_left(2_500_000_000));
    // The frozen encoders' features are the shipped encoders', finite, and
    // see the faults: the darkened pair and the IMU window with the dropout
    // lie further from the frames before them than consecutive fault-free
    // frames do.
    let shipped = FeatureEncoders::shipped().unwrap();
    assert_eq!(manifest.encoders, shipped.identity());
    let frame_at = |t_ns: i64| frames.iter().find(|f| f.timestamp_ns == t_ns).unwrap();
    for frame in frames {
        assert!(
            frame
                .image_features
                .iter()
                .chain(&frame.imu_features)
                .all(|v| v.is_finite()),
            "at {} ns",
            frame.timestamp_ns
        );
    }
    let distance = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f32>()
            .sqrt()
    };
    let image = |t_ns: i64| frame_at(t_ns).image_features;
    assert!(
        distance(&image(3_500_000_000), &image(2_500_000_000))
            > 3.0 * distance(&image(2_500_000_000), &image(2_450_000_000)),
        "the lighting step barely changes the image features"
    );
    let imu = |t_ns: i64| frame_at(t_ns).imu_features;
    assert!(
        distance(&imu(4_650_000_000), &imu(2_000_000_000))
            > 2.0 * distance(&imu(2_050_000_000), &imu(2_000_000_000)),
        "the dropout barely changes the IMU features"
    );
    let fraction = manifest.flights[0].fault_fraction;
    assert!(
        (fraction - 26.0 / frames.len() as f64).abs() < 1e-9,
        "{fraction}"
    );

    let params = dir.path().join("vio.toml");
    std::fs::write(&params, "init_window_s = 1.0\nbogus = 1\n").unwrap();
    let output = muse(&[
        "dataset",
        "--runs",
        run.to_str().unwrap(),
        "--out",
        dir.path().join("ds2").to_str().unwrap(),
        "--params",
        params.to_str().unwrap(),
    ]);
    let report = text(&output);
    assert!(!output.status.success(), "{report}");
    assert!(
        report.contains("vio.toml: invalid VIO settings"),
        "{report}"
    );

    let missing = dir.path().join("missing");
    let output = muse(&[
        "dataset",
        "--runs",
        missing.to_str().unwrap(),
        "--out",
        dir.path().join("ds2").to_str().unwrap(),
    ]);
    let report = text(&output);
    assert!(!output.status.success(), "{report}");
    assert!(report.contains("missing/mav0/imu0/sensor.yaml"), "{report}");
}
