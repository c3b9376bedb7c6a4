//! A horizontal circle flown counter-clockwise (seen from above) at
//! constant speed.

use std::f64::consts::TAU;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::lapped::{ClosedCurve, Lapped};
use super::{
    Derivatives, FlatState, FlightVolume, Heading, Trajectory, TrajectoryError,
    require_finite_point, require_positive,
};

/// Scenario parameters of a circle. Omitted fields take the defaults:
/// centre `[0, 0, 1.5]`, radius 1 m, speed 1 m/s, constant yaw 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CircleParams {
    /// Centre, world frame, m; the circle lies in the plane `z = center_m[2]`.
    pub center_m: [f64; 3],
    /// Radius, m.
    pub radius_m: f64,
    /// Speed along the circle, m/s.
    pub speed_m_s: f64,
    /// Yaw. Forward heads along the tangent.
    pub heading: Heading,
}

impl Default for CircleParams {
    fn default() -> Self {
        Self {
            center_m: [0.0, 0.0, 1.5],
            radius_m: 1.0,
            speed_m_s: 1.0,
            heading: Heading::default(),
        }
    }
}

/// A circle `center + r (cos wt, sin wt, 0)`, `w = speed / r`, starting on
/// the +x side of the centre at `t = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Circle {
    path: Lapped<CirclePath>,
}

impl Circle {
    /// Builds the circle; radius and speed must be positive and the circle
    /// inside `volume`.
    pub fn new(params: &CircleParams, volume: &FlightVolume) -> Result<Self, TrajectoryError> {
        let center = require_finite_point("circle.center_m", params.center_m)?;
        let radius_m = require_positive("circle.radius_m", params.radius_m)?;
        let speed = require_positive("circle.speed_m_s", params.speed_m_s)?;
        let reach = Vector3::new(radius_m, radius_m, 0.0);
        volume.require_contains_box("circle", center - reach, center + reach)?;
        let curve = CirclePath {
            center,
            radius_m,
            angular_rate_rad_s: speed / radius_m,
        };
        Ok(Self {
            path: Lapped::new(curve, params.heading, "circle.heading")?,
        })
    }

    /// Time of one lap, s.
    pub fn period_s(&self) -> f64 {
        self.path.period_s()
    }
}

impl Trajectory for Circle {
    fn sample(&self, t_s: f64) -> FlatState {
        self.path.sample(t_s)
    }
}

/// The curve of a [`Circle`].
#[derive(Debug, Clone, PartialEq)]
struct CirclePath {
    center: Vector3<f64>,
    radius_m: f64,
    angular_rate_rad_s: f64,
}

impl ClosedCurve for CirclePath {
    fn period_s(&self) -> f64 {
        TAU / self.angular_rate_rad_s
    }

