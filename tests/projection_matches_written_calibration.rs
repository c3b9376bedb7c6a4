//! The images of a generated dataset agree with the calibration written
//! beside them: a box corner of the scene lands where the camera model of
//! the written `sensor.yaml` (muse-core's `CameraModel`, the one the VIO
//! reads, with the written `T_BS`) and the written ground truth put it,
//! within 1 px in both eyes, and a surface at depth z shows the disparity
//! fx * b / z within 0.5 px.
//!
//! The box is a person standing still in front of the hovering vehicle (an
//! occluder fault walking a 2 mm path). Rendering the same flight without
//! it and differencing the images finds exactly its pixels: everything
//! else, sensor noise included, is identical, because the noise of a pixel
//! depends only on the seed, the frame and the pixel.

mod common;

use nalgebra::{Point3, Vector3};

use muse_core::data::GrayImage;
use muse_core::formats::camera_model::CameraModel;
use muse_core::formats::euroc::{EurocCamera, EurocPaths, read_camera_csv, read_groundtruth_csv};
use muse_core::formats::image::read_gray_png;
use muse_core::formats::yaml::{SensorDetails, read_sensor_yaml};
use muse_core::lie::SE3;
use muse_scenarios::generate::generate;
use muse_scenarios::scenario::Scenario;
use muse_sim::faults::FaultInjector;

const PERSON: &str = r#"
[[faults]]
kind = "occluder"
start_s = 0.0
end_s = 1.0
path_m = [[2.0, -0.001], [2.0, 0.001]]
"#;

fn hover(with_person: bool) -> Scenario {
    let mut scenario = common::scenario_with_cameras("hover");
    scenario.duration_s = 1.0;
    if with_person {
        let text =
            format!("name = \"hover\"\nduration_s = 1.0\n[trajectory]\nkind = \"hover\"\n{PERSON}");
        scenario.faults = Scenario::from_toml(&text, "person", None).unwrap().faults;
    }
    scenario
}

struct Eye {
    camera: CameraModel,
    body_from_cam: SE3,
    image: GrayImage,
}

/// Reads one eye's calibration and the image at `timestamp_ns`.
fn read_eye(paths: &EurocPaths, camera: EurocCamera, timestamp_ns: i64) -> Eye {
    let yaml = read_sensor_yaml(paths.camera_sensor_yaml(camera)).unwrap();
    let SensorDetails::Camera(calibration) = yaml.details else {
        panic!("{:?} is not a camera", camera)
    };
    assert!(
        calibration.distortion.is_none(),
        "the default rig is rectified"
    );
    let frames = read_camera_csv(paths.camera_csv(camera)).unwrap();
    let (_, file) = frames.iter().find(|(t, _)| *t == timestamp_ns).unwrap();
    Eye {
        camera: CameraModel::from_calibration(&calibration),
        body_from_cam: yaml.body_from_sensor,
        image: read_gray_png(paths.camera_image(camera, file)).unwrap(),
    }
}

/// Bounding box `[u_min, u_max, v_min, v_max]` of the pixels that differ.
fn changed_pixels(a: &GrayImage, b: &GrayImage) -> [f64; 4] {
    let mut bounds = [f64::MAX, f64::MIN, f64::MAX, f64::MIN];
    for (i, (p, q)) in a.pixels.iter().zip(&b.pixels).enumerate() {
        if p != q {
            let (u, v) = ((i % a.width as usize) as f64, (i / a.width as usize) as f64);
            bounds = [
                bounds[0].min(u),
                bounds[1].max(u),
                bounds[2].min(v),
                bounds[3].max(v),
            ];
        }
    }
    bounds
}

/// Sub-pixel disparity of the patch centred at (u, v) in `left`, found in
/// `right` along the same row by normalised cross-correlation and a
/// parabola through the best three shifts.
fn disparity(left: &GrayImage, right: &GrayImage, u: usize, v: usize, expected: f64) -> f64 {
    let half = 7i64;
    let at = |img: &GrayImage, x: i64, y: i64| {
        img.pixels[y as usize * img.width as usize + x as usize] as f64
    };
    let patch: Vec<f64> = (-half..=half)
        .flat_map(|dy| (-half..=half).map(move |dx| (dx, dy)))
        .map(|(dx, dy)| at(left, u as i64 + dx, v as i64 + dy))
        .collect();
    let ncc = |d: i64| {
        let other: Vec<f64> = (-half..=half)
            .flat_map(|dy| (-half..=half).map(move |dx| (dx, dy)))
            .map(|(dx, dy)| at(right, u as i64 - d + dx, v as i64 + dy))
            .collect();
        let (ma, mb) = (
            patch.iter().sum::<f64>() / patch.len() as f64,
            other.iter().sum::<f64>() / other.len() as f64,
        );
        let cov: f64 = patch
            .iter()
            .zip(&other)
            .map(|(a, b)| (a - ma) * (b - mb))
            .sum();
        let (va, vb): (f64, f64) = (
            patch.iter().map(|a| (a - ma).powi(2)).sum(),
            other.iter().map(|b| (b - mb).powi(2)).sum(),
        );
        cov / (va * vb).sqrt()
    };
    let centre = expected.round() as i64;
    let best = (centre - 4..=centre + 4)
        .max_by(|a, b| ncc(*a).total_cmp(&ncc(*b)))
        .unwrap();
    let (l, c, r) = (ncc(best - 1), ncc(best), ncc(best + 1));
    best as f64 + 0.5 * (l - r) / (l - 2.0 * c + r)
}

