//! Behaviour of the renderer on llvmpipe (or whatever adapter is found):
//! geometry against the pinhole model, lighting against its closed form,
//! blur, determinism, dynamic boxes, texture richness, input checks.

use std::sync::{LazyLock, Mutex, MutexGuard};

use muse_core::lie::SE3;
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

use super::scene::{box_quads, build_scene};
use super::texture::{Atlas, MIP_LEVELS};
use super::view::world_from_camera_looking;
use super::*;
use crate::dynamics::arena::{Arena, ArenaSpec};

/// Where the silhouette tests put their box and probe light, world m.
const PROBE_M: [f64; 3] = [1.2, 0.0, 1.4];
/// Index of the probe light in [`test_lighting`].
const PROBE: usize = 4;

fn default_arena() -> Arena {
    Arena::new(ArenaSpec::default()).expect("the default arena is valid")
}

/// The default ceiling grid (lights 0 to 3) plus a probe light (4) at
/// [`PROBE_M`].
fn test_lighting() -> LightingSpec {
    let mut lighting = LightingSpec::default();
    assert_eq!(lighting.lights.len(), PROBE);
    lighting.lights.push(PointLight {
        position_m: PROBE_M,
        intensity: 2.0,
    });
    lighting
}

/// One renderer of the default arena with [`test_lighting`], shared by the
/// tests (device creation and texture painting take a while).
fn shared() -> MutexGuard<'static, Renderer> {
    static RENDERER: LazyLock<Mutex<Renderer>> = LazyLock::new(|| {
        Mutex::new(
            Renderer::new(&default_arena(), &test_lighting(), 7)
                .expect("a wgpu adapter (llvmpipe) is available"),
        )
    });
    RENDERER
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Gains with only the listed lights on (gain 1) and the given ambient.
fn only(ambient: f64, lights_on: &[usize]) -> LightGains {
    let mut gains = LightGains {
        ambient,
        lights: vec![0.0; PROBE + 1],
    };
    for &i in lights_on {
        gains.lights[i] = 1.0;
    }
    gains
}

fn camera(width: u32, height: u32, f: f64) -> PinholeCamera {
    PinholeCamera {
        width,
        height,
        fx: f,
        fy: f,
        cx: 0.5 * f64::from(width) - 0.5 + 3.25,
        cy: 0.5 * f64::from(height) - 0.5 - 2.5,
    }
}

fn render_one(
    renderer: &mut Renderer,
    camera: PinholeCamera,
    poses: &[SE3],
    gains: &LightGains,
    dynamic: &[DynamicBox],
) -> RadianceImage {
    let mut images = renderer
        .render(
            &[View {
                camera,
                world_from_camera: poses,
            }],
            gains,
            dynamic,
        )
        .expect("render");
    images.remove(0)
}

/// The box of the silhouette tests: centred on the probe light, rolled by
/// 0.1 rad about world x so that its edges are slanted in the image.
fn probe_box() -> DynamicBox {
    DynamicBox {
        world_from_box: SE3::from_parts(
            Translation3::new(PROBE_M[0], PROBE_M[1], PROBE_M[2]),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.1),
        ),
        half_extents_m: [0.2, 0.3, 0.4],
    }
}

/// Camera 2.7 m in front of the probe box, looking at it along +x: its
/// front face (x = 1.0 m) is at depth 2.5 m.
fn facing_probe_box() -> SE3 {
    world_from_camera_looking(Point3::new(-1.5, 0.0, PROBE_M[2]), Vector3::x())
}

/// Pixel of a world point seen by `camera` at `world_from_camera`.
fn pixel_of(camera: &PinholeCamera, world_from_camera: &SE3, p: &Point3<f64>) -> [f64; 2] {
    let in_camera = world_from_camera.inverse_transform_point(p);
    camera
        .project(&in_camera.coords)
        .expect("in front of the camera")
}

/// Least-squares line `x = a + b t` through `(t, x)` samples.
fn fit_line(samples: &[(f64, f64)]) -> (f64, f64) {
    assert!(samples.len() >= 10, "only {} edge samples", samples.len());
    let n = samples.len() as f64;
    let (st, sx) = samples
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, x)| (a + t, b + x));
    let (mt, mx) = (st / n, sx / n);
    let (stt, stx) = samples.iter().fold((0.0, 0.0), |(a, b), (t, x)| {
        (a + (t - mt).powi(2), b + (t - mt) * (x - mx))
    });
    let b = stx / stt;
    (mx - b * mt, b)
}

