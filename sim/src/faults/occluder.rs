//! The walking body of an `occluder` fault.

use nalgebra::{Rotation3, UnitQuaternion, Vector2, Vector3};

use super::kinds::OccluderParams;
use muse_core::lie::SE3;

/// A horizontal direction shorter than this is taken as none (a camera
/// looking straight up or down has no horizontal viewing direction).
const MIN_HORIZONTAL: f64 = 1e-6;

/// A box standing on the floor (z = 0) of the arena at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occluder {
    /// Pose of the box's centre in the world: body x across the shoulders,
    /// y the walking direction, z up; the centre sits half the box's height
    /// above the floor.
    pub world_from_body: SE3,
    /// Half the box's width, depth and height (body x, y, z), m.
    pub half_extents_m: [f64; 3],
}

/// Where the walk of `params` is at `t_ns` in the window `[start_ns,
/// end_ns)`: along `path_m`, or across the view of the camera posed at
/// `world_from_camera_mid` at mid-window. `None` outside the window, at
/// intensity 0, or for a path with no length.
pub(super) fn walk(
    params: &OccluderParams,
    intensity: f64,
    (start_ns, end_ns): (i64, i64),
    t_ns: i64,
    world_from_camera_mid: &SE3,
) -> Option<Occluder> {
    if !(start_ns..end_ns).contains(&t_ns) || intensity <= 0.0 {
        return None;
    }
    let fraction = (t_ns - start_ns) as f64 / (end_ns - start_ns) as f64;
    let (position, direction) = match &params.path_m {
        Some(path) => along_path(path, fraction)?,
        None => across_view(
            world_from_camera_mid,
            params.distance_m(),
            params.span_m(),
            fraction,
        )?,
    };
    let half_extents_m = params.size_m.map(|size| 0.5 * size * intensity);
    let y = Vector3::new(direction.x, direction.y, 0.0);
    let z = Vector3::z();
    let rotation = Rotation3::from_basis_unchecked(&[y.cross(&z), y, z]);
    Some(Occluder {
        world_from_body: SE3::from_parts(
            Vector3::new(position.x, position.y, half_extents_m[2]).into(),
            UnitQuaternion::from_rotation_matrix(&rotation),
        ),
        half_extents_m,
    })
}

/// Position and unit walking direction a `fraction` of the way along the
/// polyline `path` (by length).
fn along_path(path: &[[f64; 2]], fraction: f64) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let segments = || {
        path.windows(2)
            .map(|pair| (Vector2::from(pair[0]), Vector2::from(pair[1])))
    };
    let total_m: f64 = segments().map(|(a, b)| (b - a).norm()).sum();
    let mut remaining_m = fraction * total_m;
    let mut last = None;
    for (a, b) in segments() {
        let length_m = (b - a).norm();
        if length_m <= 0.0 {
            continue;
        }
        let direction = (b - a) / length_m;
        if remaining_m <= length_m {
            return Some((a + direction * remaining_m, direction));
        }
        remaining_m -= length_m;
        last = Some((b, direction));
    }
    last
}

