//! A render benchmark for `muse bench render`: stereo pairs along a flight
//! through an arena, with a person walking across it.

use std::time::Instant;

use muse_core::lie::SE3;
use nalgebra::{Point3, Translation3, Vector3};

use super::lighting::{LightGains, LightingSpec};
use super::renderer::{RenderError, Renderer};
use super::view::{DynamicBox, PinholeCamera, View, world_from_camera_looking};
use crate::dynamics::arena::Arena;

/// What to benchmark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchConfig {
    /// Image width of each eye, pixels (EuRoC-like intrinsics are scaled to
    /// it: fx = fy = 0.61 width, principal point at the centre).
    pub width: u32,
    /// Image height of each eye, pixels.
    pub height: u32,
    /// Sub-frames per eye (1 = no motion blur).
    pub subframes_per_view: usize,
    /// Stereo pairs to render and time (at least one, after two untimed
    /// warm-up pairs).
    pub pairs: usize,
}

/// What a benchmark measured.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    /// The configuration measured.
    pub config: BenchConfig,
    /// The adapter, as [`Renderer::adapter_description`].
    pub adapter: String,
    /// Time to build the renderer (device, textures, pipelines), s.
    pub setup_s: f64,
    /// Stereo pairs rendered and read back per second (wall clock).
    pub pairs_per_s: f64,
    /// Mean time per stereo pair, ms.
    pub mean_ms: f64,
    /// Slowest pair, ms.
    pub max_ms: f64,
}

/// Stereo baseline of the benchmark rig, m (EuRoC's is 0.11 m).
const BASELINE_M: f64 = 0.11;
/// Camera frame interval, s (20 Hz).
const FRAME_INTERVAL_S: f64 = 0.05;
/// Exposure over which blur sub-frames spread, s.
const EXPOSURE_S: f64 = 0.02;

/// Left-eye pose at time `t` (s): a 1 m circle at 1.4 m height, looking
/// out towards the walls and slightly down, turning at 0.5 rad/s.
fn left_eye(t: f64) -> SE3 {
    let angle = 0.5 * t;
    let eye = Point3::new(angle.cos(), angle.sin(), 1.4);
    let look = angle + 0.6;
    world_from_camera_looking(eye, Vector3::new(look.cos(), look.sin(), -0.15))
}

/// A person walking back and forth along y = 1 m at 1 m/s.
fn person(t: f64) -> DynamicBox {
    let phase = (t / 4.0).fract();
    let x = if phase < 0.5 {
        -2.0 + 8.0 * phase
    } else {
        6.0 - 8.0 * phase
    };
    DynamicBox {
        world_from_box: SE3::translation(x, 1.0, 0.88),
        half_extents_m: [0.25, 0.15, 0.88],
    }
}

/// Renders `config.pairs` stereo pairs of `arena` (lit by
/// [`LightingSpec::ceiling_grid`], texture seed 1) from a 1 m circle around
/// the room's centre at 1.4 m height, and times them, read-back included.
pub fn benchmark(arena: &Arena, config: &BenchConfig) -> Result<BenchReport, RenderError> {
    let lighting = LightingSpec::ceiling_grid(&arena.spec);
    let started = Instant::now();
    let mut renderer = Renderer::new(arena, &lighting, 1)?;
    let setup_s = started.elapsed().as_secs_f64();

    let (w, h) = (f64::from(config.width), f64::from(config.height));
    let camera = PinholeCamera {
        width: config.width,
        height: config.height,
        fx: 0.61 * w,
        fy: 0.61 * w,
        cx: 0.5 * (w - 1.0),
        cy: 0.5 * (h - 1.0),
    };
    let left_from_right =
        SE3::from_parts(Translation3::new(BASELINE_M, 0.0, 0.0), Default::default());
    let gains = LightGains::nominal(lighting.lights.len());
    let subframes = config.subframes_per_view.max(1);
    let mut left = Vec::with_capacity(subframes);
    let mut right = Vec::with_capacity(subframes);
    let (mut total_s, mut max_s) = (0.0, 0.0f64);
    let timed = config.pairs.max(1);
    for pair in 0..timed + 2 {
        let t = pair as f64 * FRAME_INTERVAL_S;
        left.clear();
        right.clear();
        for k in 0..subframes {
            let offset = if subframes > 1 {
                EXPOSURE_S * (k as f64 / (subframes - 1) as f64 - 0.5)
            } else {
                0.0
            };
            let pose = left_eye(t + offset);
            right.push(pose * left_from_right);
            left.push(pose);
        }
        let views = [
            View {
                camera,
                world_from_camera: &left,
            },
            View {
                camera,
                world_from_camera: &right,
            },
        ];
        let started = Instant::now();
        renderer.render(&views, &gains, &[person(t)])?;
        let elapsed = started.elapsed().as_secs_f64();
        if pair >= 2 {
            total_s += elapsed;
            max_s = max_s.max(elapsed);
        }
    }
    let pairs = timed as f64;
    Ok(BenchReport {
        config: *config,
        adapter: renderer.adapter_description(),
        setup_s,
        pairs_per_s: pairs / total_s.max(f64::MIN_POSITIVE),
        mean_ms: 1e3 * total_s / pairs,
        max_ms: 1e3 * max_s,
    })
}