/// Sub-pixel position of the silhouette edge (pixels of radiance exactly 0,
/// the probe box lit from inside) entered from the low side along each row
/// (`along_rows`) or column, for lines `t` in `lines` and a search window
/// `around(t) +- 8` px: the first dark pixel's centre minus half a pixel.
fn edge_samples(
    image: &RadianceImage,
    lines: std::ops::Range<u32>,
    around: impl Fn(f64) -> f64,
    along_rows: bool,
) -> Vec<(f64, f64)> {
    lines
        .filter_map(|t| {
            let centre = around(f64::from(t)).round() as i64;
            (centre - 8..=centre + 8).find_map(|x| {
                let (u, v) = if along_rows {
                    (x, i64::from(t))
                } else {
                    (i64::from(t), x)
                };
                let inside =
                    u >= 0 && v >= 0 && (u as u32) < image.width && (v as u32) < image.height;
                (inside && image.at(u as u32, v as u32) == 0.0)
                    .then_some((f64::from(t), x as f64 - 0.5))
            })
        })
        .collect()
}

/// Corners of the probe box's front face, in the order of
/// [`DynamicBox::corners_in_world`] with x = -hx.
fn front_corners() -> [Point3<f64>; 4] {
    let corners = probe_box().corners_in_world();
    [corners[0], corners[2], corners[4], corners[6]]
}

#[test]
fn no_adapter_error_names_the_packages_to_install() {
    let message = RenderError::NoAdapter.to_string();
    assert_eq!(
        message,
        "no GPU or software Vulkan/GL adapter found: on Debian install mesa-vulkan-drivers and libvulkan1 (llvmpipe)"
    );
}

#[test]
fn projection_matrix_agrees_with_the_pinhole_model() {
    let camera = camera(376, 240, 230.0);
    let clip_from_camera = camera.clip_from_camera();
    let points = [
        Vector3::new(0.3, -0.2, 2.0),
        Vector3::new(-1.0, 0.5, 0.7),
        Vector3::new(0.01, 0.02, NEAR_M),
        Vector3::new(4.0, -3.0, FAR_M),
    ];
    assert!(!points.is_empty());
    for p in points {
        let clip = clip_from_camera * p.push(1.0);
        let ndc = clip.xyz() / clip.w;
        let [u, v] = camera.project(&p).expect("in front");
        // WebGPU framebuffer: x = (ndc.x + 1) / 2 * width, pixel centres at
        // +0.5, which OpenCV puts at integers.
        let u_fb = (ndc.x + 1.0) / 2.0 * f64::from(camera.width) - 0.5;
        let v_fb = (1.0 - ndc.y) / 2.0 * f64::from(camera.height) - 0.5;
        assert!(
            (u_fb - u).abs() < 1e-9 && (v_fb - v).abs() < 1e-9,
            "{p:?}: {u_fb} {v_fb} vs {u} {v}"
        );
        assert!((0.0..=1.0).contains(&ndc.z), "depth {} out of range", ndc.z);
    }
    let depth = |z: f64| {
        let clip = clip_from_camera * Vector3::new(0.0, 0.0, z).push(1.0);
        clip.z / clip.w
    };
    assert!((depth(NEAR_M) - 1.0).abs() < 1e-12 && depth(FAR_M).abs() < 1e-12);
    assert!(depth(1.0) > depth(1.001), "reversed z: nearer is larger");
}

#[test]
fn box_corner_lands_where_the_pinhole_model_puts_it() {
    let camera = camera(376, 240, 230.0);
    let pose = facing_probe_box();
    let image = render_one(
        &mut shared(),
        camera,
        &[pose],
        &only(0.0, &[PROBE]),
        &[probe_box()],
    );
    let corners = front_corners().map(|c| pixel_of(&camera, &pose, &c));
    // Top-left corner: smallest u + v; its neighbours along the left edge
    // (next smallest u) and along the top edge (next smallest v).
    let top_left = *corners
        .iter()
        .min_by(|a, b| (a[0] + a[1]).total_cmp(&(b[0] + b[1])))
        .expect("four corners");
    let others: Vec<[f64; 2]> = corners.iter().copied().filter(|c| *c != top_left).collect();
    let bottom_left = *others
        .iter()
        .min_by(|a, b| a[0].total_cmp(&b[0]))
        .expect("three corners");
    let top_right = *others
        .iter()
        .min_by(|a, b| a[1].total_cmp(&b[1]))
        .expect("three corners");

    // Left edge: u as a function of v over its middle 60 %.
    let (v0, v1) = (top_left[1], bottom_left[1]);
    let slope = (bottom_left[0] - top_left[0]) / (v1 - v0);
    let rows = (v0 + 0.2 * (v1 - v0)).ceil() as u32..(v0 + 0.8 * (v1 - v0)).floor() as u32;
    let left = fit_line(&edge_samples(
        &image,
        rows,
        |v| top_left[0] + slope * (v - v0),
        true,
    ));
    // Top edge: v as a function of u.
    let (u0, u1) = (top_left[0], top_right[0]);
    let slope = (top_right[1] - top_left[1]) / (u1 - u0);
    let columns = (u0 + 0.2 * (u1 - u0)).ceil() as u32..(u0 + 0.8 * (u1 - u0)).floor() as u32;
    let top = fit_line(&edge_samples(
        &image,
        columns,
        |u| top_left[1] + slope * (u - u0),
        false,
    ));

    // Intersection of u = a1 + b1 v and v = a2 + b2 u.
    let v = (top.0 + top.1 * left.0) / (1.0 - top.1 * left.1);
    let u = left.0 + left.1 * v;
    let error = ((u - top_left[0]).powi(2) + (v - top_left[1]).powi(2)).sqrt();
    assert!(
        error < 1.0,
        "corner found at ({u:.3}, {v:.3}), the pinhole model puts it at ({:.3}, {:.3}): {error:.3} px",
        top_left[0],
        top_left[1]
    );
}

