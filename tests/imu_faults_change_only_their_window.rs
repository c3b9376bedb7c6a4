//! IMU faults act inside their window and nowhere else: a dropout removes
//! the samples inside it and leaves every other sample bit-identical to a
//! run without the fault (same seed); a bias jump shows in the samples and
//! in the ground-truth biases; saturation clips.

mod common;

use muse_scenarios::scenario::Scenario;
use muse_sim::flight::Recording;

fn fly_with(faults: &str) -> Recording {
    let mut scenario = common::scenario("circle");
    scenario.duration_s = 10.0;
    if !faults.is_empty() {
        let text =
            format!("name = \"f\"\nduration_s = 10.0\n[trajectory]\nkind = \"hover\"\n{faults}");
        scenario.faults = Scenario::from_toml(&text, "faults", None).unwrap().faults;
    }
    common::fly_in_memory(&scenario)
}

const WINDOW_NS: std::ops::Range<i64> = 4_000_000_000..6_000_000_000;

#[test]
fn a_dropout_removes_exactly_its_window() {
    let clean = fly_with("");
    let faulted = fly_with("[[faults]]\nkind = \"imu_dropout\"\nstart_s = 4.0\nend_s = 6.0\n");
    assert_eq!(clean.imu.len(), 2000);
    assert!(
        faulted
            .imu
            .iter()
            .all(|s| !WINDOW_NS.contains(&s.timestamp_ns))
    );
    let kept: Vec<_> = clean
        .imu
        .iter()
        .filter(|s| !WINDOW_NS.contains(&s.timestamp_ns))
        .copied()
        .collect();
    assert_eq!(
        faulted.imu, kept,
        "samples outside the window must be identical"
    );
    assert_eq!(faulted.imu.len(), 1600);
    assert_eq!(
        faulted.groundtruth, clean.groundtruth,
        "the ground truth does not depend on the IMU"
    );
}

#[test]
fn burst_dropouts_lose_about_the_stated_fraction_in_bursts() {
    let clean = fly_with("");
    let faulted = fly_with(
        "[[faults]]\nkind = \"imu_dropout\"\nstart_s = 2.0\nend_s = 8.0\nintensity = 0.5\nburst_s = 0.2\n",
    );
    let lost = clean.imu.len() - faulted.imu.len();
    let in_window = clean
        .imu
        .iter()
        .filter(|s| (2_000_000_000..8_000_000_000).contains(&s.timestamp_ns))
        .count();
    let fraction = lost as f64 / in_window as f64;
    println!("lost {lost} of {in_window} samples in the window ({fraction:.2})");
    assert!((0.2..0.8).contains(&fraction), "{fraction}");
    assert_eq!(lost % 40, 0, "whole 0.2 s bursts of 40 samples are lost");
}

#[test]
fn a_bias_jump_shows_in_the_samples_and_the_ground_truth() {
    let clean = fly_with("");
    let faulted = fly_with(
        "[[faults]]\nkind = \"imu_bias_jump\"\nstart_s = 4.0\nend_s = 6.0\ngyro_rad_s = [0.01, 0.0, 0.0]\naccel_m_s2 = [0.0, 0.2, 0.0]\n",
    );
    for ((a, b), (ga, gb)) in clean
        .imu
        .iter()
        .zip(&faulted.imu)
        .zip(clean.groundtruth.iter().zip(&faulted.groundtruth))
    {
        let (dg, da) = (b.gyro - a.gyro, b.accel - a.accel);
        let (bias_g, bias_a) = (gb.gyro_bias - ga.gyro_bias, gb.accel_bias - ga.accel_bias);
        if WINDOW_NS.contains(&a.timestamp_ns) {
            assert!(
                (dg.x - 0.01).abs() < 1e-12 && (da.y - 0.2).abs() < 1e-12,
                "{dg} {da}"
            );
            assert!((bias_g.x - 0.01).abs() < 1e-12 && (bias_a.y - 0.2).abs() < 1e-12);
        } else {
            assert_eq!(
                (dg.norm(), da.norm(), bias_g.norm(), bias_a.norm()),
                (0.0, 0.0, 0.0, 0.0)
            );
        }
    }
}

#[test]
fn saturation_clips_the_samples_in_its_window() {
    let faulted = fly_with(
        "[[faults]]\nkind = \"imu_saturation\"\nstart_s = 4.0\nend_s = 6.0\naccel_range_m_s2 = 9.0\ngyro_range_rad_s = 0.5\n",
    );
    let inside: Vec<_> = faulted
        .imu
        .iter()
        .filter(|s| WINDOW_NS.contains(&s.timestamp_ns))
        .collect();
    assert!(!inside.is_empty());
    assert!(
        inside
            .iter()
            .all(|s| s.accel.amax() <= 9.0 && s.gyro.amax() <= 0.5)
    );
    assert!(
        inside.iter().any(|s| s.accel.amax() == 9.0),
        "gravity alone exceeds 9 m/s^2 on z"
    );
    assert!(
        faulted
            .imu
            .iter()
            .any(|s| !WINDOW_NS.contains(&s.timestamp_ns) && s.accel.amax() > 9.0)
    );
}
