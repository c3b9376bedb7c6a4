//! Validation of schedules and their `faults.csv` records.

use super::*;

const DURATION_S: f64 = 60.0;
const LIGHTS: usize = 2;

fn fault(start_s: f64, end_s: f64, intensity: f64, effect: FaultEffect) -> Fault {
    Fault {
        start_s,
        end_s,
        intensity,
        effect,
    }
}

fn frame_drop(start_s: f64, end_s: f64) -> Fault {
    fault(
        start_s,
        end_s,
        0.5,
        FaultEffect::FrameDrop(FrameDropParams {}),
    )
}

fn lighting(mode: LightingMode, frequency_hz: Option<f64>, light: Option<usize>) -> Fault {
    fault(
        30.0,
        40.0,
        0.8,
        FaultEffect::Lighting(LightingParams {
            mode,
            frequency_hz,
            light,
        }),
    )
}

fn occluder(params: OccluderParams) -> Fault {
    fault(10.0, 14.0, 1.0, FaultEffect::Occluder(params))
}

fn motion_blur(start_s: f64, end_s: f64) -> Fault {
    fault(
        start_s,
        end_s,
        1.0,
        FaultEffect::MotionBlur(MotionBlurParams::default()),
    )
}

fn validate(faults: Vec<Fault>) -> Result<(), String> {
    FaultSchedule { faults }
        .validate(DURATION_S, LIGHTS)
        .map_err(|e| e.to_string())
}

