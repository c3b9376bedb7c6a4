//! The indoor arena: a floor, four walls, a ceiling and a dozen boxes and
//! pillars standing in a band along the walls, like the clutter at the edge
//! of a motion-capture room.
//!
//! World frame: z up, origin at the centre of the floor, x along the first
//! size component. The obstacles stay inside the wall band, so the flight
//! volume (the room minus the band and the vehicle's radius) is free space.

use nalgebra::Vector3;
use parry3d_f64::math::{Pose, Vector as ParryVector};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::Cuboid;
use serde::{Deserialize, Serialize};

use crate::trajectory::FlightVolume;

/// Scenario parameters of the arena.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArenaSpec {
    /// Inner size of the room, x by y by z (height), in metres.
    pub size_m: [f64; 3],
    /// Width of the band along the walls that holds the boxes and pillars,
    /// in metres; the vehicle never flies inside it.
    pub wall_band_m: f64,
    /// Clearance kept between the vehicle centre and the floor and ceiling
    /// in flight, in metres.
    pub vertical_clearance_m: f64,
}

impl Default for ArenaSpec {
    /// The 7 x 5 x 3 m room of the MUSE paper's UnCal-Flight arena.
    fn default() -> Self {
        Self {
            size_m: [7.0, 5.0, 3.0],
            wall_band_m: 0.7,
            vertical_clearance_m: 0.3,
        }
    }
}

/// Errors in an arena specification.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ArenaError {
    /// The room is too small to leave any flight volume.
    #[error(
        "arena.size_m = {size_m:?} leaves no flight volume once the {wall_band_m} m wall band and {vertical_clearance_m} m clearances are taken off"
    )]
    TooSmall {
        /// The room's inner size as given, x by y by z, m.
        size_m: [f64; 3],
        /// The wall band as given, m (taken off each wall).
        wall_band_m: f64,
        /// The floor and ceiling clearance as given, m.
        vertical_clearance_m: f64,
    },
    /// A size or margin is not a finite non-negative number.
    #[error("arena.{field} = {value} must be a finite number >= 0")]
    BadValue {
        /// The [`ArenaSpec`] field, as its scenario key names it
        /// (`size_m[1]` for one component).
        field: &'static str,
        /// The value it was given, m.
        value: f64,
    },
}

/// An axis-aligned box standing in the room (a crate, a table or a pillar).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Centre of the box in the world frame, m.
    pub center: Vector3<f64>,
    /// Half extents along x, y, z, m.
    pub half_extents: Vector3<f64>,
}

impl Obstacle {
    /// Distance in metres from a world point to the box surface (0 inside).
    pub fn distance_to(&self, point_in_world: &Vector3<f64>) -> f64 {
        let cuboid = Cuboid::new(to_parry(&self.half_extents));
        let pose = Pose::from_translation(to_parry(&self.center));
        cuboid.distance_to_point(&pose, to_parry(point_in_world), true)
    }
}

/// The arena built from an [`ArenaSpec`]: room bounds and obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct Arena {
    /// The specification it was built from.
    pub spec: ArenaSpec,
    /// Boxes and pillars, all inside the wall band.
    pub obstacles: Vec<Obstacle>,
}

impl Arena {
    /// Builds the room and lays out its obstacles. The layout depends only
    /// on the room size, so every scenario in the same room sees the same
    /// scene.
    pub fn new(spec: ArenaSpec) -> Result<Self, ArenaError> {
        for (i, v) in spec.size_m.iter().enumerate() {
            if !v.is_finite() || *v < 0.0 {
                return Err(ArenaError::BadValue {
                    field: ["size_m[0]", "size_m[1]", "size_m[2]"][i],
                    value: *v,
                });
            }
        }
        for (field, value) in [
            ("wall_band_m", spec.wall_band_m),
            ("vertical_clearance_m", spec.vertical_clearance_m),
        ] {
            if !value.is_finite() || value < 0.0 {
                return Err(ArenaError::BadValue { field, value });
            }
        }
        let arena = Self {
            obstacles: layout_obstacles(&spec),
            spec,
        };
        let volume = arena.flight_volume(0.0, 0.0);
        if (0..3).any(|i| volume.max[i] <= volume.min[i]) {
            return Err(ArenaError::TooSmall {
                size_m: arena.spec.size_m,
                wall_band_m: arena.spec.wall_band_m,
                vertical_clearance_m: arena.spec.vertical_clearance_m,
            });
        }
        Ok(arena)
    }

    /// Half of the room's horizontal size, m.
    fn half_xy(&self) -> (f64, f64) {
        (self.spec.size_m[0] / 2.0, self.spec.size_m[1] / 2.0)
    }

    /// The free box the centre of a vehicle may occupy: the room minus the
    /// wall band and the vehicle's horizontal radius (m) on the sides, and
    /// the vertical clearance and the vehicle's half height (m) at floor and
    /// ceiling.
    pub fn flight_volume(&self, horizontal_radius_m: f64, half_height_m: f64) -> FlightVolume {
        let (hx, hy) = self.half_xy();
        let inset = self.spec.wall_band_m + horizontal_radius_m;
        let clearance = self.spec.vertical_clearance_m + half_height_m;
        FlightVolume {
            min: Vector3::new(-hx + inset, -hy + inset, clearance),
            max: Vector3::new(hx - inset, hy - inset, self.spec.size_m[2] - clearance),
        }
    }

