//! Lighting faults change what the camera sees as scheduled: the mean
//! image intensity follows the step, ramp and flicker gains within 5 %, and
//! a blackout gives images that are dark, but whole and finite.

mod common;

use common::{Camera, mean_intensity};
use muse_core::lie::SE3;

const S: i64 = 1_000_000_000;

/// The vehicle hovering in the middle of the room, looking along +x at
/// the lit wall.
fn hover(_t_ns: i64) -> SE3 {
    SE3::translation(0.0, 0.0, 1.5)
}

/// Mean intensity of the left image of frame `index` at `t_ns`.
fn mean_at(camera: &mut Camera, index: u64, t_ns: i64) -> f64 {
    mean_intensity(&camera.frame(index, t_ns, &hover).left)
}

/// Checks, at each time, that the faulted mean over the clean mean (same
/// frame, same noise) is the scheduled gain within 5 %.
fn assert_follows(faults: &str, gain: impl Fn(f64) -> f64, times_s: &[f64]) {
    let mut clean = Camera::new("", 10.0);
    let mut faulted = Camera::new(faults, 10.0);
    clean.fly(10 * S, hover);
    faulted.fly(10 * S, hover);
    assert!(!times_s.is_empty());
    for (index, &t) in times_s.iter().enumerate() {
        let t_ns = (t * 1e9) as i64;
        let (reference, measured) = (
            mean_at(&mut clean, index as u64, t_ns),
            mean_at(&mut faulted, index as u64, t_ns),
        );
        let expected = gain(t);
        let ratio = measured / reference;
        println!(
            "t = {t:.3} s: gain {expected:.3}, intensity ratio {ratio:.3} ({measured:.1} / {reference:.1} DN)"
        );
        assert!(
            reference > 40.0,
            "the clean image must be well exposed ({reference} DN)"
        );
        assert!(
            (ratio - expected).abs() <= 0.05 * expected.max(0.2),
            "t = {t}: ratio {ratio} vs gain {expected}"
        );
    }
}

#[test]
fn a_step_dims_the_images_for_its_window_only() {
    let faults = "[[faults]]\nkind = \"lighting\"\nstart_s = 2.0\nend_s = 4.0\nintensity = 0.6\nmode = \"step\"\n";
    let gain = |t: f64| if (2.0..4.0).contains(&t) { 0.4 } else { 1.0 };
    assert_follows(faults, gain, &[1.0, 1.95, 2.05, 3.0, 3.95, 4.05, 6.0]);
}

#[test]
fn a_ramp_dims_the_images_linearly() {
    let faults = "[[faults]]\nkind = \"lighting\"\nstart_s = 2.0\nend_s = 6.0\nintensity = 0.8\nmode = \"ramp\"\n";
    let gain = |t: f64| {
        if (2.0..6.0).contains(&t) {
            1.0 - 0.8 * (t - 2.0) / 4.0
        } else {
            1.0
        }
    };
    assert_follows(faults, gain, &[1.0, 2.5, 3.5, 4.5, 5.5, 6.5]);
}

#[test]
fn a_flicker_modulates_the_images_at_its_frequency() {
    let faults = "[[faults]]\nkind = \"lighting\"\nstart_s = 2.0\nend_s = 4.0\nintensity = 0.5\nmode = \"flicker\"\nfrequency_hz = 2.0\n";
    let gain = |t: f64| {
        if (2.0..4.0).contains(&t) {
            1.0 - 0.5 * (1.0 - (std::f64::consts::TAU * 2.0 * (t - 2.0)).cos()) / 2.0
        } else {
            1.0
        }
    };
    assert_follows(
        faults,
        gain,
        &[1.0, 2.05, 2.125, 2.25, 2.375, 2.5, 3.25, 4.5],
    );
}

#[test]
fn a_blackout_gives_dark_but_whole_images() {
    let mut camera = Camera::new(
        "[[faults]]\nkind = \"lighting\"\nstart_s = 1.0\nend_s = 2.0\nmode = \"blackout\"\n",
        3.0,
    );
    camera.fly(3 * S, hover);
    let frame = camera.frame(30, 1_500_000_000, &hover);
    for image in [&frame.left, &frame.right] {
        assert_eq!(image.pixels.len(), (image.width * image.height) as usize);
        assert!(image.width == 376 && image.height == 240);
        let mean = mean_intensity(image);
        println!("blackout mean intensity {mean:.3} DN");
        assert!(mean < 1.0, "a blackout should be dark: {mean} DN");
    }
    let after = camera.frame(50, 2_500_000_000, &hover);
    assert!(
        mean_intensity(&after.left) > 40.0,
        "the lights come back after the window"
    );
}