#[test]
fn stereo_pair_shows_disparity_fx_baseline_over_depth() {
    const BASELINE_M: f64 = 0.11;
    let camera = camera(376, 240, 230.0);
    let left_pose = facing_probe_box();
    let right_pose = left_pose * Translation3::new(BASELINE_M, 0.0, 0.0);
    let images = shared()
        .render(
            &[
                View {
                    camera,
                    world_from_camera: &[left_pose],
                },
                View {
                    camera,
                    world_from_camera: &[right_pose],
                },
            ],
            &only(0.0, &[PROBE]),
            &[probe_box()],
        )
        .expect("render");
    let depth_m = 2.5;
    let expected = camera.fx * BASELINE_M / depth_m;
    // Left edge of the front face in each eye, fitted over the same rows.
    let edge_at = |image: &RadianceImage, pose: &SE3| {
        let corners = front_corners().map(|c| pixel_of(&camera, pose, &c));
        let mut by_u = corners;
        by_u.sort_by(|a, b| a[0].total_cmp(&b[0]));
        let (a, b) = if by_u[0][1] < by_u[1][1] {
            (by_u[0], by_u[1])
        } else {
            (by_u[1], by_u[0])
        };
        let slope = (b[0] - a[0]) / (b[1] - a[1]);
        let rows =
            (a[1] + 0.2 * (b[1] - a[1])).ceil() as u32..(a[1] + 0.8 * (b[1] - a[1])).floor() as u32;
        let line = fit_line(&edge_samples(
            image,
            rows,
            |v| a[0] + slope * (v - a[1]),
            true,
        ));
        let v_mid = 0.5 * (a[1] + b[1]);
        (line.0 + line.1 * v_mid, v_mid)
    };
    let (u_left, v_left) = edge_at(&images[0], &left_pose);
    let (u_right, v_right) = edge_at(&images[1], &right_pose);
    assert!((v_left - v_right).abs() < 1e-9, "rectified pair: same rows");
    let disparity = u_left - u_right;
    assert!(
        (disparity - expected).abs() < 0.5,
        "disparity {disparity:.3} px, fx b / z = {expected:.3} px"
    );
}

#[test]
fn doubling_a_light_gain_doubles_the_radiance() {
    let camera = camera(160, 120, 120.0);
    let pose = world_from_camera_looking(Point3::new(0.0, -1.0, 1.2), Vector3::new(0.4, 1.0, -0.2));
    let mut renderer = shared();
    let once = render_one(&mut renderer, camera, &[pose], &only(0.0, &[1]), &[]);
    let mut twice_gains = only(0.0, &[1]);
    twice_gains.lights[1] = 2.0;
    let twice = render_one(&mut renderer, camera, &[pose], &twice_gains, &[]);
    let lit: Vec<(f32, f32)> = once
        .pixels
        .iter()
        .zip(&twice.pixels)
        .filter(|(a, _)| **a > 1e-3)
        .map(|(a, b)| (*a, *b))
        .collect();
    assert!(
        lit.len() > once.pixels.len() / 2,
        "most of the view is lit by light 1"
    );
    for (a, b) in lit {
        assert!(
            (b - 2.0 * a).abs() <= 1e-3 * b,
            "gain 2 gives {b}, gain 1 gives {a}"
        );
    }
}

#[test]
fn all_gains_zero_give_an_all_zero_image() {
    let camera = camera(96, 64, 80.0);
    let pose = world_from_camera_looking(Point3::new(0.0, 0.0, 1.5), Vector3::new(1.0, 0.3, 0.0));
    let image = render_one(
        &mut shared(),
        camera,
        &[pose],
        &only(0.0, &[]),
        &[probe_box()],
    );
    assert_eq!(image.pixels.len(), 96 * 64);
    assert!(
        image.pixels.iter().all(|p| *p == 0.0),
        "a pixel is not exactly 0 (NaN or lit)"
    );
}

