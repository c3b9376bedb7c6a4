//! Headless stereo rendering of the arena with wgpu: linear radiance images
//! of the textured room, for the camera model to expose.
//!
//! - Scene: floor, ceiling, four walls and every obstacle box of the
//!   [`Arena`](crate::dynamics::arena::Arena), plus the frame's
//!   [`DynamicBox`]es (people). Every static surface has its own procedural
//!   texture, deterministic from the seed (multi-octave value noise,
//!   posters of random rectangles, discs, rings and triangles, checker
//!   patches, tape and stickers from 1.5 cm to a metre), painted once on
//!   the CPU into an 8-bit albedo atlas at 1 cm per texel (coarser only
//!   when a hall's surfaces exceed 8 M texels), mapped by world metres,
//!   with six box-filtered mip levels, sampled trilinearly. Dynamic boxes
//!   wear a tartan-shirt-and-trousers texture.
//! - Shading: Lambertian, `radiance = albedo * (ambient_gain * ambient +
//!   sum_i gain_i * intensity_i * max(0, n . l_i) / d_i^2) / pi`, with **no
//!   shadows**: a light reaches every surface that faces it, even through
//!   a box in between (cheap, and the VIO needs texture and brightness
//!   changes, not occlusion of light). Linear f32 out: no tone mapping, no
//!   gamma.
//! - Radiance scale: under the default [`LightingSpec`] (ambient 1 and a
//!   2 x 2 grid of recessed ceiling lights of intensity 2 in the 7 x 5 x 3
//!   m room) surfaces receive an irradiance from 1.0 (ceiling) to 2.52
//!   (walls next to a light), median 1.30. A view then has a mean radiance
//!   of about [`TYPICAL_RADIANCE`] = 0.21 (view means 0.16 to 0.27; the
//!   10th to 90th percentile of pixels about 0.05 to 0.39), and no pixel
//!   exceeds 0.95 * 2.52 / pi = 0.76.
//! - Motion blur: a [`View`] with N poses renders the average of N
//!   sub-frames, summed on the GPU by additive blending with weight 1/N.
//! - Precision: the target is R16Float (relative rounding 2^-11 = 4.9e-4
//!   per sum), read back as f16 and widened to f32; depth is Depth32Float
//!   with reversed z from [`NEAR_M`] to [`FAR_M`].
//! - Determinism: the same inputs give bit-identical pixels on the same
//!   adapter and driver (checked on llvmpipe).
//! - Adapter: `WGPU_ADAPTER_NAME` (a substring of the name) and
//!   `WGPU_BACKEND` (`vulkan`, `gl`) are honoured; otherwise a
//!   high-performance adapter, else the fallback (llvmpipe).
//! - Cost: a blur sub-frame costs a whole render plus a depth-only pass.
//!   The choices made for speed on llvmpipe (light positions compiled into
//!   the shader, trilinear filtering by hand from a packed mip chain,
//!   near-first draw order, both eyes in one pass and one read-back, an f16
//!   target, accumulation on the GPU) and what each gained are in
//!   `docs/benchmarks.md`.

mod bench;
mod lighting;
mod renderer;
mod scene;
mod texture;
mod view;

#[cfg(test)]
mod tests;

pub use bench::{BenchConfig, BenchReport, benchmark};
pub use lighting::{LightGains, LightingSpec, PointLight, TYPICAL_RADIANCE};
pub use renderer::{MAX_LIGHTS, RenderError, Renderer};
pub use view::{DynamicBox, FAR_M, NEAR_M, PinholeCamera, RadianceImage, View};