    fn evaluate(&self, t_s: f64) -> Derivatives<3> {
        let w = self.angular_rate_rad_s;
        let (sin, cos) = (w * t_s).sin_cos();
        let r = self.radius_m;
        // d/dt (cos, sin) = w (-sin, cos): each derivative turns a quarter.
        let radial = Vector3::new(cos, sin, 0.0);
        let tangent = Vector3::new(-sin, cos, 0.0);
        [
            self.center + r * radial,
            r * w * tangent,
            -r * w * w * radial,
            -r * w.powi(3) * tangent,
            r * w.powi(4) * radial,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::testing::{
        arena_volume, assert_derivatives_match_finite_differences, assert_heading_follows_velocity,
        assert_toml_rejects_key, assert_toml_round_trip, from_toml, sample_1khz, seeded_times,
    };

    fn params(heading: Heading) -> CircleParams {
        CircleParams {
            center_m: [0.2, -0.1, 1.4],
            radius_m: 1.2,
            speed_m_s: 1.5,
            heading,
        }
    }

    #[test]
    fn circle_derivatives_match_finite_differences() {
        let headings = [Heading::Constant { yaw_rad: -0.4 }, Heading::Forward];
        for heading in headings {
            let circle = Circle::new(&params(heading), &arena_volume()).expect("fits the arena");
            let times = seeded_times(2, 0.0, 3.0 * circle.period_s(), 500);
            assert_derivatives_match_finite_differences(&circle, &times, "circle", 1e-6);
        }
    }

    #[test]
    fn circle_has_exact_radius_and_constant_speed() {
        let circle =
            Circle::new(&params(Heading::Forward), &arena_volume()).expect("fits the arena");
        let samples = sample_1khz(&circle, 2.0 * circle.period_s());
        assert!(samples.len() > 1000);
        let center = Vector3::new(0.2, -0.1, 1.4);
        for state in &samples {
            assert!(((state.position - center).norm() - 1.2).abs() < 1e-12);
            assert!((state.velocity.norm() - 1.5).abs() < 1e-12);
            assert_eq!(state.position.z, 1.4);
        }
    }

    #[test]
    fn circle_forward_heading_follows_the_velocity_and_unwraps() {
        let circle =
            Circle::new(&params(Heading::Forward), &arena_volume()).expect("fits the arena");
        assert_heading_follows_velocity(&circle, 3.0 * circle.period_s(), "circle", 1000);
        // Three counter-clockwise laps turn the heading by 6 pi.
        let gained = circle.sample(3.0 * circle.period_s()).yaw - circle.sample(0.0).yaw;
        assert!((gained - 3.0 * TAU).abs() < 1e-9, "{gained}");
    }

    #[test]
    fn circle_parameters_are_checked_and_named() {
        let volume = arena_volume();
        let cases = [
            (
                CircleParams {
                    radius_m: 0.0,
                    ..params(Heading::Forward)
                },
                "circle.radius_m",
            ),
            (
                CircleParams {
                    speed_m_s: -1.0,
                    ..params(Heading::Forward)
                },
                "circle.speed_m_s",
            ),
            (
                CircleParams {
                    center_m: [f64::NAN, 0.0, 1.0],
                    ..params(Heading::Forward)
                },
                "circle.center_m",
            ),
            (
                CircleParams {
                    heading: Heading::Constant {
                        yaw_rad: f64::INFINITY,
                    },
                    ..params(Heading::Forward)
                },
                "circle.heading",
            ),
        ];
        for (bad, field) in cases {
            match Circle::new(&bad, &volume) {
                Err(TrajectoryError::InvalidParameter { field: named, .. }) => {
                    assert_eq!(named, field)
                }
                other => panic!("{field}: expected an invalid parameter, got {other:?}"),
            }
        }
        let too_big = CircleParams {
            radius_m: 2.0,
            ..params(Heading::Forward)
        };
        assert!(matches!(
            Circle::new(&too_big, &volume),
            Err(TrajectoryError::OutsideVolume {
                trajectory: "circle",
                ..
            })
        ));
    }

    #[test]
    fn circle_params_read_from_scenario_toml() {
        let text =
            "center_m = [0.0, 0.0, 1.5]\nradius_m = 1.2\nspeed_m_s = 1.5\nheading = \"forward\"\n";
        let read: CircleParams = from_toml(text).expect("the scenario's keys");
        assert_eq!(
            read,
            CircleParams {
                center_m: [0.0, 0.0, 1.5],
                radius_m: 1.2,
                speed_m_s: 1.5,
                heading: Heading::Forward,
            }
        );
        let defaults: CircleParams = from_toml("").expect("every key has a default");
        assert_eq!(defaults, CircleParams::default());
        assert_toml_round_trip(&read);
        assert_toml_round_trip(&params(Heading::Constant { yaw_rad: -0.5 }));
        assert_toml_rejects_key::<CircleParams>("radius = 1.2\n", "radius");
        assert_toml_rejects_key::<CircleParams>(
            "heading = { constant = { yaw_rad = 0.0, pitch_rad = 0.1 } }\n",
            "pitch_rad",
        );
    }
}
