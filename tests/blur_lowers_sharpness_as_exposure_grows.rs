//! Motion blur is physical: at a fixed motion (the vehicle turning at
//! 1 rad/s in the middle of the room), sharpness (variance of the
//! Laplacian) falls monotonically as the motion-blur fault lengthens the
//! exposure; with the vehicle at rest, a long exposure changes nothing
//! (auto exposure keeps the signal, and the noise depends only on the
//! frame).

mod common;

use nalgebra::{UnitQuaternion, Vector3};

use common::{Camera, laplacian_variance};
use muse_core::lie::SE3;

const FRAME_NS: i64 = 1_000_000_000;

fn blur(exposure_ms: f64) -> String {
    // The camera's nominal exposure is 4 ms; intensity scales towards 40 ms.
    let intensity = (exposure_ms - 4.0) / 36.0;
    format!(
        "[[faults]]\nkind = \"motion_blur\"\nstart_s = 0.5\nend_s = 1.5\nintensity = {intensity}\nmax_exposure_ms = 40.0\n"
    )
}

fn turning(t_ns: i64) -> SE3 {
    let yaw = 1.0 * t_ns as f64 * 1e-9;
    SE3::from_parts(
        Vector3::new(0.0, 0.0, 1.5).into(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

fn at_rest(_t_ns: i64) -> SE3 {
    SE3::translation(0.0, 0.0, 1.5)
}

#[test]
fn sharpness_falls_monotonically_with_exposure_at_fixed_motion() {
    let mut previous: Option<(f64, f64)> = None;
    for exposure_ms in [4.0, 8.0, 16.0, 32.0] {
        let mut camera = Camera::new(&blur(exposure_ms), 2.0);
        camera.fly(2 * FRAME_NS, turning);
        let frame = camera.frame(20, FRAME_NS, &turning);
        let sharpness = laplacian_variance(&frame.left);
        println!(
            "exposure {exposure_ms} ms: {} sub-frames, Laplacian variance {sharpness:.1}",
            frame.subframes
        );
        assert!((frame.exposure_ms - exposure_ms).abs() < 1e-9);
        if let Some((shorter, sharper)) = previous {
            assert!(
                sharpness < sharper,
                "{exposure_ms} ms ({sharpness}) is not blurrier than {shorter} ms ({sharper})"
            );
        }
        previous = Some((exposure_ms, sharpness));
    }
}

#[test]
fn a_long_exposure_at_rest_changes_nothing() {
    let mut short = Camera::new("", 2.0);
    short.fly(2 * FRAME_NS, at_rest);
    let mut long = Camera::new(&blur(40.0), 2.0);
    long.fly(2 * FRAME_NS, at_rest);
    let (a, b) = (
        short.frame(20, FRAME_NS, &at_rest),
        long.frame(20, FRAME_NS, &at_rest),
    );
    assert_eq!(b.exposure_ms, 40.0);
    assert_eq!(b.subframes, 1, "nothing moves, so nothing is blurred");
    assert_eq!(a.left, b.left);
    assert_eq!(a.right, b.right);
}