    /// Smallest distance in metres from a world point to any wall, the
    /// floor, the ceiling or an obstacle (negative outside the room).
    pub fn clearance(&self, point_in_world: &Vector3<f64>) -> f64 {
        let (hx, hy) = self.half_xy();
        let p = point_in_world;
        let walls = (hx - p.x.abs())
            .min(hy - p.y.abs())
            .min(p.z)
            .min(self.spec.size_m[2] - p.z);
        self.obstacles
            .iter()
            .map(|o| o.distance_to(p))
            .fold(walls, f64::min)
    }
}

fn to_parry(v: &Vector3<f64>) -> ParryVector {
    ParryVector::new(v.x, v.y, v.z)
}

/// Twelve obstacles in the wall band: a pillar in each corner, two boxes
/// along each long wall, one box along each short wall, and two low crates
/// stacked beside the long-wall boxes. Sizes stay within the band.
fn layout_obstacles(spec: &ArenaSpec) -> Vec<Obstacle> {
    let (hx, hy, height) = (spec.size_m[0] / 2.0, spec.size_m[1] / 2.0, spec.size_m[2]);
    let band = spec.wall_band_m;
    let half_depth = 0.4 * band;
    let standing = |x: f64, y: f64, half_xy: (f64, f64), box_height: f64| Obstacle {
        center: Vector3::new(x, y, box_height / 2.0),
        half_extents: Vector3::new(half_xy.0, half_xy.1, box_height / 2.0),
    };
    let in_band_x = hx - band / 2.0;
    let in_band_y = hy - band / 2.0;
    let pillar = (half_depth * 0.6, half_depth * 0.6);
    let mut obstacles = vec![
        standing(in_band_x, in_band_y, pillar, height),
        standing(-in_band_x, in_band_y, pillar, height),
        standing(in_band_x, -in_band_y, pillar, height),
        standing(-in_band_x, -in_band_y, pillar, height),
    ];
    for (i, x) in [-hx / 2.0, hx / 2.0].into_iter().enumerate() {
        let box_height = [0.9f64, 1.4][i].min(height);
        obstacles.push(standing(x, in_band_y, (0.35, half_depth), box_height));
        obstacles.push(standing(
            -x,
            -in_band_y,
            (0.3, half_depth),
            (box_height * 0.8).min(height),
        ));
    }
    obstacles.push(standing(
        in_band_x,
        0.0,
        (half_depth, 0.45),
        1.1f64.min(height),
    ));
    obstacles.push(standing(
        -in_band_x,
        0.0,
        (half_depth, 0.3),
        0.7f64.min(height),
    ));
    for x in [-hx / 2.0 + 0.8, hx / 2.0 - 0.8] {
        obstacles.push(standing(
            x,
            in_band_y,
            (0.25, half_depth * 0.8),
            0.5f64.min(height),
        ));
    }
    obstacles
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_arena_has_a_dozen_obstacles_outside_the_flight_volume() {
        let arena = Arena::new(ArenaSpec::default()).unwrap();
        assert_eq!(arena.obstacles.len(), 12);
        let volume = arena.flight_volume(0.25, 0.25);
        for o in &arena.obstacles {
            let box_min = o.center - o.half_extents;
            let box_max = o.center + o.half_extents;
            let overlaps = (0..3).all(|i| box_max[i] > volume.min[i] && box_min[i] < volume.max[i]);
            assert!(!overlaps, "obstacle {o:?} intrudes into {volume:?}");
            assert!(box_min.z >= 0.0 && box_max.z <= arena.spec.size_m[2] + 1e-12);
        }
    }

    #[test]
    fn clearance_is_positive_in_the_flight_volume_and_negative_outside() {
        let arena = Arena::new(ArenaSpec::default()).unwrap();
        let volume = arena.flight_volume(0.25, 0.25);
        for corner in [volume.min, volume.max] {
            assert!(arena.clearance(&corner) >= 0.25 - 1e-12);
        }
        assert!(arena.clearance(&Vector3::new(0.0, 0.0, 1.5)) > 1.4);
        assert!(arena.clearance(&Vector3::new(10.0, 0.0, 1.5)) < 0.0);
    }

    #[test]
    fn too_small_a_room_is_rejected() {
        let spec = ArenaSpec {
            size_m: [1.2, 5.0, 3.0],
            ..ArenaSpec::default()
        };
        assert!(matches!(Arena::new(spec), Err(ArenaError::TooSmall { .. })));
        let spec = ArenaSpec {
            size_m: [7.0, f64::NAN, 3.0],
            ..ArenaSpec::default()
        };
        assert!(matches!(
            Arena::new(spec),
            Err(ArenaError::BadValue {
                field: "size_m[1]",
                ..
            })
        ));
    }
}