#[test]
fn point_light_follows_the_inverse_square_law() {
    // Straight down at the floor from 1.6 m: every pixel sees the floor.
    // The ratio light-only / ambient-only cancels the albedo, leaving
    // I cos(theta) / d^2 / ambient, computed here on the CPU.
    let camera = camera(120, 90, 150.0);
    let eye = Point3::new(0.3, -0.2, 1.6);
    let camera_from_world_rotation =
        nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            Vector3::x(),
            -Vector3::y(),
            -Vector3::z(),
        ]));
    let pose = SE3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&camera_from_world_rotation),
    );
    let lighting = test_lighting();
    let mut renderer = shared();
    let ambient = render_one(&mut renderer, camera, &[pose], &only(1.0, &[]), &[]);
    let lit = render_one(&mut renderer, camera, &[pose], &only(0.0, &[0]), &[]);
    let light_only = only(0.0, &[0]);
    let mut worst: f64 = 0.0;
    for v in 0..camera.height {
        for u in 0..camera.width {
            let ray = pose.rotation
                * Vector3::new(
                    (f64::from(u) - camera.cx) / camera.fx,
                    (f64::from(v) - camera.cy) / camera.fy,
                    1.0,
                );
            let floor = eye + ray * (-eye.z / ray.z);
            let expected =
                lighting.irradiance_at(floor.coords.into(), [0.0, 0.0, 1.0], &light_only)
                    / lighting.ambient;
            let measured = f64::from(lit.at(u, v)) / f64::from(ambient.at(u, v));
            worst = worst.max((measured / expected - 1.0).abs());
        }
    }
    assert!(
        worst < 3e-3,
        "light/ambient ratio off the inverse-square law by {worst:.2e} (relative)"
    );
}

#[test]
fn identical_subframes_average_to_one_render() {
    let camera = camera(160, 120, 120.0);
    let pose =
        world_from_camera_looking(Point3::new(-0.5, 0.5, 1.3), Vector3::new(-1.0, 0.6, -0.1));
    let gains = LightGains::nominal(PROBE + 1);
    let mut renderer = shared();
    let sharp = render_one(&mut renderer, camera, &[pose], &gains, &[]);
    let averaged = render_one(&mut renderer, camera, &[pose; 5], &gains, &[]);
    for (a, b) in sharp.pixels.iter().zip(&averaged.pixels) {
        // Five f16 additions of a fifth: a few f16 roundings (2^-11).
        assert!(
            (a - b).abs() <= 3e-3 * a + 1e-6,
            "one render {a}, five identical sub-frames {b}"
        );
    }
}

/// Variance of the 4-neighbour Laplacian over the image interior.
fn laplacian_variance(image: &RadianceImage) -> f64 {
    let (w, h) = (image.width, image.height);
    let values: Vec<f64> = (1..h - 1)
        .flat_map(|v| (1..w - 1).map(move |u| (u, v)))
        .map(|(u, v)| {
            let at = |du: i32, dv: i32| {
                f64::from(image.at(u.wrapping_add_signed(du), v.wrapping_add_signed(dv)))
            };
            at(1, 0) + at(-1, 0) + at(0, 1) + at(0, -1) - 4.0 * at(0, 0)
        })
        .collect();
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / values.len() as f64
}

#[test]
fn subframes_along_a_translation_blur_the_image() {
    let camera = camera(188, 120, 115.0);
    let pose = world_from_camera_looking(Point3::new(0.0, 1.2, 1.4), Vector3::new(0.0, 1.0, 0.0));
    // 4 cm sideways during the exposure, 1.3 m from the wall: about 3.5 px.
    let sweep: Vec<SE3> = (0..8)
        .map(|k| pose * Translation3::new(0.04 * (f64::from(k) / 7.0 - 0.5), 0.0, 0.0))
        .collect();
    let gains = LightGains::nominal(PROBE + 1);
    let mut renderer = shared();
    let sharp = render_one(&mut renderer, camera, &[pose], &gains, &[]);
    let blurred = render_one(&mut renderer, camera, &sweep, &gains, &[]);
    let (sharp_var, blurred_var) = (laplacian_variance(&sharp), laplacian_variance(&blurred));
    assert!(
        blurred_var < 0.5 * sharp_var,
        "variance of the Laplacian: sharp {sharp_var:.3e}, blurred {blurred_var:.3e}"
    );
    let mean = |image: &RadianceImage| {
        image.pixels.iter().map(|p| f64::from(*p)).sum::<f64>() / image.pixels.len() as f64
    };
    assert!(
        (mean(&blurred) / mean(&sharp) - 1.0).abs() < 0.02,
        "blur keeps the mean radiance"
    );
}

#[test]
fn same_inputs_render_bit_identical_pixels() {
    let arena = default_arena();
    let lighting = LightingSpec::default();
    let camera = camera(160, 120, 120.0);
    let poses: Vec<SE3> = (0..3)
        .map(|k| {
            world_from_camera_looking(
                Point3::new(0.1 * f64::from(k), 0.0, 1.4),
                Vector3::new(1.0, -0.4, -0.1),
            )
        })
        .collect();
    let gains = LightGains::nominal(lighting.lights.len());
    let person = [probe_box()];
    let mut first = Renderer::new(&arena, &lighting, 11).expect("renderer");
    let mut second = Renderer::new(&arena, &lighting, 11).expect("renderer");
    let a = render_one(&mut first, camera, &poses, &gains, &person);
    let again = render_one(&mut first, camera, &poses, &gains, &person);
    let b = render_one(&mut second, camera, &poses, &gains, &person);
    let bits = |image: &RadianceImage| {
        image
            .pixels
            .iter()
            .map(|p| p.to_bits())
            .collect::<Vec<u32>>()
    };
    assert_eq!(bits(&a), bits(&again), "the same renderer twice");
    assert_eq!(bits(&a), bits(&b), "two renderers with the same seed");
    let mut other = Renderer::new(&arena, &lighting, 12).expect("renderer");
    assert_ne!(
        bits(&a),
        bits(&render_one(&mut other, camera, &poses, &gains, &person)),
        "another seed"
    );
}