/// Position and unit walking direction on the straight walk of `span_m`
/// that crosses, at its middle, the point `distance_m` ahead of the camera
/// along its horizontal viewing direction, walking from the image's left to
/// its right.
fn across_view(
    world_from_camera: &SE3,
    distance_m: f64,
    span_m: f64,
    fraction: f64,
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let horizontal = |v: Vector3<f64>| {
        let h = Vector2::new(v.x, v.y);
        (h.norm() > MIN_HORIZONTAL).then(|| h.normalize())
    };
    let rotation = world_from_camera.rotation;
    // Looking straight up or down, the image's up direction (-y) stands in
    // for the viewing direction.
    let forward =
        horizontal(rotation * Vector3::z()).or_else(|| horizontal(rotation * -Vector3::y()))?;
    // forward x up, so that the walk runs left to right in the image.
    let right = Vector2::new(forward.y, -forward.x);
    let camera = world_from_camera.translation.vector;
    let crossing = Vector2::new(camera.x, camera.y) + forward * distance_m;
    Some((crossing + right * (span_m * (fraction - 0.5)), right))
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Point3};

    use super::super::{Fault, FaultEffect};
    use super::*;

    /// A level camera at `position` looking along world heading `yaw`
    /// (camera z forward, x right, y down).
    fn level_camera(position: Vector3<f64>, yaw: f64) -> SE3 {
        let forward = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
        let right = forward.cross(&Vector3::z());
        let down = -Vector3::z();
        let rotation =
            Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
        SE3::from_parts(
            position.into(),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )
    }

    fn occluder_fault(intensity: f64, params: OccluderParams) -> Fault {
        Fault {
            start_s: 10.0,
            end_s: 14.0,
            intensity,
            effect: FaultEffect::Occluder(params),
        }
    }

    #[test]
    fn automatic_walk_crosses_the_optical_axis_at_distance_at_mid_window() {
        let cases = [0.0, 0.5, 2.0, -2.8];
        assert!(cases.len() >= 3);
        for yaw in cases {
            // At half the body's height, the centre meets the axis itself.
            let camera = level_camera(Vector3::new(1.0, -0.5, 0.875), yaw);
            let fault = occluder_fault(1.0, OccluderParams::default());
            let mid = fault
                .occluder_at(fault.mid_ns(), &camera)
                .expect("in the window");
            let centre = mid.world_from_body.translation.vector;
            let in_camera = camera.inverse() * Point3::from(centre);
            assert!(
                in_camera.x.abs() < 1e-9 && in_camera.y.abs() < 1e-9,
                "{in_camera}"
            );
            assert!((in_camera.z - 1.5).abs() < 1e-9, "{in_camera}");
            assert_eq!(mid.half_extents_m, [0.25, 0.15, 0.875]);
            // It walks across the image, left to right, over span_m.
            let at = |t_s: f64| {
                let t_ns = (t_s * 1e9) as i64;
                let o = fault.occluder_at(t_ns, &camera).expect("in the window");
                camera.inverse() * Point3::from(o.world_from_body.translation.vector)
            };
            let (early, late) = (at(10.0), at(13.999));
            assert!((early.x + 2.0).abs() < 1e-9, "{early}");
            assert!((late.x - 2.0).abs() < 1e-2, "{late}");
            assert!((early.z - 1.5).abs() < 1e-9 && (late.z - 1.5).abs() < 1e-9);
            // Its y axis is the walking direction, z stays up.
            let rotation = mid.world_from_body.rotation;
            let walking_in_camera = camera.rotation.inverse() * (rotation * Vector3::y());
            assert!((walking_in_camera - Vector3::x()).norm() < 1e-9);
            assert!((rotation * Vector3::z() - Vector3::z()).norm() < 1e-12);
        }
    }

    #[test]
    fn occluder_is_absent_outside_its_window_and_at_zero_intensity() {
        let camera = level_camera(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let fault = occluder_fault(1.0, OccluderParams::default());
        assert!(fault.occluder_at(9_999_999_999, &camera).is_none());
        assert!(fault.occluder_at(14_000_000_000, &camera).is_none());
        assert!(fault.occluder_at(10_000_000_000, &camera).is_some());
        let invisible = occluder_fault(0.0, OccluderParams::default());
        assert!(invisible.occluder_at(fault.mid_ns(), &camera).is_none());
    }

    #[test]
    fn intensity_scales_the_body_and_it_stands_on_the_floor() {
        let camera = level_camera(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let fault = occluder_fault(0.5, OccluderParams::default());
        let o = fault
            .occluder_at(fault.mid_ns(), &camera)
            .expect("in the window");
        assert_eq!(o.half_extents_m, [0.125, 0.075, 0.4375]);
        assert_eq!(o.world_from_body.translation.vector.z, 0.4375);
    }

    #[test]
    fn explicit_path_is_walked_at_constant_speed_by_length() {
        // An L: 3 m along x, then 1 m along y; 4 s window, so 1 m/s.
        let params = OccluderParams {
            path_m: Some(vec![[0.0, 0.0], [3.0, 0.0], [3.0, 1.0]]),
            ..OccluderParams::default()
        };
        let fault = occluder_fault(1.0, params);
        let camera = SE3::identity();
        let expected = [
            (10.0, [0.0, 0.0], [1.0, 0.0]),
            (11.5, [1.5, 0.0], [1.0, 0.0]),
            (13.5, [3.0, 0.5], [0.0, 1.0]),
        ];
        for (t_s, [x, y], [dx, dy]) in expected {
            let o = fault
                .occluder_at((t_s * 1e9) as i64, &camera)
                .expect("in the window");
            let p = o.world_from_body.translation.vector;
            assert!((p - Vector3::new(x, y, 0.875)).norm() < 1e-12, "{t_s}: {p}");
            let walking = o.world_from_body.rotation * Vector3::y();
            assert!(
                (walking - Vector3::new(dx, dy, 0.0)).norm() < 1e-12,
                "{t_s}"
            );
        }
    }

    #[test]
    fn camera_looking_straight_down_walks_across_its_image_up_direction() {
        // Camera z = world -z, camera -y (image up) = world +x.
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
        ]));
        let camera = SE3::from_parts(
            Vector3::new(0.0, 0.0, 2.0).into(),
            UnitQuaternion::from_rotation_matrix(&rotation),
        );
        let fault = occluder_fault(1.0, OccluderParams::default());
        let o = fault
            .occluder_at(fault.mid_ns(), &camera)
            .expect("in the window");
        let p = o.world_from_body.translation.vector;
        assert!((p - Vector3::new(1.5, 0.0, 0.875)).norm() < 1e-9, "{p}");
    }
}
