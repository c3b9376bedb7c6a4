//! Hover: a fixed point with a fixed yaw.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::heading::constant_yaw;
use super::{FlatState, FlightVolume, Heading, Trajectory, TrajectoryError, require_finite_point};

/// Scenario parameters of a hover. Omitted fields take the defaults:
/// position `[0, 0, 1.5]`, constant yaw 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HoverParams {
    /// Where to hover, world frame, m.
    pub position_m: [f64; 3],
    /// Yaw. A hover never moves, so [`Heading::Forward`] holds yaw 0.
    pub heading: Heading,
}

impl Default for HoverParams {
    fn default() -> Self {
        Self {
            position_m: [0.0, 0.0, 1.5],
            heading: Heading::default(),
        }
    }
}

/// A hover: constant position and yaw, all derivatives zero.
#[derive(Debug, Clone, PartialEq)]
pub struct Hover {
    state: FlatState,
}

impl Hover {
    /// Builds the hover; the position must lie inside `volume`.
    pub fn new(params: &HoverParams, volume: &FlightVolume) -> Result<Self, TrajectoryError> {
        let position = require_finite_point("hover.position_m", params.position_m)?;
        volume.require_contains_box("hover", position, position)?;
        let yaw = match params.heading {
            Heading::Constant { yaw_rad } => constant_yaw(yaw_rad, "hover.heading")?,
            Heading::Forward => 0.0,
        };
        let zero = Vector3::zeros();
        Ok(Self {
            state: FlatState {
                position,
                velocity: zero,
                acceleration: zero,
                jerk: zero,
                snap: zero,
                yaw,
                yaw_rate: 0.0,
                yaw_acceleration: 0.0,
            },
        })
    }
}

impl Trajectory for Hover {
    fn sample(&self, _t_s: f64) -> FlatState {
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::testing::{
        arena_volume, assert_derivatives_match_finite_differences, assert_toml_rejects_key,
        assert_toml_round_trip, from_toml, seeded_times,
    };

    #[test]
    fn hover_stays_put_with_zero_derivatives() {
        let params = HoverParams {
            position_m: [0.5, -0.3, 1.2],
            heading: Heading::Constant { yaw_rad: 0.7 },
        };
        let hover = Hover::new(&params, &arena_volume()).expect("inside the arena");
        let times = seeded_times(1, -5.0, 100.0, 200);
        assert_derivatives_match_finite_differences(&hover, &times, "hover", 1e-9);
        for &t in &times {
            let state = hover.sample(t);
            assert_eq!(state.position, Vector3::new(0.5, -0.3, 1.2));
            assert_eq!(state.yaw, 0.7);
            assert_eq!(state.velocity, Vector3::zeros());
        }
    }

    #[test]
    fn hover_outside_the_volume_is_refused() {
        let params = HoverParams {
            position_m: [0.0, 0.0, 10.0],
            heading: Heading::Forward,
        };
        let error = Hover::new(&params, &arena_volume()).expect_err("above the ceiling");
        assert!(
            matches!(
                error,
                TrajectoryError::OutsideVolume {
                    trajectory: "hover",
                    ..
                }
            ),
            "{error}"
        );
    }

    #[test]
    fn hover_params_read_from_scenario_toml() {
        let text = "position_m = [0.0, 0.0, 1.5]\nheading = { constant = { yaw_rad = 0.0 } }\n";
        let read: HoverParams = from_toml(text).expect("the scenario's keys");
        assert_eq!(
            read,
            HoverParams {
                position_m: [0.0, 0.0, 1.5],
                heading: Heading::Constant { yaw_rad: 0.0 },
            }
        );
        // The yaw defaults to 0 inside a constant heading too.
        let implicit: HoverParams =
            from_toml("heading = { constant = {} }\n").expect("yaw_rad defaults");
        assert_eq!(implicit, HoverParams::default());
        assert_toml_round_trip(&HoverParams {
            position_m: [0.5, -0.5, 1.0],
            heading: Heading::Constant { yaw_rad: 1.0 },
        });
        assert_toml_rejects_key::<HoverParams>("altitude_m = 1.5\n", "altitude_m");
    }
}