/// Whether a point is inside a convex polygon (either winding), or within
/// `margin` px of it.
fn in_convex_hull(hull: &[[f64; 2]], p: [f64; 2], margin: f64) -> bool {
    let n = hull.len();
    let signed: Vec<f64> = (0..n)
        .map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % n]);
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            (ex * (p[1] - a[1]) - ey * (p[0] - a[0])) / (ex * ex + ey * ey).sqrt()
        })
        .collect();
    signed.iter().all(|d| *d >= -margin) || signed.iter().all(|d| *d <= margin)
}

/// Convex hull (monotone chain) of pixel points.
fn convex_hull(mut points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(points.iter())
        } else {
            Box::new(points.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

#[test]
fn dynamic_box_appears_where_placed_and_nowhere_else() {
    let camera = camera(188, 120, 115.0);
    let pose =
        world_from_camera_looking(Point3::new(-1.5, -0.5, 1.5), Vector3::new(1.0, 0.3, -0.2));
    let person = DynamicBox {
        world_from_box: SE3::from_parts(
            Translation3::new(0.5, 0.1, 0.88),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5),
        ),
        half_extents_m: [0.25, 0.15, 0.88],
    };
    let gains = LightGains::nominal(PROBE + 1);
    let mut renderer = shared();
    let empty = render_one(&mut renderer, camera, &[pose], &gains, &[]);
    let with = render_one(&mut renderer, camera, &[pose], &gains, &[person]);
    let hull = convex_hull(
        person
            .corners_in_world()
            .iter()
            .map(|c| pixel_of(&camera, &pose, c))
            .collect(),
    );
    let (mut inside, mut inside_changed) = (0, 0);
    for v in 0..camera.height {
        for u in 0..camera.width {
            let p = [f64::from(u), f64::from(v)];
            let changed = empty.at(u, v) != with.at(u, v);
            if changed {
                assert!(
                    in_convex_hull(&hull, p, 1.0),
                    "pixel ({u}, {v}) changed outside the box's projection"
                );
            }
            if in_convex_hull(&hull, p, -1.0) {
                inside += 1;
                inside_changed += usize::from(changed);
            }
        }
    }
    assert!(inside > 1000, "the box covers {inside} px of the view");
    assert!(
        inside_changed as f64 > 0.97 * inside as f64,
        "only {inside_changed} of {inside} px inside the box changed"
    );

    // Behind the camera, it changes nothing.
    let behind = DynamicBox {
        world_from_box: pose * SE3::translation(0.0, 0.0, -1.0),
        ..person
    };
    let unchanged = render_one(&mut renderer, camera, &[pose], &gains, &[behind]);
    assert_eq!(unchanged.pixels, empty.pixels);
    // More boxes than the vertex buffer first held: the same image.
    let crowd = render_one(
        &mut renderer,
        camera,
        &[pose],
        &gains,
        &[behind, person, behind, behind],
    );
    assert_eq!(crowd.pixels, with.pixels);
}

/// FAST-9 corners (Rosten and Drummond) of an 8-bit image at threshold
/// `t`: 9 contiguous pixels of the radius-3 circle all brighter than
/// centre + t or all darker than centre - t.
fn fast9(image: &[u8], w: usize, h: usize, t: i16) -> Vec<(usize, usize)> {
    const CIRCLE: [(i32, i32); 16] = [
        (0, -3),
        (1, -3),
        (2, -2),
        (3, -1),
        (3, 0),
        (3, 1),
        (2, 2),
        (1, 3),
        (0, 3),
        (-1, 3),
        (-2, 2),
        (-3, 1),
        (-3, 0),
        (-3, -1),
        (-2, -2),
        (-1, -3),
    ];
    let mut corners = Vec::new();
    for y in 3..h - 3 {
        for x in 3..w - 3 {
            let c = i16::from(image[y * w + x]);
            let ring: Vec<i16> = CIRCLE
                .iter()
                .map(|(dx, dy)| {
                    i16::from(image[(y as i32 + dy) as usize * w + (x as i32 + dx) as usize])
                })
                .collect();
            let arc = |test: &dyn Fn(i16) -> bool| {
                let (mut run, mut best) = (0, 0);
                for k in 0..32 {
                    run = if test(ring[k % 16]) { run + 1 } else { 0 };
                    best = best.max(run);
                }
                best >= 9
            };
            if arc(&|p| p > c + t) || arc(&|p| p < c - t) {
                corners.push((x, y));
            }
        }
    }
    corners
}

#[test]
fn textures_give_fast_corners_all_over_the_image() {
    // Views of walls, floor, ceiling and obstacles; the image exposed so
    // its 99th percentile is white, FAST-9 at 20/255 as the VIO runs it;
    // every cell of an 8 x 6 grid must hold corners.
    let camera = camera(376, 240, 230.0);
    let views = [
        (Point3::new(-2.0, 0.0, 1.4), Vector3::new(1.0, 0.0, -0.1)),
        (Point3::new(0.0, 0.0, 1.4), Vector3::new(0.3, 1.0, -0.3)),
        (Point3::new(1.0, -1.0, 1.0), Vector3::new(-1.0, -0.2, -0.8)),
        (Point3::new(0.0, 0.0, 1.0), Vector3::new(-1.0, 0.3, 0.6)),
    ];
    assert!(!views.is_empty());
    let gains = LightGains::nominal(PROBE + 1);
    let mut renderer = shared();
    let (mut cells, mut empty_cells) = (0, 0);
    for (eye, forward) in views {
        let pose = world_from_camera_looking(eye, forward);
        let image = render_one(&mut renderer, camera, &[pose], &gains, &[]);
        let mut sorted = image.pixels.clone();
        sorted.sort_by(f32::total_cmp);
        let white = sorted[sorted.len() * 99 / 100];
        let bytes: Vec<u8> = image
            .pixels
            .iter()
            .map(|p| (p / white * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect();
        let corners = fast9(&bytes, 376, 240, 20);
        let mut per_cell = [0usize; 48];
        for (x, y) in corners {
            per_cell[(y * 6 / 240) * 8 + x * 8 / 376] += 1;
        }
        cells += per_cell.len();
        empty_cells += per_cell.iter().filter(|n| **n < 3).count();
    }
    assert!(
        empty_cells * 20 <= cells,
        "{empty_cells} of {cells} grid cells have fewer than 3 FAST corners"
    );
}

#[test]
fn default_room_is_evenly_lit_within_a_factor_of_three() {
    // Irradiance on a 10 cm grid over every surface of the default room.
    let arena = default_arena();
    let lighting = LightingSpec::default();
    let gains = LightGains::nominal(lighting.lights.len());
    let [lx, ly, lz] = arena.spec.size_m;
    let mut quads = box_quads(
        Point3::new(0.0, 0.0, 0.5 * lz),
        Vector3::new(0.5 * lx, 0.5 * ly, 0.5 * lz),
        false,
    )
    .to_vec();
    for o in &arena.obstacles {
        quads.extend(
            box_quads(Point3::from(o.center), o.half_extents, true)
                .into_iter()
                .filter(|q| q.normal.z >= 0.0),
        );
    }
    let mut values = Vec::new();
    for q in &quads {
        let steps = |e: &Vector3<f64>| (e.norm() / 0.1).ceil() as usize;
        for i in 0..steps(&q.u_edge) {
            for j in 0..steps(&q.v_edge) {
                let p = q.origin
                    + q.u_edge * ((i as f64 + 0.5) / steps(&q.u_edge) as f64)
                    + q.v_edge * ((j as f64 + 0.5) / steps(&q.v_edge) as f64);
                values.push(lighting.irradiance_at(p.coords.into(), q.normal.into(), &gains));
            }
        }
    }
    assert!(values.len() > 10_000);
    values.sort_by(f64::total_cmp);
    let (min, median, max) = (
        values[0],
        values[values.len() / 2],
        values[values.len() - 1],
    );
    assert!(
        max / min < 3.0,
        "irradiance from {min:.3} to {max:.3} (median {median:.3})"
    );
    // The figures the module documentation gives.
    assert!(
        (min - 1.0).abs() < 0.01 && max < 2.6 && (1.1..1.5).contains(&median),
        "{min} {median} {max}"
    );
}

#[test]
fn typical_radiance_is_the_mean_of_default_room_views() {
    // As TYPICAL_RADIANCE was measured (192 views there, 24 here): around
    // the room at three heights, looking out; texture seed 1 as the
    // benchmark, default lighting.
    let arena = default_arena();
    let lighting = LightingSpec::default();
    let mut renderer = Renderer::new(&arena, &lighting, 1).expect("renderer");
    let camera = camera(188, 120, 115.0);
    let gains = LightGains::nominal(lighting.lights.len());
    let mut means = Vec::new();
    for k in 0..8 {
        let angle = std::f64::consts::TAU * f64::from(k) / 8.0;
        for (height, pitch) in [(0.8, -0.3), (1.4, -0.1), (2.0, 0.2)] {
            let eye = Point3::new(angle.cos(), angle.sin(), height);
            let forward = Vector3::new((angle + 0.6).cos(), (angle + 0.6).sin(), pitch);
            let image = render_one(
                &mut renderer,
                camera,
                &[world_from_camera_looking(eye, forward)],
                &gains,
                &[],
            );
            means.push(
                image.pixels.iter().map(|p| f64::from(*p)).sum::<f64>() / image.pixels.len() as f64,
            );
        }
    }
    assert_eq!(means.len(), 24);
    let mean = means.iter().sum::<f64>() / means.len() as f64;
    assert!(
        (mean / TYPICAL_RADIANCE - 1.0).abs() < 0.1,
        "mean radiance {mean:.4} against {TYPICAL_RADIANCE}"
    );
    assert!(means.iter().all(|m| (0.14..0.3).contains(m)), "{means:?}");
}

#[test]
fn mip_levels_are_two_by_two_box_filtered() {
    let mut atlas = Atlas::new(64, 32);
    for (i, t) in atlas.levels[0].iter_mut().enumerate() {
        *t = ((i * 37 + i / 64 * 11) % 256) as u8;
    }
    atlas.build_mips();
    assert_eq!(atlas.levels.len(), MIP_LEVELS as usize);
    for level in 1..MIP_LEVELS as usize {
        let (w, h) = (64 >> level, 32 >> level);
        let fine_w = 2 * w;
        assert_eq!(atlas.levels[level].len(), w * h);
        for j in 0..h {
            for i in 0..w {
                let fine = &atlas.levels[level - 1];
                let sum: u32 = [(0, 0), (1, 0), (0, 1), (1, 1)]
                    .iter()
                    .map(|(di, dj)| u32::from(fine[(2 * j + dj) * fine_w + 2 * i + di]))
                    .sum();
                assert_eq!(u32::from(atlas.levels[level][j * w + i]), (sum + 2) / 4);
            }
        }
    }
}

#[test]
fn packed_chain_holds_each_level_and_its_coarser_neighbour() {
    let mut atlas = Atlas::new(64, 64);
    for (i, t) in atlas.levels[0].iter_mut().enumerate() {
        *t = ((i * 97) % 251) as u8;
    }
    atlas.build_mips();
    let chain = atlas.packed_chain();
    assert_eq!((chain.width, chain.height), (96, 64));
    let byte = |x: u32, k: u32| ((x >> (8 * k)) & 255) as u8;
    for level in 0..MIP_LEVELS {
        let w = (64 >> level) as usize;
        let [ox, oy] = atlas.chain_origin(level);
        for (i, j) in [(0usize, 0usize), (3, 1), (w - 1, w - 1), (w / 2, w / 3)]
            .map(|(i, j)| (i.min(w - 1), j.min(w - 1)))
        {
            let texel = chain.texels[(oy as usize + j) * 96 + ox as usize + i];
            let fine = &atlas.levels[level as usize];
            let clamp = |v: usize| v.min(w - 1);
            let expected = [
                (i, j),
                (clamp(i + 1), j),
                (i, clamp(j + 1)),
                (clamp(i + 1), clamp(j + 1)),
            ]
            .map(|(a, b)| fine[b * w + a]);
            assert_eq!(
                [0, 1, 2, 3].map(|k| byte(texel[0], k)),
                expected,
                "level {level} texel ({i}, {j})"
            );
        }
        if level + 1 < MIP_LEVELS && w >= 8 {
            // An odd interior texel: 3/4 of its coarse parent, 1/4 of the
            // next, in each direction.
            let (i, j) = (5usize, 7usize);
            let coarse = &atlas.levels[level as usize + 1];
            let cw = w / 2;
            let c = |a: usize, b: usize| f64::from(coarse[b.min(cw - 1) * cw + a.min(cw - 1)]);
            let (m, n) = (i / 2, j / 2);
            let expected = 0.5625 * c(m, n)
                + 0.1875 * c(m + 1, n)
                + 0.1875 * c(m, n + 1)
                + 0.0625 * c(m + 1, n + 1);
            let texel = chain.texels[(oy as usize + j) * 96 + ox as usize + i];
            assert!(
                (f64::from(byte(texel[1], 0)) - expected).abs() <= 0.5 + 1e-9,
                "level {level}"
            );
        }
    }
}

#[test]
fn packed_cells_are_aligned_disjoint_and_inside_the_atlas() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut packed = 0;
    for _ in 0..40 {
        let sizes: Vec<[u32; 2]> = (0..rng.random_range(1..60))
            .map(|_| {
                [
                    rng.random_range(1..40u32) * 32,
                    rng.random_range(1..20u32) * 32,
                ]
            })
            .collect();
        assert!(!sizes.is_empty());
        let Some((cells, used)) = super::scene::pack(&sizes) else {
            continue;
        };
        packed += 1;
        for (i, (a, size)) in cells.iter().zip(&sizes).enumerate() {
            assert_eq!([a.width, a.height], *size);
            assert!(a.x % 32 == 0 && a.y % 32 == 0);
            assert!(a.x + a.width <= 4096 && a.y + a.height <= used && used <= 2048);
            for b in &cells[i + 1..] {
                let apart = a.x + a.width <= b.x
                    || b.x + b.width <= a.x
                    || a.y + a.height <= b.y
                    || b.y + b.height <= a.y;
                assert!(apart, "{a:?} overlaps {b:?}");
            }
        }
    }
    assert!(packed >= 20, "only {packed} of 40 layouts fitted");
}

#[test]
fn a_machine_hall_fits_the_atlas_at_a_coarser_texel() {
    let hall = Arena::new(ArenaSpec {
        size_m: [22.0, 20.0, 8.0],
        ..ArenaSpec::default()
    })
    .expect("hall");
    let scene = build_scene(&hall, 3).expect("the hall fits");
    assert!(
        scene.texel_m > 0.01 && scene.texel_m < 0.02,
        "texel {} m",
        scene.texel_m
    );
    assert!(scene.atlas.height <= 2048 && scene.atlas.width == 4096);
    let small = build_scene(&default_arena(), 3).expect("the default room fits");
    assert_eq!(small.texel_m, 0.01);
}

#[test]
fn bad_inputs_are_rejected_with_what_is_wrong() {
    let mut lighting = LightingSpec::default();
    lighting.lights = vec![lighting.lights[0]; MAX_LIGHTS + 1];
    assert!(matches!(
        Renderer::new(&default_arena(), &lighting, 0),
        Err(RenderError::TooManyLights { count, max: MAX_LIGHTS }) if count == MAX_LIGHTS + 1
    ));
    let mut lighting = LightingSpec::default();
    lighting.lights[2].intensity = -1.0;
    let error = Renderer::new(&default_arena(), &lighting, 0).expect_err("negative intensity");
    assert_eq!(
        error.to_string(),
        "lighting: lights[2].intensity = -1 must be finite and >= 0"
    );

    let camera = camera(32, 24, 30.0);
    let pose = facing_probe_box();
    let view = |poses: &'static [SE3]| View {
        camera,
        world_from_camera: poses,
    };
    let mut renderer = shared();
    let error = renderer
        .render(&[view(&[])], &LightGains::nominal(PROBE + 1), &[])
        .expect_err("no pose");
    assert_eq!(error.to_string(), "view 0: world_from_camera has no pose");
    let error = renderer
        .render(
            &[View {
                camera,
                world_from_camera: &[pose],
            }],
            &LightGains::nominal(2),
            &[],
        )
        .expect_err("gain count");
    assert!(matches!(
        error,
        RenderError::GainCount {
            expected: 5,
            got: 2
        }
    ));
    let mut gains = LightGains::nominal(PROBE + 1);
    gains.lights[3] = f64::NAN;
    let error = renderer
        .render(
            &[View {
                camera,
                world_from_camera: &[pose],
            }],
            &gains,
            &[],
        )
        .expect_err("NaN gain");
    assert!(matches!(error, RenderError::BadGain { ref field, .. } if field == "lights[3]"));
    let flat = PinholeCamera { fx: 0.0, ..camera };
    let error = renderer
        .render(
            &[View {
                camera: flat,
                world_from_camera: &[pose],
            }],
            &LightGains::nominal(PROBE + 1),
            &[],
        )
        .expect_err("zero focal length");
    assert!(matches!(error, RenderError::BadView { view: 0, .. }));
    assert!(
        renderer
            .render(&[], &LightGains::nominal(PROBE + 1), &[])
            .expect("no views")
            .is_empty()
    );
}

#[test]
fn lighting_table_reads_from_toml_and_rejects_unknown_fields() {
    let spec: LightingSpec = toml::from_str(
        "ambient = 0.5\n[[lights]]\nposition_m = [1.0, 2.0, 3.0]\nintensity = 4.0\n",
    )
    .expect("valid table");
    assert_eq!(
        spec,
        LightingSpec {
            ambient: 0.5,
            lights: vec![PointLight {
                position_m: [1.0, 2.0, 3.0],
                intensity: 4.0
            }],
        }
    );
    let defaults: LightingSpec = toml::from_str("").expect("empty table");
    assert_eq!(defaults, LightingSpec::default());
    assert!(toml::from_str::<LightingSpec>("ambiant = 1.0\n").is_err());
    assert!(
        toml::from_str::<LightingSpec>(
            "[[lights]]\nposition_m = [0.0, 0.0, 3.0]\nintensity = 1.0\ncolour = 2\n"
        )
        .is_err()
    );
}

#[test]
fn benchmark_reports_a_positive_rate() {
    let report = benchmark(
        &default_arena(),
        &BenchConfig {
            width: 64,
            height: 48,
            subframes_per_view: 2,
            pairs: 3,
        },
    )
    .expect("benchmark");
    assert!(report.pairs_per_s > 0.0 && report.mean_ms > 0.0 && report.max_ms >= report.mean_ms);
    assert!(!report.adapter.is_empty());
}
