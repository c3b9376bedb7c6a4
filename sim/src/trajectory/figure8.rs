//! A horizontal figure-8: the lemniscate of Gerono.

use std::f64::consts::{FRAC_PI_2, TAU};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::lapped::{ClosedCurve, Lapped};
use super::quadrature::integrate;
use super::{
    Derivatives, FlatState, FlightVolume, Heading, Trajectory, TrajectoryError,
    require_finite_point, require_positive,
};

/// Scenario parameters of a figure-8. Omitted fields take the defaults:
/// centre `[0, 0, 1.5]`, size 3 x 2 m, mean speed 1 m/s, constant yaw 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Figure8Params {
    /// Centre (the crossing point), world frame, m; the figure lies in the
    /// plane `z = center_m[2]`.
    pub center_m: [f64; 3],
    /// Full extent along world x (the two lobes) and y, m.
    pub size_m: [f64; 2],
    /// Mean speed over a lap, m/s (the speed varies along the figure).
    pub speed_m_s: f64,
    /// Yaw. Forward heads along the tangent.
    pub heading: Heading,
}

impl Default for Figure8Params {
    fn default() -> Self {
        Self {
            center_m: [0.0, 0.0, 1.5],
            size_m: [3.0, 2.0],
            speed_m_s: 1.0,
            heading: Heading::default(),
        }
    }
}

/// The lemniscate of Gerono `center + (a sin wt, b sin 2wt, 0)` with
/// `a = size_x / 2`, `b = size_y / 2`, traversed at constant phase rate `w`
/// chosen so that one lap's length over its period is the mean speed. It
/// starts at the crossing point heading +x, +y at `t = 0`; its speed never
/// vanishes (minimum `2 b w` at the lobe tips).
#[derive(Debug, Clone, PartialEq)]
pub struct Figure8 {
    path: Lapped<Lemniscate>,
}

impl Figure8 {
    /// Builds the figure-8; sizes and speed must be positive and the figure
    /// inside `volume`.
    pub fn new(params: &Figure8Params, volume: &FlightVolume) -> Result<Self, TrajectoryError> {
        let center = require_finite_point("figure8.center_m", params.center_m)?;
        let a = require_positive("figure8.size_m[0]", params.size_m[0])? / 2.0;
        let b = require_positive("figure8.size_m[1]", params.size_m[1])? / 2.0;
        let speed = require_positive("figure8.speed_m_s", params.speed_m_s)?;
        let reach = Vector3::new(a, b, 0.0);
        volume.require_contains_box("figure8", center - reach, center + reach)?;
        // Lap length: integral of |d/dphi (a sin phi, b sin 2 phi)| over 2 pi.
        let lap_length_m = integrate(
            |phi| (a * phi.cos()).hypot(2.0 * b * (2.0 * phi).cos()),
            0.0,
            TAU,
            64,
        );
        let curve = Lemniscate {
            center,
            half_size: [a, b],
            phase_rate_rad_s: TAU * speed / lap_length_m,
        };
        Ok(Self {
            path: Lapped::new(curve, params.heading, "figure8.heading")?,
        })
    }

    /// Time of one lap, s.
    pub fn period_s(&self) -> f64 {
        self.path.period_s()
    }
}

impl Trajectory for Figure8 {
    fn sample(&self, t_s: f64) -> FlatState {
        self.path.sample(t_s)
    }
}

/// The curve of a [`Figure8`].
#[derive(Debug, Clone, PartialEq)]
struct Lemniscate {
    center: Vector3<f64>,
    half_size: [f64; 2],
    phase_rate_rad_s: f64,
}

impl ClosedCurve for Lemniscate {
    fn period_s(&self) -> f64 {
        TAU / self.phase_rate_rad_s
    }

    fn evaluate(&self, t_s: f64) -> Derivatives<3> {
        let w = self.phase_rate_rad_s;
        let [a, b] = self.half_size;
        let mut d = [Vector3::zeros(); 5];
        // d^n/dt^n sin(k w t) = (k w)^n sin(k w t + n pi / 2).
        for (order, value) in d.iter_mut().enumerate() {
            let shift = order as f64 * FRAC_PI_2;
            let n = order as i32;
            value.x = a * w.powi(n) * (w * t_s + shift).sin();
            value.y = b * (2.0 * w).powi(n) * (2.0 * w * t_s + shift).sin();
        }
        d[0] += self.center;
        d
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

    fn params(heading: Heading) -> Figure8Params {
        Figure8Params {
            center_m: [0.1, 0.0, 1.3],
            size_m: [4.0, 2.4],
            speed_m_s: 1.8,
            heading,
        }
    }

    #[test]
    fn figure8_derivatives_match_finite_differences() {
        for heading in [Heading::Constant { yaw_rad: 2.0 }, Heading::Forward] {
            let figure = Figure8::new(&params(heading), &arena_volume()).expect("fits the arena");
            let times = seeded_times(3, 0.0, 3.0 * figure.period_s(), 500);
            assert_derivatives_match_finite_differences(&figure, &times, "figure8", 1e-6);
        }
    }

    #[test]
    fn figure8_mean_speed_is_the_requested_speed_and_extent_is_the_size() {
        let figure =
            Figure8::new(&params(Heading::Forward), &arena_volume()).expect("fits the arena");
        let measured = mean_speed(&figure, figure.period_s());
        assert!(
            (measured / 1.8 - 1.0).abs() < 0.02,
            "mean speed {measured} m/s"
        );
        let samples = sample_1khz(&figure, figure.period_s());
        let extent = |axis: usize| {
            let values = samples.iter().map(|s| s.position[axis]);
            values.clone().fold(f64::MIN, f64::max) - values.fold(f64::MAX, f64::min)
        };
        assert!((extent(0) - 4.0).abs() < 1e-4 && (extent(1) - 2.4).abs() < 1e-4);
    }

    #[test]
    fn figure8_forward_heading_follows_the_velocity() {
        let figure =
            Figure8::new(&params(Heading::Forward), &arena_volume()).expect("fits the arena");
        assert_heading_follows_velocity(&figure, 3.0 * figure.period_s(), "figure8", 1000);
        // A figure-8 turns one way, then the other: no net yaw per lap.
        let gained = figure.sample(figure.period_s()).yaw - figure.sample(0.0).yaw;
        assert!(gained.abs() < 1e-9, "{gained}");
    }

    #[test]
    fn figure8_outside_the_volume_is_refused() {
        let wide = Figure8Params {
            size_m: [6.0, 2.0],
            ..params(Heading::Forward)
        };
        assert!(matches!(
            Figure8::new(&wide, &arena_volume()),
            Err(TrajectoryError::OutsideVolume {
                trajectory: "figure8",
                ..
            })
        ));
    }

    #[test]
    fn figure8_params_read_from_scenario_toml() {
        let text = "center_m = [0.0, 0.0, 1.5]\nsize_m = [4.0, 2.0]\nspeed_m_s = 1.5\nheading = \"forward\"\n";
        let read: Figure8Params = from_toml(text).expect("the scenario's keys");
        assert_eq!(
            read,
            Figure8Params {
                center_m: [0.0, 0.0, 1.5],
                size_m: [4.0, 2.0],
                speed_m_s: 1.5,
                heading: Heading::Forward,
            }
        );
        assert_eq!(from_toml::<Figure8Params>(""), Ok(Figure8Params::default()));
        assert_toml_round_trip(&read);
        assert_toml_round_trip(&Figure8Params {
            heading: Heading::Constant { yaw_rad: 0.25 },
            ..read
        });
        assert_toml_rejects_key::<Figure8Params>("width_m = 4.0\n", "width_m");
    }
}
