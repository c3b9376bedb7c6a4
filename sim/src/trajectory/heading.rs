//! Reference yaw: constant, along the horizontal velocity ("forward"), or
//! fitted to a recording.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use super::bspline::UniformBSpline;
use super::{Derivatives, TrajectoryError};

/// Horizontal speed, m/s, from which [`Heading::Forward`] points exactly
/// along the horizontal velocity (for a path whose top horizontal speed
/// `v_top` is below `0.625 m/s`, from `0.8 v_top` instead).
pub const FORWARD_FULL_SPEED_M_S: f64 = 0.5;

/// Share of a slow path's top horizontal speed used as its full speed.
const FULL_SPEED_SHARE_OF_TOP: f64 = 0.8;

/// Time over which a slow stretch's entry (exit) yaw rate and acceleration
/// relax to zero, s.
const RELAX_S: f64 = 0.3;

/// Step of the table that unwraps the forward yaw and marks the slow
/// stretches, s. Above the full speed the direction turns by at most
/// `|a| / 0.5 m/s * step` rad per step, far below pi, so choosing the branch
/// nearest the tabulated one is safe.
const FORWARD_TABLE_STEP_S: f64 = 0.002;

/// How a parametric trajectory chooses its yaw (heading of body x about
/// world z). Serialised snake_case: `heading = "forward"` or
/// `heading = { constant = { yaw_rad = 1.57 } }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Heading {
    /// A fixed yaw, rad.
    Constant {
        /// Yaw, rad (default 0: body x along world x).
        #[serde(default)]
        yaw_rad: f64,
    },
    /// Yaw along the horizontal velocity, `atan2(vy, vx)`, unwrapped, with
    /// analytic rate `(vx ay - vy ax) / (vx^2 + vy^2)` and its derivative,
    /// wherever the horizontal speed is at least the full speed
    /// `v_full = min(0.5 m/s, 0.8 v_top)` ([`FORWARD_FULL_SPEED_M_S`];
    /// `v_top` is the path's top horizontal speed). Through each stretch
    /// slower than that, where the direction is undefined (at rest) or turns
    /// too fast, the yaw is a C2 transition in time instead: the forward
    /// yaw's state (value, rate, acceleration) at the stretch's entry,
    /// extrapolated with its rate and acceleration relaxing to zero over
    /// 0.3 s, cross-fades with a quintic smoothstep over the whole stretch
    /// into the same construction run back from the exit, turning the short
    /// way (at most pi). Before the first and after the last fast instant
    /// of an open path the yaw relaxes from, or towards, that instant's
    /// state and holds. Yaw, rate and acceleration are continuous; a turn of
    /// `dpsi` during a slow stretch of `T` seconds peaks at about
    /// `1.9 dpsi / T` rad/s (the quintic smoothstep's peak slope). A path
    /// that never moves horizontally holds yaw 0.
    Forward,
}

impl Default for Heading {
    /// Constant yaw 0.
    fn default() -> Self {
        Self::Constant { yaw_rad: 0.0 }
    }
}

/// The time domain a forward-yaw table covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Domain {
    /// The curve repeats with this period, s.
    Periodic(f64),
    /// The curve runs over `[0, duration]`, s, and stands still outside.
    Open(f64),
}

/// A yaw profile ready to evaluate: `[yaw, yaw_rate, yaw_acceleration]` in
/// rad, rad/s, rad/s^2.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum YawProfile {
    /// A fixed yaw, rad.
    Constant(f64),
    /// Along the horizontal velocity (see [`Heading::Forward`]).
    Forward(ForwardYaw),
    /// A spline of unwrapped yaw over `[0, duration]`, held outside.
    Fitted(UniformBSpline<1>),
}

impl YawProfile {
    /// Builds the profile for `heading` along a curve whose derivatives are
    /// `curve(t)` over `domain`; `field` names the heading in errors.
    pub(crate) fn new(
        heading: Heading,
        domain: Domain,
        curve: impl Fn(f64) -> Derivatives<3>,
        field: &'static str,
    ) -> Result<Self, TrajectoryError> {
        match heading {
            Heading::Constant { yaw_rad } => constant_yaw(yaw_rad, field).map(Self::Constant),
            Heading::Forward => {
                Ok(ForwardYaw::new(domain, curve).map_or(Self::Constant(0.0), Self::Forward))
            }
        }
    }

