//! The occluder fault: a person walks through the camera's view during the
//! fault's window, and only then.

mod common;

use common::Camera;
use muse_core::lie::SE3;

fn hover(_t_ns: i64) -> SE3 {
    SE3::translation(0.0, 0.0, 1.5)
}

#[test]
fn the_person_appears_while_crossing_the_view_and_not_otherwise() {
    let faults = "[[faults]]\nkind = \"occluder\"\nstart_s = 1.0\nend_s = 3.0\n";
    let mut clean = Camera::new("", 4.0);
    let mut faulted = Camera::new(faults, 4.0);
    clean.fly(4_000_000_000, hover);
    faulted.fly(4_000_000_000, hover);
    let mut covered_at = Vec::new();
    for index in 0..80u64 {
        let t_ns = index as i64 * 50_000_000;
        let (a, b) = (
            clean.frame(index, t_ns, &hover),
            faulted.frame(index, t_ns, &hover),
        );
        let changed = a
            .left
            .pixels
            .iter()
            .zip(&b.left.pixels)
            .filter(|(p, q)| p != q)
            .count();
        let fraction = changed as f64 / a.left.pixels.len() as f64;
        let in_window = (1_000_000_000..3_000_000_000).contains(&t_ns);
        if !in_window {
            assert_eq!(changed, 0, "frame at {t_ns} ns changed outside the window");
        }
        if fraction > 0.0 {
            covered_at.push((t_ns, fraction));
        }
    }
    println!("frames with the person: {covered_at:?}");
    assert!(
        covered_at.len() >= 5,
        "the person should be in view for a while"
    );
    let middle = covered_at
        .iter()
        .find(|(t, _)| *t == 2_000_000_000)
        .expect("in view at mid-window");
    assert!(
        middle.1 > 0.05,
        "crossing the optical axis at mid-window covers a good part of the view: {}",
        middle.1
    );
}