#[test]
fn validation_errors_name_the_fault_and_the_field() {
    let blur = |params| fault(1.0, 2.0, 1.0, FaultEffect::MotionBlur(params));
    let cases: Vec<(&str, Fault, &str)> = vec![
        (
            "end after the flight",
            frame_drop(50.0, 70.0),
            "faults[2].end_s = 70 is after the flight's end (60 s)",
        ),
        (
            "start before the flight",
            frame_drop(-1.0, 5.0),
            "faults[2].start_s = -1 is before the flight's start (0 s)",
        ),
        (
            "start not finite",
            frame_drop(f64::NAN, 5.0),
            "faults[2].start_s = NaN is not a finite number",
        ),
        (
            "end not after start",
            frame_drop(5.0, 5.0),
            "faults[2].end_s = 5 is not after start_s = 5",
        ),
        (
            "intensity above 1",
            fault(1.0, 2.0, 1.5, FaultEffect::FrameDrop(FrameDropParams {})),
            "faults[2].intensity = 1.5 is outside [0, 1]",
        ),
        (
            "negative intensity",
            fault(1.0, 2.0, -0.1, FaultEffect::FrameDrop(FrameDropParams {})),
            "faults[2].intensity = -0.1 is outside [0, 1]",
        ),
        (
            "exposure not positive",
            blur(MotionBlurParams {
                max_exposure_ms: 0.0,
            }),
            "faults[2].max_exposure_ms = 0 must be a finite number > 0",
        ),
        (
            "flicker without frequency",
            lighting(LightingMode::Flicker, None, None),
            "faults[2].frequency_hz is required by mode = \"flicker\"",
        ),
        (
            "frequency without flicker",
            lighting(LightingMode::Ramp, Some(5.0), None),
            "faults[2].frequency_hz = 5 is only used by mode = \"flicker\", not \"ramp\"",
        ),
        (
            "negative frequency",
            lighting(LightingMode::Flicker, Some(-5.0), None),
            "faults[2].frequency_hz = -5 must be a finite number > 0",
        ),
        (
            "light beyond the scene",
            lighting(LightingMode::Step, None, Some(2)),
            "faults[2].light = 2 is not a light of the scene: the scene has 2 lights, indices 0 to 1",
        ),
        (
            "burst longer than the window",
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::ImuDropout(ImuDropoutParams { burst_s: Some(1.5) }),
            ),
            "faults[2].burst_s = 1.5 is longer than the window (1 s)",
        ),
        (
            "occluder path of one point",
            occluder(OccluderParams {
                path_m: Some(vec![[0.0, 0.0]]),
                ..OccluderParams::default()
            }),
            "faults[2].path_m has 1 points, needs at least 2",
        ),
        (
            "occluder path repeating a point",
            occluder(OccluderParams {
                path_m: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]]),
                ..OccluderParams::default()
            }),
            "faults[2].path_m[2] repeats the point before it ([1.0, 0.0])",
        ),
        (
            "occluder path with a distance",
            occluder(OccluderParams {
                path_m: Some(vec![[0.0, 0.0], [1.0, 0.0]]),
                distance_m: Some(2.0),
                ..OccluderParams::default()
            }),
            "faults[2].distance_m = 2 is only used by the automatic path",
        ),
        (
            "occluder path not finite",
            occluder(OccluderParams {
                path_m: Some(vec![[0.0, 0.0], [1.0, f64::INFINITY]]),
                ..OccluderParams::default()
            }),
            "faults[2].path_m[1][1] = inf is not a finite number",
        ),
        (
            "occluder without height",
            occluder(OccluderParams {
                size_m: [0.5, 0.3, 0.0],
                ..OccluderParams::default()
            }),
            "faults[2].size_m[2] = 0 must be a finite number > 0",
        ),
        (
            "time offset beyond a frame period",
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::CameraImuTimeOffset(CameraImuTimeOffsetParams {
                    max_offset_ms: -60.0,
                }),
            ),
            "faults[2].max_offset_ms = -60 is outside +-40 ms",
        ),
        (
            "extrinsic error starting late",
            fault(
                5.0,
                DURATION_S,
                1.0,
                FaultEffect::ExtrinsicError(ExtrinsicErrorParams::default()),
            ),
            "faults[2].start_s = 5 must be 0: an extrinsic_error is a calibration error",
        ),
        (
            "extrinsic error ending early",
            fault(
                0.0,
                30.0,
                1.0,
                FaultEffect::ExtrinsicError(ExtrinsicErrorParams::default()),
            ),
            "faults[2].end_s = 30 must be the flight's duration (60 s)",
        ),
        (
            "extrinsic rotation not finite",
            fault(
                0.0,
                DURATION_S,
                1.0,
                FaultEffect::ExtrinsicError(ExtrinsicErrorParams {
                    rotation_deg: [0.0, f64::NAN, 0.0],
                    ..ExtrinsicErrorParams::default()
                }),
            ),
            "faults[2].rotation_deg[1] = NaN is not a finite number",
        ),
        (
            "saturation wider than the sensor",
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::ImuSaturation(ImuSaturationParams {
                    gyro_range_rad_s: 30.0,
                    ..ImuSaturationParams::default()
                }),
            ),
            "faults[2].gyro_range_rad_s = 30 is above the ADIS16448's own range",
        ),
        (
            "saturation range not positive",
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::ImuSaturation(ImuSaturationParams {
                    accel_range_m_s2: -1.0,
                    ..ImuSaturationParams::default()
                }),
            ),
            "faults[2].accel_range_m_s2 = -1 must be a finite number > 0",
        ),
        (
            "bias step not finite",
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::ImuBiasJump(ImuBiasJumpParams {
                    accel_m_s2: [0.0, 0.0, f64::NEG_INFINITY],
                    ..ImuBiasJumpParams::default()
                }),
            ),
            "faults[2].accel_m_s2[2] = -inf is not a finite number",
        ),
        (
            "read noise factor below 1",
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::ImageNoise(ImageNoiseParams {
                    max_read_noise_factor: 0.5,
                }),
            ),
            "faults[2].max_read_noise_factor = 0.5 must be a finite number >= 1",
        ),
    ];
    assert!(cases.len() >= 8);
    for (what, bad, expected) in cases {
        // Two valid faults first, so that the index is checked too.
        let faults = vec![frame_drop(0.0, 1.0), motion_blur(0.0, 1.0), bad];
        let err = validate(faults).expect_err(what);
        assert!(err.starts_with(expected), "{what}: {err}");
    }
}

#[test]
fn ambiguous_overlaps_are_refused_naming_both_faults() {
    let offset = |start_s, end_s| {
        fault(
            start_s,
            end_s,
            1.0,
            FaultEffect::CameraImuTimeOffset(CameraImuTimeOffsetParams::default()),
        )
    };
    let noise = |start_s, end_s| {
        fault(
            start_s,
            end_s,
            1.0,
            FaultEffect::ImageNoise(ImageNoiseParams::default()),
        )
    };
    let extrinsic = || {
        fault(
            0.0,
            DURATION_S,
            1.0,
            FaultEffect::ExtrinsicError(ExtrinsicErrorParams::default()),
        )
    };
    let cases = [
        (
            vec![
                motion_blur(20.0, 22.0),
                frame_drop(0.0, 1.0),
                motion_blur(21.0, 25.0),
            ],
            "faults[0] and faults[2] are both motion_blur and overlap in time ([20, 22) s and [21, 25) s)",
        ),
        (
            vec![offset(1.0, 5.0), offset(4.0, 6.0)],
            "faults[0] and faults[1] are both camera_imu_time_offset and overlap",
        ),
        (
            vec![noise(1.0, 5.0), noise(0.0, 60.0)],
            "faults[0] and faults[1] are both image_noise and overlap",
        ),
        (
            vec![extrinsic(), extrinsic()],
            "faults[0] and faults[1] are both extrinsic_error and overlap",
        ),
    ];
    for (faults, expected) in cases {
        let err = validate(faults).expect_err(expected);
        assert!(err.starts_with(expected), "{err}");
    }
}