    /// `[yaw, yaw_rate, yaw_acceleration]` at `t_s`, given the curve's
    /// derivatives `curve` at that time.
    pub(crate) fn evaluate(&self, t_s: f64, curve: &Derivatives<3>) -> [f64; 3] {
        match self {
            Self::Constant(yaw) => [*yaw, 0.0, 0.0],
            Self::Forward(table) => table.evaluate(t_s, curve),
            Self::Fitted(spline) => {
                let d = spline.evaluate(t_s);
                if (0.0..=spline.duration_s()).contains(&t_s) {
                    [d[0][0], d[1][0], d[2][0]]
                } else {
                    [d[0][0], 0.0, 0.0]
                }
            }
        }
    }
}

/// The yaw of a constant heading, rad, which must be finite; `field` names
/// the heading in errors.
pub(crate) fn constant_yaw(yaw_rad: f64, field: &'static str) -> Result<f64, TrajectoryError> {
    if yaw_rad.is_finite() {
        Ok(yaw_rad)
    } else {
        Err(TrajectoryError::InvalidParameter {
            field,
            value: yaw_rad.to_string(),
            expected: "a finite constant yaw_rad",
        })
    }
}

/// `angle + 2 pi k` closest to `reference`.
pub(crate) fn nearest_branch(angle: f64, reference: f64) -> f64 {
    angle + TAU * ((reference - angle) / TAU).round()
}

/// `[yaw, yaw_rate, yaw_acceleration]`, rad, rad/s, rad/s^2.
type YawState = [f64; 3];

/// The quintic smoothstep `6u^5 - 15u^4 + 10u^3` of `u` clamped to [0, 1]
/// (C2: zero first and second derivatives at both ends), with its first two
/// derivatives in `u`.
fn smoothstep(u: f64) -> [f64; 3] {
    let u = u.clamp(0.0, 1.0);
    [
        u * u * u * (10.0 - 15.0 * u + 6.0 * u * u),
        30.0 * u * u * (1.0 - u) * (1.0 - u),
        60.0 * u * (1.0 - u) * (1.0 - 2.0 * u),
    ]
}

/// The horizontal velocity direction of `curve`, on the branch nearest
/// `reference`, with its rate and acceleration; `None` at zero horizontal
/// speed.
fn direction_state(curve: &Derivatives<3>, reference: f64) -> Option<YawState> {
    let [_, v, a, j, _] = curve;
    let speed_sq = v.x * v.x + v.y * v.y;
    if speed_sq <= 0.0 || speed_sq.is_nan() {
        return None;
    }
    let cross = v.x * a.y - v.y * a.x;
    let cross_rate = v.x * j.y - v.y * j.x;
    let v_dot_a = v.x * a.x + v.y * a.y;
    Some([
        nearest_branch(v.y.atan2(v.x), reference),
        cross / speed_sq,
        cross_rate / speed_sq - 2.0 * cross * v_dot_a / (speed_sq * speed_sq),
    ])
}

/// The yaw state extrapolated `delta` s ahead of `state` with its rate and
/// acceleration relaxing to zero over [`RELAX_S`]:
/// `yaw + (r d + c d^2) (1 - d / L)^3` for `d < L`, then `yaw`, with
/// `c = acc / 2 + 3 r / L` so that the value, rate and acceleration match at
/// `d = 0` and all three are continuous at `d = L`. Derivatives are in `d`.
fn relax(state: &YawState, delta: f64) -> YawState {
    let [yaw, rate, acceleration] = *state;
    let d = delta.max(0.0);
    if d >= RELAX_S {
        return [yaw, 0.0, 0.0];
    }
    let q = 1.0 - d / RELAX_S;
    let c = 0.5 * acceleration + 3.0 * rate / RELAX_S;
    let (p, dp, d2p) = (rate * d + c * d * d, rate + 2.0 * c * d, 2.0 * c);
    [
        yaw + p * q * q * q,
        dp * q * q * q - 3.0 * p * q * q / RELAX_S,
        d2p * q * q * q - 6.0 * dp * q * q / RELAX_S + 6.0 * p * q / (RELAX_S * RELAX_S),
    ]
}

/// A stretch of a path slower than the full speed, with the time (table
/// time, s) and forward-yaw state of the fast instants around it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum SlowStretch {
    /// Between two fast instants: cross-fade from the entry to the exit.
    Between {
        entry: (f64, YawState),
        exit: (f64, YawState),
    },
    /// At the start of an open path, before its first fast instant.
    Before { exit: (f64, YawState) },
    /// At the end of an open path, after its last fast instant.
    After { entry: (f64, YawState) },
}