#[test]
fn a_box_lands_where_the_written_calibration_puts_it_in_both_eyes() {
    let dir = tempfile::tempdir().unwrap();
    let (plain, person) = (dir.path().join("plain"), dir.path().join("person"));
    generate(&hover(false), &plain, false, &mut |_| {}).unwrap();
    let scenario = hover(true);
    generate(&scenario, &person, false, &mut |_| {}).unwrap();

    let timestamp_ns = 500_000_000;
    let (plain, person) = (EurocPaths::new(&plain), EurocPaths::new(&person));
    let truth = read_groundtruth_csv(person.groundtruth_csv()).unwrap();
    let world_from_body = truth
        .iter()
        .find(|s| s.timestamp_ns == timestamp_ns)
        .unwrap()
        .world_from_body;

    // The person's box, as the fault injector places it.
    let (spec, motion) = scenario.build().unwrap();
    let injector = FaultInjector::new(
        &spec.faults,
        spec.seed,
        spec.duration_s,
        spec.lighting.lights.len(),
    )
    .unwrap();
    let body_from_cam0 = spec.camera.body_from_cam0();
    let planned =
        |t: i64| motion.planned_body_pose(t, spec.vehicle.half_height_m()) * body_from_cam0;
    let occluder = injector.occluders_at(timestamp_ns, planned).next().unwrap();
    let h = Vector3::from(occluder.half_extents_m);
    let corners: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            let sign = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
            occluder.world_from_body * Point3::new(sign(1) * h.x, sign(2) * h.y, sign(4) * h.z)
        })
        .collect();

    let mut eyes = Vec::new();
    for camera in [EurocCamera::Cam0, EurocCamera::Cam1] {
        let with = read_eye(&person, camera, timestamp_ns);
        let without = read_eye(&plain, camera, timestamp_ns);
        let (w, h) = (with.image.width as f64, with.image.height as f64);
        let cam_from_world = (world_from_body * with.body_from_cam).inverse();
        let projected: Vec<[f64; 2]> = corners
            .iter()
            .map(|c| {
                with.camera
                    .project_point(&(cam_from_world * c).coords)
                    .expect("the box is in front of the camera")
            })
            .collect();
        // The corners' bounding box, clipped to the image.
        let lowest = |axis: usize| projected.iter().map(|p| p[axis]).fold(f64::MAX, f64::min);
        let highest = |axis: usize| projected.iter().map(|p| p[axis]).fold(f64::MIN, f64::max);
        let predicted = [
            lowest(0).max(0.0),
            highest(0).min(w - 1.0),
            lowest(1).max(0.0),
            highest(1).min(h - 1.0),
        ];
        let found = changed_pixels(&with.image, &without.image);
        println!("{camera:?}: box predicted at {predicted:.2?}, found at {found:?}");
        for k in 0..4 {
            assert!(
                (predicted[k] - found[k]).abs() <= 1.0,
                "{camera:?} bound {k}: predicted {} found {}",
                predicted[k],
                found[k]
            );
        }
        eyes.push(with);
    }

    // Disparity on the person's front face where cam0's optical axis meets it.
    let cam0_from_world = (world_from_body * eyes[0].body_from_cam).inverse();
    let depth = corners
        .iter()
        .map(|c| (cam0_from_world * c).z)
        .fold(f64::MAX, f64::min);
    let CameraModel { fx, cx, cy, .. } = eyes[0].camera;
    let baseline = (eyes[0].body_from_cam.inverse() * eyes[1].body_from_cam)
        .translation
        .vector
        .norm();
    let expected = fx * baseline / depth;
    let measured = disparity(
        &eyes[0].image,
        &eyes[1].image,
        cx.round() as usize,
        cy.round() as usize,
        expected,
    );
    println!(
        "disparity at depth {depth:.3} m: measured {measured:.3} px, fx b / z = {expected:.3} px"
    );
    assert!(
        (measured - expected).abs() < 0.5,
        "disparity {measured} vs {expected}"
    );
}