#[test]
fn touching_windows_and_combinable_overlaps_are_accepted() {
    let faults = vec![
        motion_blur(20.0, 22.0),
        motion_blur(22.0, 25.0),
        frame_drop(1.0, 5.0),
        frame_drop(2.0, 6.0),
        lighting(LightingMode::Step, None, Some(1)),
        lighting(LightingMode::Flicker, Some(3.0), None),
        fault(
            0.0,
            DURATION_S,
            0.0,
            FaultEffect::ExtrinsicError(ExtrinsicErrorParams::default()),
        ),
    ];
    assert_eq!(validate(faults), Ok(()));
    assert_eq!(validate(vec![]), Ok(()));
}

#[test]
fn records_are_sorted_by_start_with_defaults_filled_in() {
    let schedule = FaultSchedule {
        faults: vec![
            lighting(LightingMode::Flicker, Some(5.0), Some(1)),
            fault(
                20.0,
                22.0,
                1.0,
                FaultEffect::ImuDropout(ImuDropoutParams { burst_s: Some(0.1) }),
            ),
            occluder(OccluderParams::default()),
            frame_drop(20.0, 21.0),
            fault(
                0.0,
                DURATION_S,
                0.5,
                FaultEffect::ExtrinsicError(ExtrinsicErrorParams {
                    rotation_deg: [1.0, 0.0, -2.5],
                    translation_m: [0.01, 0.0, 0.0],
                }),
            ),
            occluder(OccluderParams {
                path_m: Some(vec![[0.0, 0.0], [1.0, 2.0]]),
                ..OccluderParams::default()
            }),
        ],
    };
    let records = schedule.records();
    let rows: Vec<(i64, i64, &str, f64, &str)> = records
        .iter()
        .map(|r| {
            (
                r.start_ns,
                r.end_ns,
                r.kind.as_str(),
                r.intensity,
                r.parameters.as_str(),
            )
        })
        .collect();
    assert_eq!(
        rows,
        [
            (
                0,
                60_000_000_000,
                "extrinsic_error",
                0.5,
                "rotation_deg=1.0 0.0 -2.5;translation_m=0.01 0.0 0.0"
            ),
            (
                10_000_000_000,
                14_000_000_000,
                "occluder",
                1.0,
                "size_m=0.5 0.3 1.75;distance_m=1.5;span_m=4.0"
            ),
            (
                10_000_000_000,
                14_000_000_000,
                "occluder",
                1.0,
                "size_m=0.5 0.3 1.75;path_m=0.0 0.0 1.0 2.0"
            ),
            (
                20_000_000_000,
                22_000_000_000,
                "imu_dropout",
                1.0,
                "burst_s=0.1"
            ),
            (20_000_000_000, 21_000_000_000, "frame_drop", 0.5, ""),
            (
                30_000_000_000,
                40_000_000_000,
                "lighting",
                0.8,
                "mode=flicker;frequency_hz=5.0;light=1"
            ),
        ]
    );
    assert_eq!(records[5].parameter("light"), Some("1"));
}

#[test]
fn records_of_every_kind_round_trip_through_faults_csv() {
    let schedule = FaultSchedule {
        faults: vec![
            motion_blur(1.0, 2.0),
            lighting(LightingMode::Blackout, None, None),
            fault(
                3.0,
                4.0,
                0.3,
                FaultEffect::ImuDropout(ImuDropoutParams::default()),
            ),
            occluder(OccluderParams::default()),
            frame_drop(1.0, 2.0),
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::CameraImuTimeOffset(CameraImuTimeOffsetParams::default()),
            ),
            fault(
                0.0,
                DURATION_S,
                1.0,
                FaultEffect::ExtrinsicError(ExtrinsicErrorParams::default()),
            ),
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::ImuSaturation(ImuSaturationParams::default()),
            ),
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::ImuBiasJump(ImuBiasJumpParams::default()),
            ),
            fault(
                1.0,
                2.0,
                1.0,
                FaultEffect::ImageNoise(ImageNoiseParams::default()),
            ),
        ],
    };
    schedule.validate(DURATION_S, LIGHTS).expect("valid");
    let records = schedule.records();
    assert_eq!(records.len(), 10);
    let dir = tempfile::tempdir().expect("a scratch folder");
    let path = dir.path().join("faults.csv");
    muse_core::formats::faults::write_faults_csv(&path, &records).expect("writes");
    let read = muse_core::formats::faults::read_faults_csv(&path).expect("reads");
    assert_eq!(read, records);
}