impl SlowStretch {
    fn evaluate(&self, t_s: f64) -> YawState {
        let from_entry = |(t0, state): (f64, YawState)| relax(&state, t_s - t0);
        let from_exit = |(t1, state): (f64, YawState)| {
            // Run back in time from the exit: d/dt = -d/d(delta).
            let [yaw, rate, acceleration] = relax(&[state[0], -state[1], state[2]], t1 - t_s);
            [yaw, -rate, acceleration]
        };
        match *self {
            Self::Before { exit } => from_exit(exit),
            Self::After { entry } => from_entry(entry),
            Self::Between { entry, exit } => {
                let (a, b) = (from_entry(entry), from_exit(exit));
                let duration = exit.0 - entry.0;
                let [w, dw, d2w] = smoothstep((t_s - entry.0) / duration);
                let (dw, d2w) = (dw / duration, d2w / (duration * duration));
                [
                    a[0] + w * (b[0] - a[0]),
                    a[1] + w * (b[1] - a[1]) + dw * (b[0] - a[0]),
                    a[2] + w * (b[2] - a[2]) + 2.0 * dw * (b[1] - a[1]) + d2w * (b[0] - a[0]),
                ]
            }
        }
    }
}

/// What the forward yaw does over one step of the table.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    /// Fast at both ends: the velocity direction, on the branch nearest
    /// `branch_rad`.
    Direction { branch_rad: f64 },
    /// Part of slow stretch number `stretch`.
    Slow { stretch: usize },
}

/// How the table continues outside its time range.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Ends {
    /// The table covers one period from its origin; each later lap adds
    /// `lap_gain_rad` (a multiple of 2 pi), and `yaw_offset_rad` puts the
    /// yaw at `t = 0` in [-pi, pi].
    Periodic {
        period_s: f64,
        lap_gain_rad: f64,
        yaw_offset_rad: f64,
    },
    /// The table covers `[0, duration_s]`; before and after, the yaw holds
    /// `start_rad` and `end_rad`.
    Open {
        duration_s: f64,
        start_rad: f64,
        end_rad: f64,
    },
}

/// The forward yaw of a curve. `atan2` gives the direction only modulo
/// 2 pi, and a slow stretch needs the fast states around it, so both are
/// tabulated once at construction every [`FORWARD_TABLE_STEP_S`]; a sample
/// then costs one table lookup and the analytic formulas. The table's
/// origin is `0` for an open path and the fastest instant of a periodic
/// one (so that no slow stretch wraps around the table).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ForwardYaw {
    origin_s: f64,
    step_s: f64,
    steps: Vec<Step>,
    stretches: Vec<SlowStretch>,
    ends: Ends,
}

impl ForwardYaw {
    /// The table for `curve` over `domain`; `None` if the curve never moves
    /// horizontally.
    fn new(domain: Domain, curve: impl Fn(f64) -> Derivatives<3>) -> Option<Self> {
        let length = match domain {
            Domain::Periodic(period) | Domain::Open(period) => period,
        };
        let count = (length / FORWARD_TABLE_STEP_S).ceil().max(1.0) as usize;
        let step_s = length / count as f64;
        let origin_s = match domain {
            Domain::Periodic(_) => {
                let (fastest, _) = (0..count)
                    .map(|k| curve(k as f64 * step_s)[1].xy().norm())
                    .enumerate()
                    .fold((0, f64::NEG_INFINITY), |best, (k, speed)| {
                        if speed > best.1 { (k, speed) } else { best }
                    });
                fastest as f64 * step_s
            }
            Domain::Open(_) => 0.0,
        };
        // Grid points 0..=count; point `count` closes the period or ends the path.
        let derivatives: Vec<Derivatives<3>> = (0..=count)
            .map(|k| curve(origin_s + k as f64 * step_s))
            .collect();
        let speeds: Vec<f64> = derivatives.iter().map(|d| d[1].xy().norm()).collect();
        let top_speed = speeds.iter().fold(0.0_f64, |top, &s| top.max(s));
        if top_speed <= 0.0 || top_speed.is_nan() {
            return None;
        }
        let full_speed = FORWARD_FULL_SPEED_M_S.min(FULL_SPEED_SHARE_OF_TOP * top_speed);
        // Forward-yaw state at each fast grid point, unwrapped along them.
        let mut reference = 0.0;
        let fast: Vec<Option<YawState>> = derivatives
            .iter()
            .zip(&speeds)
            .map(|(d, &speed)| {
                let state = direction_state(d, reference).filter(|_| speed >= full_speed)?;
                reference = state[0];
                Some(state)
            })
            .collect();
        let mut steps = Vec::with_capacity(count);
        let mut stretches = Vec::new();
        let mut k = 0;
        while k < count {
            if let (Some(state), Some(_)) = (fast[k], fast[k + 1]) {
                steps.push(Step::Direction {
                    branch_rad: state[0],
                });
                k += 1;
                continue;
            }
            let time = |i: usize| origin_s + i as f64 * step_s;
            let exit = (k + 1..=count).find_map(|i| fast[i].map(|state| (i, (time(i), state))));
            let entry = fast[k].map(|state| (time(k), state));
            let stretch = match (entry, exit) {
                (Some(entry), Some((_, exit))) => SlowStretch::Between { entry, exit },
                (None, Some((_, exit))) => SlowStretch::Before { exit },
                (Some(entry), None) => SlowStretch::After { entry },
                // No fast point at all; cannot happen, as the fastest is.
                (None, None) => return None,
            };
            let end = exit.map_or(count, |(i, _)| i);
            steps.extend(std::iter::repeat_n(
                Step::Slow {
                    stretch: stretches.len(),
                },
                end - k,
            ));
            stretches.push(stretch);
            k = end;
        }
        let mut table = Self {
            origin_s,
            step_s,
            steps,
            stretches,
            ends: Ends::Open {
                duration_s: length,
                start_rad: 0.0,
                end_rad: 0.0,
            },
        };
        table.ends = match domain {
            Domain::Periodic(period_s) => {
                let closing = fast[count].map_or(0.0, |state| state[0]);
                let opening = fast[0].map_or(0.0, |state| state[0]);
                let lap_gain_rad = TAU * ((closing - opening) / TAU).round();
                table.ends = Ends::Periodic {
                    period_s,
                    lap_gain_rad,
                    yaw_offset_rad: 0.0,
                };
                let at_zero = table.evaluate(0.0, &curve(0.0))[0];
                Ends::Periodic {
                    period_s,
                    lap_gain_rad,
                    yaw_offset_rad: -TAU * (at_zero / TAU).round(),
                }
            }
            Domain::Open(duration_s) => Ends::Open {
                duration_s,
                start_rad: table.inside(0, 0.0, &derivatives[0], 0.0)[0],
                end_rad: table.inside(count - 1, duration_s, &derivatives[count], 0.0)[0],
            },
        };
        Some(table)
    }

