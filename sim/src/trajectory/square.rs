//! A horizontal square with smoothed corners.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::lapped::Lapped;
use super::spline_loop::SplineLoop;
use super::{
    FlatState, FlightVolume, Heading, Trajectory, TrajectoryError, require_finite_point,
    require_positive,
};

/// Scenario parameters of a square. Omitted fields take the defaults:
/// centre `[0, 0, 1.5]`, side 2 m, corner smoothing 0.5 m, mean speed
/// 1 m/s, constant yaw 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SquareParams {
    /// Centre, world frame, m; the square lies in the plane `z = center_m[2]`
    /// with its edges along world x and y.
    pub center_m: [f64; 3],
    /// Edge length, m.
    pub side_m: f64,
    /// Distance from each corner, along both edges, at which the path leaves
    /// the straight edge to round the corner, m; at most `side_m / 2`. It is
    /// rounded so that `2 side_m / corner_smoothing_m` is a whole number.
    pub corner_smoothing_m: f64,
    /// Mean speed over a lap, m/s (constant on the straights, slower in the
    /// corners).
    pub speed_m_s: f64,
    /// Yaw. Forward heads along the tangent.
    pub heading: Heading,
}

impl Default for SquareParams {
    fn default() -> Self {
        Self {
            center_m: [0.0, 0.0, 1.5],
            side_m: 2.0,
            corner_smoothing_m: 0.5,
            speed_m_s: 1.0,
            heading: Heading::default(),
        }
    }
}

/// A square flown counter-clockwise (seen from above): a closed uniform
/// quintic B-spline (C4) whose control points sit evenly along the square's
/// edges, `h = corner_smoothing_m / 2` apart, corners included. Six
/// collinear, evenly spaced control points give a straight span at constant
/// speed; the four spans around each corner round it, within `2 h` of the
/// corner. The convex-hull property keeps the path inside the square. Time
/// is scaled so the mean speed over a lap is `speed_m_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Square {
    path: Lapped<SplineLoop>,
}

impl Square {
    /// Builds the square; side, smoothing and speed must be positive,
    /// smoothing at most half the side, and the square inside `volume`.
    pub fn new(params: &SquareParams, volume: &FlightVolume) -> Result<Self, TrajectoryError> {
        let center = require_finite_point("square.center_m", params.center_m)?;
        let side = require_positive("square.side_m", params.side_m)?;
        let smoothing = require_positive("square.corner_smoothing_m", params.corner_smoothing_m)?;
        let speed = require_positive("square.speed_m_s", params.speed_m_s)?;
        if smoothing > side / 2.0 {
            return Err(TrajectoryError::InvalidParameter {
                field: "square.corner_smoothing_m",
                value: smoothing.to_string(),
                expected: "at most half of square.side_m",
            });
        }
        let half = Vector3::new(side / 2.0, side / 2.0, 0.0);
        volume.require_contains_box("square", center - half, center + half)?;
        // At least 4 points per edge, so the rounded corners do not overlap.
        let per_edge = ((2.0 * side / smoothing).round() as usize).max(4);
        let corners = [
            Vector3::new(-1.0, -1.0, 0.0),
            Vector3::new(1.0, -1.0, 0.0),
            Vector3::new(1.0, 1.0, 0.0),
            Vector3::new(-1.0, 1.0, 0.0),
        ]
        .map(|c| center + c.component_mul(&half));
        let control_points = (0..4)
            .flat_map(|edge| {
                let (from, to) = (corners[edge], corners[(edge + 1) % 4]);
                (0..per_edge).map(move |k| from + (to - from) * (k as f64 / per_edge as f64))
            })
            .collect();
        Ok(Self {
            path: Lapped::new(
                SplineLoop::even_knots(control_points, speed),
                params.heading,
                "square.heading",
            )?,
        })
    }

    /// Time of one lap, s.
    pub fn period_s(&self) -> f64 {
        self.path.period_s()
    }
}

