//! Scene lighting: an ambient term plus point lights, and the per-frame gains
//! the fault injector applies to them.
//!
//! Units: a light's intensity and the ambient term are in one arbitrary
//! linear unit of irradiance (the light's at 1 m, facing it); the
//! renderer's radiance is `albedo * irradiance / pi` in the same unit. With
//! the defaults ([`LightingSpec::ceiling_grid`] of the default room) a
//! surface receives an irradiance from 1.0 to 2.52, median 1.30, so a
//! mid-grey (albedo 0.5) surface has a radiance from 0.16 to 0.40,
//! typically 0.21.

use serde::{Deserialize, Serialize};

use crate::dynamics::arena::ArenaSpec;

/// Mean radiance of a view of the default room under the default lighting
/// and texture seeds, in the linear units of [`LightingSpec`]: the mean over
/// 192 views at 0.8 to 2.0 m height looking out at the walls and floor
/// (the means of single views range from 0.16 to 0.27). The camera model
/// calibrates its exposure against it.
pub const TYPICAL_RADIANCE: f64 = 0.21;

/// A point light: radiant intensity (arbitrary linear units, irradiance at
/// 1 m on a surface facing it) at a world position, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointLight {
    /// Position in the world frame, m.
    pub position_m: [f64; 3],
    /// Radiant intensity, linear units (irradiance at 1 m, normal incidence).
    pub intensity: f64,
}

/// Scene lighting: a scenario's `[lighting]` table.
///
/// Irradiance at a surface point `x` with unit normal `n` is
/// `ambient + sum_i intensity_i * max(0, n . l_i) / d_i^2`, with `l_i` the
/// unit vector and `d_i` the distance from `x` to light `i`. There are no
/// shadows: a light reaches every surface that faces it, through anything in
/// between (see the module documentation of [`crate::render`]).
///
/// The default is [`LightingSpec::ceiling_grid`] of the default arena: an
/// evenly lit 7 x 5 x 3 m room.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightingSpec {
    /// Ambient irradiance reaching every surface, linear units.
    pub ambient: f64,
    /// Point lights.
    pub lights: Vec<PointLight>,
}

impl Default for LightingSpec {
    fn default() -> Self {
        Self::ceiling_grid(&ArenaSpec::default())
    }
}

/// Ambient irradiance of [`LightingSpec::ceiling_grid`], linear units.
const GRID_AMBIENT: f64 = 1.0;
/// Intensity of each ceiling light of [`LightingSpec::ceiling_grid`] in a
/// 3 m high room; it scales with the square of the height, so the floor
/// receives the same direct light in a taller hall.
const GRID_INTENSITY_AT_3M: f64 = 2.0;
/// Spacing the ceiling grid aims for, m.
const GRID_SPACING_M: f64 = 3.5;
/// Height of the lights above the ceiling plane, m: recessed fixtures, so
/// the ceiling (facing down) sees none of them and no surface passes close
/// to a light (a point light on a surface would make a singular hot spot).
const GRID_RECESS_M: f64 = 0.01;

impl LightingSpec {
    /// Ambient light (1.0) plus a grid of recessed ceiling lights, about one
    /// per 3.5 x 3.5 m (at least 2 x 2; intensity 2.0 at 3 m room height,
    /// scaled with the height squared), for a room of the given size. The
    /// default room is lit within a factor of 2.52 across all its surfaces
    /// (walls next to a light are the brightest, the ceiling, lit by the
    /// ambient term alone, the darkest).
    pub fn ceiling_grid(arena: &ArenaSpec) -> Self {
        let [lx, ly, lz] = arena.size_m;
        let count = |length: f64| ((length / GRID_SPACING_M).round() as usize).max(2);
        let (nx, ny) = (count(lx), count(ly));
        let intensity = GRID_INTENSITY_AT_3M * (lz / 3.0).powi(2);
        let mut lights = Vec::with_capacity(nx * ny);
        for i in 0..nx {
            for j in 0..ny {
                let x = ((i as f64 + 0.5) / nx as f64 - 0.5) * lx;
                let y = ((j as f64 + 0.5) / ny as f64 - 0.5) * ly;
                lights.push(PointLight {
                    position_m: [x, y, lz + GRID_RECESS_M],
                    intensity,
                });
            }
        }
        Self {
            ambient: GRID_AMBIENT,
            lights,
        }
    }

    /// Irradiance (linear units) at a world point (m) on a surface with the
    /// given unit normal (world frame), under the given gains: the CPU
    /// reference of what the renderer's fragment shader computes.
    /// `gains.lights` shorter than `lights` leaves the remaining lights at
    /// gain 1.
    pub fn irradiance_at(&self, point_m: [f64; 3], normal: [f64; 3], gains: &LightGains) -> f64 {
        let direct: f64 = self
            .lights
            .iter()
            .enumerate()
            .map(|(i, light)| {
                let gain = gains.lights.get(i).copied().unwrap_or(1.0);
                let to_light: [f64; 3] = std::array::from_fn(|k| light.position_m[k] - point_m[k]);
                let d2: f64 = to_light.iter().map(|c| c * c).sum();
                let n_dot: f64 = (0..3).map(|k| normal[k] * to_light[k]).sum();
                gain * light.intensity * n_dot.max(0.0) / (d2 * d2.sqrt())
            })
            .sum();
        gains.ambient * self.ambient + direct
    }
}

/// Per-frame gains the fault injector applies to the lighting: 1 is
/// nominal, 0 is off; any finite value >= 0 is allowed (above 1 brightens).
#[derive(Debug, Clone, PartialEq)]
pub struct LightGains {
    /// Gain on the ambient term.
    pub ambient: f64,
    /// One gain per light of the [`LightingSpec`], in its order.
    pub lights: Vec<f64>,
}

impl LightGains {
    /// All gains 1 for a scene with `light_count` lights.
    pub fn nominal(light_count: usize) -> Self {
        Self {
            ambient: 1.0,
            lights: vec![1.0; light_count],
        }
    }
}