    /// The yaw state at table time `t_s` in step `k`, `offset` added.
    fn inside(&self, k: usize, t_s: f64, curve: &Derivatives<3>, offset: f64) -> YawState {
        match self.steps[k] {
            Step::Direction { branch_rad } => direction_state(curve, branch_rad + offset)
                .unwrap_or([branch_rad + offset, 0.0, 0.0]),
            Step::Slow { stretch } => {
                let [yaw, rate, acceleration] = self.stretches[stretch].evaluate(t_s);
                [yaw + offset, rate, acceleration]
            }
        }
    }

    /// `[yaw, yaw_rate, yaw_acceleration]` at `t_s` given the curve's
    /// derivatives there.
    fn evaluate(&self, t_s: f64, curve: &Derivatives<3>) -> YawState {
        let last = self.steps.len() - 1;
        match self.ends {
            Ends::Open {
                duration_s,
                start_rad,
                end_rad,
            } => {
                if t_s < 0.0 {
                    [start_rad, 0.0, 0.0]
                } else if t_s > duration_s {
                    [end_rad, 0.0, 0.0]
                } else {
                    let k = ((t_s / self.step_s) as usize).min(last);
                    self.inside(k, t_s, curve, 0.0)
                }
            }
            Ends::Periodic {
                period_s,
                lap_gain_rad,
                yaw_offset_rad,
            } => {
                let whole = ((t_s - self.origin_s) / self.step_s).floor();
                let lap = (whole / self.steps.len() as f64).floor();
                let k = ((whole - lap * self.steps.len() as f64).max(0.0) as usize).min(last);
                self.inside(
                    k,
                    t_s - lap * period_s,
                    curve,
                    lap * lap_gain_rad + yaw_offset_rad,
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::*;
    use crate::trajectory::Trajectory;
    use crate::trajectory::lapped::Lapped;
    use crate::trajectory::spline_loop::SplineLoop;
    use crate::trajectory::testing::{
        assert_derivatives_match_finite_differences, sample_1khz, seeded_times,
    };
    use nalgebra::Vector3;
    use serde::de::IntoDeserializer;
    use serde::de::value::{Error as ValueError, StrDeserializer};

    /// Spans per leg of [`stop_and_turn_loop`]: six of rest, three moving.
    const SPANS_PER_LEG: f64 = 9.0;

    /// A closed path at 1 m/s mean speed that rests at A, runs +x to B,
    /// rests, runs +y to C, rests, and runs diagonally back to A (six equal
    /// control points make a span stand still).
    fn stop_and_turn_loop() -> Lapped<SplineLoop> {
        let a = Vector3::new(0.0, 0.0, 1.0);
        let b = Vector3::new(3.0, 0.0, 1.0);
        let c = Vector3::new(3.0, 3.0, 1.0);
        let mut points = Vec::new();
        for (from, to) in [(a, b), (b, c), (c, a)] {
            points.extend(std::iter::repeat_n(from, 6));
            points.extend((1..4).map(|k| from + (to - from) * (k as f64 / 4.0)));
        }
        Lapped::new(
            SplineLoop::even_knots(points, 1.0),
            Heading::Forward,
            "test.heading",
        )
        .expect("valid loop")
    }

    #[test]
    fn forward_yaw_turns_the_short_way_during_stops_and_unwraps_per_lap() {
        let path = stop_and_turn_loop();
        let period = path.period_s();
        let span = period / (3.0 * SPANS_PER_LEG);
        // The spline stands still through span 9 (at B) and 18 (at C).
        let rest_b = 9.5 * span;
        let rest_c = 18.5 * span;
        assert!(path.sample(rest_b).velocity.norm() < 1e-12);
        // Legs head 0, pi / 2, then 5 pi / 4 (a 3/4 pi turn left, not 5/4
        // pi right); during each rest the yaw turns smoothly between them.
        let mid_leg = |leg: f64| path.sample((leg * SPANS_PER_LEG + 7.0) * span).yaw;
        assert!(mid_leg(0.0).abs() < 1e-9, "{}", mid_leg(0.0));
        assert!((mid_leg(1.0) - PI / 2.0).abs() < 1e-9, "{}", mid_leg(1.0));
        assert!((mid_leg(2.0) - 1.25 * PI).abs() < 1e-9, "{}", mid_leg(2.0));
        let at_b = path.sample(rest_b).yaw;
        let at_c = path.sample(rest_c).yaw;
        assert!(at_b > 0.1 && at_b < PI / 2.0 - 0.1, "{at_b}");
        assert!(at_c > PI / 2.0 + 0.1 && at_c < 1.25 * PI - 0.1, "{at_c}");
        // One lap gains 2 pi; yaw starts in [-pi, pi].
        let gained = path.sample(period + rest_b).yaw - at_b;
        assert!((gained - TAU).abs() < 1e-9, "{gained}");
        assert!(path.sample(0.0).yaw.abs() <= PI);
        // Continuous at 1 kHz over two laps, turn rate bounded by the
        // C2 minimum for a 3/4 pi turn in a rest of about two spans.
        let samples = sample_1khz(&path, 2.0 * period);
        assert!(samples.len() > 1000);
        let rate_bound = 2.0 * 0.75 * PI / (2.0 * span);
        for (k, pair) in samples.windows(2).enumerate() {
            assert!(
                (pair[1].yaw - pair[0].yaw).abs() < rate_bound * 1e-3,
                "t = {} ms: {pair:?}",
                k + 1
            );
            assert!(
                pair[1].yaw_rate.abs() < rate_bound,
                "t = {} ms: rate {}",
                k + 1,
                pair[1].yaw_rate
            );
        }
    }

    #[test]
    fn forward_yaw_derivatives_match_finite_differences_through_stops() {
        let path = stop_and_turn_loop();
        let times = seeded_times(9, -1.0, 2.0 * path.period_s(), 1000);
        assert_derivatives_match_finite_differences(&path, &times, "stop and turn", 1e-5);
    }

    #[test]
    fn relaxed_extrapolation_matches_the_state_and_settles_smoothly() {
        let state = [0.3, 2.0, -5.0];
        assert_eq!(relax(&state, 0.0), state);
        assert_eq!(relax(&state, RELAX_S + 0.1), [0.3, 0.0, 0.0]);
        let below = relax(&state, RELAX_S - 1e-9);
        for order in 0..3 {
            assert!(
                (below[order] - [0.3, 0.0, 0.0][order]).abs() < 1e-6,
                "order {order}: {below:?}"
            );
        }
    }

    #[test]
    fn headings_deserialise_from_snake_case_and_default_to_yaw_zero() {
        let forward: StrDeserializer<'_, ValueError> = "forward".into_deserializer();
        assert_eq!(Heading::deserialize(forward), Ok(Heading::Forward));
        assert_eq!(Heading::default(), Heading::Constant { yaw_rad: 0.0 });
    }

    #[test]
    fn nearest_branch_picks_the_closest_multiple() {
        assert!((nearest_branch(3.0, -3.0) - (3.0 - TAU)).abs() < 1e-15);
        assert!((nearest_branch(0.1, 4.0 * TAU) - (0.1 + 4.0 * TAU)).abs() < 1e-12);
    }
}