impl Trajectory for Square {
    fn sample(&self, t_s: f64) -> FlatState {
        self.path.sample(t_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::testing::{
        arena_volume, assert_derivatives_match_finite_differences, assert_heading_follows_velocity,
        assert_toml_rejects_key, assert_toml_round_trip, from_toml, mean_speed, sample_1khz,
        seeded_times,
    };

    fn params(heading: Heading) -> SquareParams {
        SquareParams {
            center_m: [-0.2, 0.1, 1.6],
            side_m: 2.4,
            corner_smoothing_m: 0.6,
            speed_m_s: 1.2,
            heading,
        }
    }

    #[test]
    fn square_derivatives_match_finite_differences() {
        for heading in [Heading::Constant { yaw_rad: 0.3 }, Heading::Forward] {
            let square = Square::new(&params(heading), &arena_volume()).expect("fits the arena");
            let times = seeded_times(4, 0.0, 3.0 * square.period_s(), 500);
            assert_derivatives_match_finite_differences(&square, &times, "square", 1e-5);
        }
    }

    #[test]
    fn square_mean_speed_is_the_requested_speed_and_edges_are_straight() {
        let square =
            Square::new(&params(Heading::Forward), &arena_volume()).expect("fits the arena");
        let measured = mean_speed(&square, square.period_s());
        assert!(
            (measured / 1.2 - 1.0).abs() < 0.02,
            "mean speed {measured} m/s"
        );
        // Inside the square, and on its edge wherever more than 0.6 m from
        // a corner (the smoothing distance).
        let samples = sample_1khz(&square, square.period_s());
        assert!(samples.len() > 1000);
        let mut on_straights = 0;
        for state in &samples {
            let local = state.position - Vector3::new(-0.2, 0.1, 1.6);
            assert!(
                local.x.abs() <= 1.2 + 1e-12
                    && local.y.abs() <= 1.2 + 1e-12
                    && local.z.abs() < 1e-12
            );
            let edge_distance = (1.2 - local.x.abs()).min(1.2 - local.y.abs());
            let corner_distance = (1.2 - local.x.abs()).max(1.2 - local.y.abs());
            if corner_distance > 0.6 + 1e-9 {
                assert!(edge_distance < 1e-9, "{local} is off the edge");
                on_straights += 1;
            }
        }
        assert!(on_straights > samples.len() / 4);
    }

    #[test]
    fn square_forward_heading_follows_the_velocity() {
        let square =
            Square::new(&params(Heading::Forward), &arena_volume()).expect("fits the arena");
        assert_heading_follows_velocity(&square, 3.0 * square.period_s(), "square", 1000);
        let gained = square.sample(square.period_s()).yaw - square.sample(0.0).yaw;
        assert!((gained - std::f64::consts::TAU).abs() < 1e-9, "{gained}");
    }

    #[test]
    fn square_smoothing_longer_than_half_the_side_is_refused() {
        let bad = SquareParams {
            corner_smoothing_m: 1.3,
            ..params(Heading::Forward)
        };
        match Square::new(&bad, &arena_volume()) {
            Err(TrajectoryError::InvalidParameter { field, .. }) => {
                assert_eq!(field, "square.corner_smoothing_m")
            }
            other => panic!("expected an invalid smoothing, got {other:?}"),
        }
    }

    #[test]
    fn square_params_read_from_scenario_toml() {
        let text = "center_m = [0.0, 0.0, 1.4]\nside_m = 2.4\ncorner_smoothing_m = 0.4\n\
                    speed_m_s = 1.2\nheading = { constant = { yaw_rad = 0.0 } }\n";
        let read: SquareParams = from_toml(text).expect("the scenario's keys");
        assert_eq!(
            read,
            SquareParams {
                center_m: [0.0, 0.0, 1.4],
                side_m: 2.4,
                corner_smoothing_m: 0.4,
                speed_m_s: 1.2,
                heading: Heading::Constant { yaw_rad: 0.0 },
            }
        );
        assert_eq!(from_toml::<SquareParams>(""), Ok(SquareParams::default()));
        assert_toml_round_trip(&read);
        assert_toml_round_trip(&SquareParams {
            heading: Heading::Forward,
            ..read
        });
        assert_toml_rejects_key::<SquareParams>("corner_radius_m = 0.4\n", "corner_radius_m");
    }
}
