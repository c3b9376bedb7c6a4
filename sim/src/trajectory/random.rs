//! A seeded random loop through the flight volume, flown at constant speed
//! within bounds on acceleration, forward yaw rate and yaw acceleration.

use std::f64::consts::TAU;

use nalgebra::{Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::arc_length::ArcLengthLoop;
use super::lapped::Lapped;
use super::spline_loop::SplineLoop;
use super::{FlatState, FlightVolume, Heading, Trajectory, TrajectoryError, require_positive};

/// Waypoint sets drawn before giving up on the dynamic bounds.
const MAX_DRAWS: usize = 100;

/// Random part of each turn of the walk, as a share of the mean turn `2 pi
/// / waypoint_count`, times a smoothed uniform number in [-1, 1] (less its
/// mean): large enough for turns both ways, small enough that few draws
/// break the yaw-acceleration bound at 12 waypoints and 1.2 m/s.
const TURN_JITTER: f64 = 1.5;

/// Range of the walk's step lengths before the walk is closed, relative.
const STEP_RANGE: (f64, f64) = (0.6, 1.4);

/// Largest gap between the ends of the walk before it is closed, as a share
/// of its length: closing a wider one would bend its steps too much.
const MAX_GAP_SHARE: f64 = 0.25;

/// Shortest step of the closed walk, as a share of its mean step: shorter
/// steps would make tight corners.
const MIN_STEP_SHARE: f64 = 0.4;

/// Largest climb or descent per unit of horizontal distance of a step
/// before the walk is closed (about 17 degrees; at most twice that once
/// the mean slope is removed), so that the horizontal speed, which forward
/// heading follows, stays above 85 % of the speed.
const MAX_SLOPE: f64 = 0.3;

/// Arc length between the samples that check the dynamic bounds, m: a turn
/// at the bounds (radius at least `v^2 / a_max`, 0.36 m at 1.2 m/s and
/// 4 m/s^2) spans a hundred samples or more.
const CHECK_STEP_M: f64 = 0.005;

/// Scenario parameters of a random loop. Omitted fields take the defaults:
/// 12 waypoints, speed 1 m/s, seed 0, margin 0.2 m, acceleration at most
/// 4 m/s^2, forward yaw rate at most 2.5 rad/s and yaw acceleration at most
/// 6 rad/s^2, constant yaw 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomParams {
    /// Number of random waypoints per lap (at least 6).
    pub waypoint_count: usize,
    /// Speed along the loop, m/s (constant).
    pub speed_m_s: f64,
    /// Seed of the ChaCha8 generator that draws the waypoints: the same seed
    /// gives the same trajectory bit for bit with the same build and
    /// platform. The generator's stream is the same everywhere, but the walk
    /// turns with `sin` and `cos`, whose last bits may differ between math
    /// libraries.
    pub seed: u64,
    /// Distance kept from every face of the flight volume, m (>= 0).
    pub margin_m: f64,
    /// Largest acceleration along the loop, m/s^2 (at constant speed `v`
    /// it is `v^2` times the curvature).
    pub max_acceleration_m_s2: f64,
    /// Largest yaw rate that forward heading needs along the loop, rad/s:
    /// `|(v x a)_z| / |v_xy|^2`, the rate at which the horizontal velocity
    /// turns. Checked whatever the heading, like the other bounds, so a seed
    /// gives the same loop with every heading.
    pub max_yaw_rate_rad_s: f64,
    /// Largest yaw acceleration that forward heading needs along the loop,
    /// rad/s^2: the time derivative of the yaw rate above, `(v x j)_z /
    /// |v_xy|^2 - 2 yaw_rate (v_xy . a_xy) / |v_xy|^2`. The default, 6
    /// rad/s^2, leaves a third of the hummingbird's yaw authority (about 9
    /// rad/s^2) to feedback.
    pub max_yaw_acceleration_rad_s2: f64,
    /// Yaw. Forward heads along the horizontal velocity.
    pub heading: Heading,
}

impl Default for RandomParams {
    fn default() -> Self {
        Self {
            waypoint_count: 12,
            speed_m_s: 1.0,
            seed: 0,
            margin_m: 0.2,
            max_acceleration_m_s2: 4.0,
            max_yaw_rate_rad_s: 2.5,
            max_yaw_acceleration_rad_s2: 6.0,
            heading: Heading::default(),
        }
    }
}

/// A closed uniform quintic B-spline (C4) shaped by `waypoint_count` random
/// waypoints (its control points), flown at the constant speed `speed_m_s`
/// (arc-length parametrisation, with analytic derivatives up to snap),
/// repeating.
///
/// The waypoints are the corners of a smooth random walk drawn from the
/// seeded generator. Its heading turns by one full turn per lap (either
/// way, at random), the `k`-th turn `2 pi / n (1 + 1.5 x_k)` with `x` a
/// uniform random sequence in [-1, 1] averaged around the loop with its
/// neighbours (weights 1/4, 1/2, 1/4) less its mean; its steps are 0.6 to
/// 1.4 long, relative. It is closed as a bridge, the gap between its ends
/// spread over the steps in proportion to their lengths; a walk whose gap
/// exceeds a quarter of its length, or whose closed steps include one
/// shorter than 0.4 of their mean, is drawn again. The walk is scaled
/// (uniformly in x and y) to span the flight volume shrunk by `margin_m` on
/// its tighter horizontal axis and placed at random along the other; it
/// climbs or descends by up to 0.3 m per metre of each step (less the mean
/// slope, so that it closes), flattened if need be to the shrunk volume's
/// height and placed at random in it. The spline approximates (does not
/// interpolate) its waypoints and, by the B-spline convex-hull property,
/// never leaves their convex hull, so it stays inside the shrunk volume at
/// every instant.
///
/// A draw is kept only if, at the requested speed, its acceleration, forward
/// yaw rate and forward yaw acceleration stay within their bounds (checked
/// every 5 mm of the loop); otherwise the next waypoint set is drawn from
/// the same generator, up to 100 draws.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomLoop {
    path: Lapped<SplineLoop>,
}

impl RandomLoop {
    /// Draws waypoint sets until one meets the bounds and builds its loop.
    /// Fails if a parameter is out of range, or with
    /// [`TrajectoryError::RandomLoopTooDemanding`] if none of 100 draws
    /// meets the bounds.
    pub fn new(params: &RandomParams, volume: &FlightVolume) -> Result<Self, TrajectoryError> {
        if params.waypoint_count < 6 {
            return Err(TrajectoryError::InvalidParameter {
                field: "random.waypoint_count",
                value: params.waypoint_count.to_string(),
                expected: "at least 6 (one quintic span needs six)",
            });
        }
        let speed = require_positive("random.speed_m_s", params.speed_m_s)?;
        let bounds = Demand {
            acceleration_m_s2: require_positive(
                "random.max_acceleration_m_s2",
                params.max_acceleration_m_s2,
            )?,
            yaw_rate_rad_s: require_positive(
                "random.max_yaw_rate_rad_s",
                params.max_yaw_rate_rad_s,
            )?,
            yaw_acceleration_rad_s2: require_positive(
                "random.max_yaw_acceleration_rad_s2",
                params.max_yaw_acceleration_rad_s2,
            )?,
        };
        let margin = params.margin_m;
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(TrajectoryError::InvalidParameter {
                field: "random.margin_m",
                value: margin.to_string(),
                expected: "a finite number >= 0",
            });
        }
        let inner = FlightVolume {
            min: volume.min.add_scalar(margin),
            max: volume.max.add_scalar(-margin),
        };
        volume.validate()?;
        if inner.validate().is_err() {
            return Err(TrajectoryError::InvalidParameter {
                field: "random.margin_m",
                value: margin.to_string(),
                expected: "less than half the flight volume's smallest size",
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        let mut closest: Option<Demand> = None;
        for _ in 0..MAX_DRAWS {
            let Some(path) = random_walk(&mut rng, params.waypoint_count, &inner)
                .and_then(|waypoints| ArcLengthLoop::new(waypoints, speed))
            else {
                continue;
            };
            let demand = Demand::of(&path);
            if demand.within(&bounds) {
                return Ok(Self {
                    path: Lapped::new(
                        SplineLoop::ConstantSpeed(path),
                        params.heading,
                        "random.heading",
                    )?,
                });
            }
            if closest.is_none_or(|best| demand.excess(&bounds) < best.excess(&bounds)) {
                closest = Some(demand);
            }
        }
        let closest = closest.unwrap_or(Demand {
            acceleration_m_s2: f64::INFINITY,
            yaw_rate_rad_s: f64::INFINITY,
            yaw_acceleration_rad_s2: f64::INFINITY,
        });
        Err(TrajectoryError::RandomLoopTooDemanding {
            draws: MAX_DRAWS,
            seed: params.seed,
            speed_m_s: speed,
            max_acceleration_m_s2: bounds.acceleration_m_s2,
            max_yaw_rate_rad_s: bounds.yaw_rate_rad_s,
            max_yaw_acceleration_rad_s2: bounds.yaw_acceleration_rad_s2,
            closest_acceleration_m_s2: closest.acceleration_m_s2,
            closest_yaw_rate_rad_s: closest.yaw_rate_rad_s,
            closest_yaw_acceleration_rad_s2: closest.yaw_acceleration_rad_s2,
        })
    }

    /// Time of one lap, s.
    pub fn period_s(&self) -> f64 {
        self.path.period_s()
    }

    /// The random waypoints (the spline's control points), world frame, m.
    pub fn waypoints(&self) -> &[Vector3<f64>] {
        self.path.curve().control_points()
    }
}

impl Trajectory for RandomLoop {
    fn sample(&self, t_s: f64) -> FlatState {
        self.path.sample(t_s)
    }
}

/// The peaks of the bounded quantities along a loop.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Demand {
    /// Largest acceleration, m/s^2.
    acceleration_m_s2: f64,
    /// Largest forward yaw rate, rad/s (infinite where the loop moves
    /// vertically).
    yaw_rate_rad_s: f64,
    /// Largest forward yaw acceleration, rad/s^2 (likewise).
    yaw_acceleration_rad_s2: f64,
}

impl Demand {
    /// The peaks along `path`, sampled every [`CHECK_STEP_M`] of one lap.
    fn of(path: &ArcLengthLoop) -> Self {
        let samples = (path.length_m() / CHECK_STEP_M).ceil() as usize;
        let mut peak = Self {
            acceleration_m_s2: 0.0,
            yaw_rate_rad_s: 0.0,
            yaw_acceleration_rad_s2: 0.0,
        };
        for k in 0..samples {
            let d = path.evaluate(path.period_s() * k as f64 / samples as f64);
            let (v, a, j) = (d[1], d[2], d[3]);
            let horizontal_squared = v.x * v.x + v.y * v.y;
            let (yaw_rate, yaw_acceleration) = if horizontal_squared > 0.0 {
                let rate = (v.x * a.y - v.y * a.x) / horizontal_squared;
                let along = v.x * a.x + v.y * a.y;
                let acceleration =
                    (v.x * j.y - v.y * j.x - 2.0 * rate * along) / horizontal_squared;
                (rate.abs(), acceleration.abs())
            } else {
                (f64::INFINITY, f64::INFINITY)
            };
            peak = Self {
                acceleration_m_s2: peak.acceleration_m_s2.max(a.norm()),
                yaw_rate_rad_s: peak.yaw_rate_rad_s.max(yaw_rate),
                yaw_acceleration_rad_s2: peak.yaw_acceleration_rad_s2.max(yaw_acceleration),
            };
        }
        peak
    }

    /// Whether every peak is within its bound in `bounds`.
    fn within(&self, bounds: &Self) -> bool {
        self.excess(bounds) <= 1.0
    }

    /// The largest ratio of a peak to its bound.
    fn excess(&self, bounds: &Self) -> f64 {
        (self.acceleration_m_s2 / bounds.acceleration_m_s2)
            .max(self.yaw_rate_rad_s / bounds.yaw_rate_rad_s)
            .max(self.yaw_acceleration_rad_s2 / bounds.yaw_acceleration_rad_s2)
    }
}

/// Draws the `count` waypoints of a closed smooth random walk inside
/// `inner` (see [`RandomLoop`]); `None` if the walk strays too far to be
/// closed gently or has a step shorter than [`MIN_STEP_SHARE`] of the mean
/// once closed. Every draw consumes the same amount of the generator, kept
/// or not.
fn random_walk(
    rng: &mut ChaCha8Rng,
    count: usize,
    inner: &FlightVolume,
) -> Option<Vec<Vector3<f64>>> {
    let direction = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let start_heading = rng.random_range(0.0..TAU);
    let noise: Vec<f64> = (0..count).map(|_| rng.random_range(-1.0..1.0)).collect();
    let lengths: Vec<f64> = (0..count)
        .map(|_| rng.random_range(STEP_RANGE.0..STEP_RANGE.1))
        .collect();
    let slopes: Vec<f64> = (0..count)
        .map(|_| rng.random_range(-MAX_SLOPE..MAX_SLOPE))
        .collect();
    let placement = Vector3::from_fn(|_, _| rng.random_range(0.0..1.0));

    // Turns: the mean turn plus a smooth random part (the noise averaged
    // with its neighbours around the loop, less its mean so that the turns
    // add up to exactly one full turn).
    let smoothed: Vec<f64> = (0..count)
        .map(|k| {
            0.25 * noise[(k + count - 1) % count] + 0.5 * noise[k] + 0.25 * noise[(k + 1) % count]
        })
        .collect();
    let mean_noise = smoothed.iter().sum::<f64>() / count as f64;
    let mean_turn = TAU / count as f64;
    let mut heading = start_heading;
    let mut steps: Vec<Vector2<f64>> = smoothed
        .iter()
        .zip(&lengths)
        .map(|(noise, length)| {
            let step = Vector2::new(heading.cos(), heading.sin()) * *length;
            heading += direction * mean_turn * (1.0 + TURN_JITTER * (noise - mean_noise));
            step
        })
        .collect();
    // Close the walk as a bridge: spread the gap between its ends over the
    // steps in proportion to their lengths.
    let total: f64 = lengths.iter().sum();
    let gap: Vector2<f64> = steps.iter().sum();
    if gap.norm() > MAX_GAP_SHARE * total {
        return None;
    }
    for (step, length) in steps.iter_mut().zip(&lengths) {
        *step -= gap * (length / total);
    }
    let mean_step = steps.iter().map(|step| step.norm()).sum::<f64>() / count as f64;
    if steps
        .iter()
        .any(|step| step.norm() < MIN_STEP_SHARE * mean_step)
    {
        return None;
    }

    // Horizontal: scale to span the tighter axis, place along the other.
    let mut corners = Vec::with_capacity(count);
    let mut corner = Vector2::zeros();
    for step in &steps {
        corners.push(corner);
        corner += step;
    }
    let (low, high) = bounds(corners.iter().copied());
    let room = inner.size().xy();
    let scale = (room.x / (high.x - low.x)).min(room.y / (high.y - low.y));
    let slack = room - (high - low) * scale;
    let origin = inner.min.xy() + slack.component_mul(&placement.xy()) - low * scale;

    // Vertical: climb `slope` per metre of each step, closed by removing
    // the mean slope, flattened if taller than the room.
    let run: Vec<f64> = steps.iter().map(|step| step.norm() * scale).collect();
    let mean_slope =
        run.iter().zip(&slopes).map(|(r, g)| r * g).sum::<f64>() / run.iter().sum::<f64>();
    let mut heights = Vec::with_capacity(count);
    let mut height = 0.0;
    for (r, g) in run.iter().zip(&slopes) {
        heights.push(height);
        height += r * (g - mean_slope);
    }
    let (bottom, top) = heights
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &z| {
            (lo.min(z), hi.max(z))
        });
    let room_z = inner.size().z;
    let flatten = (room_z / (top - bottom)).min(1.0);
    let base_z = inner.min.z + (room_z - (top - bottom) * flatten) * placement.z;
    Some(
        corners
            .iter()
            .zip(&heights)
            .map(|(xy, z)| {
                let p = origin + xy * scale;
                // Clamped: rounding must not put a corner a hair outside.
                Vector3::new(p.x, p.y, base_z + (z - bottom) * flatten)
                    .sup(&inner.min)
                    .inf(&inner.max)
            })
            .collect(),
    )
}

/// Lowest and highest corner of the box holding `points`.
fn bounds(points: impl Iterator<Item = Vector2<f64>>) -> (Vector2<f64>, Vector2<f64>) {
    points.fold(
        (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        ),
        |(low, high), p| (low.inf(&p), high.sup(&p)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::testing::{
        arena_volume, assert_derivatives_match_finite_differences, assert_heading_follows_velocity,
        assert_toml_rejects_key, assert_toml_round_trip, from_toml, mean_speed, sample_1khz,
        seeded_times,
    };

    fn params(seed: u64, heading: Heading) -> RandomParams {
        RandomParams {
            waypoint_count: 10,
            speed_m_s: 1.5,
            seed,
            margin_m: 0.1,
            heading,
            ..RandomParams::default()
        }
    }

    #[test]
    fn random_derivatives_match_finite_differences() {
        let seeds = [0_u64, 1, 2, 3];
        for seed in seeds {
            for heading in [Heading::Constant { yaw_rad: 1.0 }, Heading::Forward] {
                let path = RandomLoop::new(&params(seed, heading), &arena_volume())
                    .expect("valid parameters");
                let times = seeded_times(seed + 10, 0.0, 2.0 * path.period_s(), 500);
                assert_derivatives_match_finite_differences(
                    &path,
                    &times,
                    &format!("random seed {seed}"),
                    1e-5,
                );
            }
        }
    }

    #[test]
    fn random_stays_inside_the_volume_at_1khz_and_has_the_speed() {
        let volume = arena_volume();
        for seed in 0..8 {
            let path = RandomLoop::new(&params(seed, Heading::Forward), &volume)
                .expect("valid parameters");
            let samples = sample_1khz(&path, path.period_s());
            assert!(samples.len() > 1000);
            for state in &samples {
                assert!(
                    volume.contains(&state.position),
                    "seed {seed}: {} left the volume",
                    state.position
                );
            }
            let measured = mean_speed(&path, path.period_s());
            assert!(
                (measured / 1.5 - 1.0).abs() < 0.02,
                "seed {seed}: mean speed {measured} m/s"
            );
        }
    }

    #[test]
    fn same_seed_gives_bit_identical_trajectory_and_another_seed_differs() {
        let volume = arena_volume();
        let a = RandomLoop::new(&params(42, Heading::Forward), &volume).expect("valid parameters");
        let b = RandomLoop::new(&params(42, Heading::Forward), &volume).expect("valid parameters");
        let c = RandomLoop::new(&params(43, Heading::Forward), &volume).expect("valid parameters");
        let times = seeded_times(5, 0.0, 3.0 * a.period_s(), 300);
        assert!(!times.is_empty());
        let bits = |s: FlatState| {
            [s.position, s.velocity, s.acceleration, s.jerk, s.snap]
                .iter()
                .flat_map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
                .chain([s.yaw, s.yaw_rate, s.yaw_acceleration].map(f64::to_bits))
                .collect::<Vec<u64>>()
        };
        for &t in &times {
            assert_eq!(bits(a.sample(t)), bits(b.sample(t)), "t {t}");
        }
        assert_ne!(a.waypoints(), c.waypoints());
        let far_apart = times
            .iter()
            .filter(|&&t| (a.sample(t).position - c.sample(t).position).norm() > 0.1)
            .count();
        assert!(
            far_apart > times.len() / 2,
            "seeds 42 and 43 agree at {} of {} times",
            times.len() - far_apart,
            times.len()
        );
    }

    #[test]
    fn random_forward_heading_follows_the_velocity() {
        for seed in 0..4 {
            let path = RandomLoop::new(&params(seed, Heading::Forward), &arena_volume())
                .expect("valid parameters");
            assert_heading_follows_velocity(
                &path,
                2.0 * path.period_s(),
                &format!("random seed {seed}"),
                1000,
            );
        }
    }

    #[test]
    fn random_parameters_are_checked_and_named() {
        let volume = arena_volume();
        let cases = [
            (
                RandomParams {
                    waypoint_count: 5,
                    ..params(0, Heading::Forward)
                },
                "random.waypoint_count",
            ),
            (
                RandomParams {
                    speed_m_s: 0.0,
                    ..params(0, Heading::Forward)
                },
                "random.speed_m_s",
            ),
            (
                RandomParams {
                    margin_m: 1.2,
                    ..params(0, Heading::Forward)
                },
                "random.margin_m",
            ),
            (
                RandomParams {
                    margin_m: -0.1,
                    ..params(0, Heading::Forward)
                },
                "random.margin_m",
            ),
            (
                RandomParams {
                    max_acceleration_m_s2: 0.0,
                    ..params(0, Heading::Forward)
                },
                "random.max_acceleration_m_s2",
            ),
            (
                RandomParams {
                    max_yaw_rate_rad_s: f64::NAN,
                    ..params(0, Heading::Forward)
                },
                "random.max_yaw_rate_rad_s",
            ),
            (
                RandomParams {
                    max_yaw_acceleration_rad_s2: -1.0,
                    ..params(0, Heading::Forward)
                },
                "random.max_yaw_acceleration_rad_s2",
            ),
        ];
        assert!(!cases.is_empty());
        for (bad, field) in cases {
            match RandomLoop::new(&bad, &volume) {
                Err(TrajectoryError::InvalidParameter { field: named, .. }) => {
                    assert_eq!(named, field)
                }
                other => panic!("{field}: expected an invalid parameter, got {other:?}"),
            }
        }
    }

    /// The peaks of the flown quantities over one lap sampled at 1 kHz:
    /// speed, acceleration, jerk, yaw rate and yaw acceleration.
    fn peaks(path: &RandomLoop) -> [f64; 5] {
        let samples = sample_1khz(path, path.period_s());
        assert!(samples.len() > 1000);
        samples.iter().fold([0.0; 5], |peak, s| {
            [
                peak[0].max(s.velocity.norm()),
                peak[1].max(s.acceleration.norm()),
                peak[2].max(s.jerk.norm()),
                peak[3].max(s.yaw_rate.abs()),
                peak[4].max(s.yaw_acceleration.abs()),
            ]
        })
    }

    #[test]
    fn random_flies_at_constant_speed_within_its_bounds_with_forward_heading() {
        // Checked every 5 mm when drawn; 1 kHz samples (1.5 mm apart) may
        // find a peak a hair higher between two checks.
        let tolerance = 1.01;
        let seeds: Vec<u64> = (0..12).collect();
        assert!(!seeds.is_empty());
        for &seed in &seeds {
            let path = RandomLoop::new(&params(seed, Heading::Forward), &arena_volume())
                .expect("a loop within the default bounds");
            for state in sample_1khz(&path, path.period_s()) {
                let speed = state.velocity.norm();
                assert!((speed - 1.5).abs() < 1e-9, "seed {seed}: speed {speed}");
            }
            let [_, acceleration, _, yaw_rate, yaw_acceleration] = peaks(&path);
            assert!(
                acceleration <= 4.0 * tolerance,
                "seed {seed}: |a| {acceleration}"
            );
            assert!(
                yaw_rate <= 2.5 * tolerance,
                "seed {seed}: yaw rate {yaw_rate}"
            );
            assert!(
                yaw_acceleration <= 6.0 * tolerance,
                "seed {seed}: yaw acceleration {yaw_acceleration}"
            );
        }
    }

    #[test]
    fn default_random_scenario_is_flyable_with_forward_heading() {
        // scenarios/random.toml in the default arena's flight volume.
        let params = RandomParams {
            waypoint_count: 12,
            speed_m_s: 1.2,
            seed: 7,
            heading: Heading::Forward,
            ..RandomParams::default()
        };
        let path = RandomLoop::new(&params, &arena_volume()).expect("the default scenario");
        let [speed, acceleration, jerk, yaw_rate, yaw_acceleration] = peaks(&path);
        eprintln!(
            "random seed 7: lap {:.2} s, {:.2} m; max |v| {speed:.3} m/s, |a| {acceleration:.2} m/s^2, \
             |j| {jerk:.2} m/s^3, |yaw rate| {yaw_rate:.2} rad/s, |yaw acceleration| {yaw_acceleration:.2} rad/s^2",
            path.period_s(),
            1.2 * path.period_s(),
        );
        assert!((speed - 1.2).abs() < 1e-9, "{speed}");
        assert!(acceleration <= 4.04 && yaw_rate <= 2.525 && yaw_acceleration <= 6.06);
        // The loop roams the volume: it spans most of the tighter horizontal
        // axis (y, 2.6 m once the margin is off).
        let samples = sample_1khz(&path, path.period_s());
        let (low, high) = samples
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(low, high), s| {
                (low.min(s.position.y), high.max(s.position.y))
            });
        assert!(high - low > 1.5, "spans {} m in y", high - low);
    }

    #[test]
    fn impossible_bounds_are_refused_naming_the_fields() {
        // 3 m/s leaves no loop a 2.6 m wide room can hold under 4 m/s^2.
        let params = RandomParams {
            speed_m_s: 3.0,
            ..params(0, Heading::Forward)
        };
        match RandomLoop::new(&params, &arena_volume()) {
            Err(error @ TrajectoryError::RandomLoopTooDemanding { .. }) => {
                let message = error.to_string();
                for field in [
                    "random.max_acceleration_m_s2",
                    "random.max_yaw_rate_rad_s",
                    "random.max_yaw_acceleration_rad_s2",
                    "random.speed_m_s",
                    "random.waypoint_count",
                ] {
                    assert!(message.contains(field), "{field} not in: {message}");
                }
            }
            other => panic!("expected the bounds to be refused, got {other:?}"),
        }
    }

    #[test]
    fn random_params_read_from_scenario_toml() {
        let text = "waypoint_count = 12\nspeed_m_s = 1.2\nseed = 7\nheading = \"forward\"\n";
        let read: RandomParams = from_toml(text).expect("the scenario's keys");
        assert_eq!(
            read,
            RandomParams {
                waypoint_count: 12,
                speed_m_s: 1.2,
                seed: 7,
                heading: Heading::Forward,
                ..RandomParams::default()
            }
        );
        let constant: RandomParams =
            from_toml("heading = { constant = { yaw_rad = 0.5 } }\nmax_yaw_rate_rad_s = 1.5\n")
                .expect("a constant heading");
        assert_eq!(constant.heading, Heading::Constant { yaw_rad: 0.5 });
        assert_eq!(constant.max_yaw_rate_rad_s, 1.5);
        assert_toml_round_trip(&read);
        assert_toml_round_trip(&constant);
        assert_toml_rejects_key::<RandomParams>("waypoints = 12\n", "waypoints");
        assert_toml_rejects_key::<RandomParams>("heading = { constant = { yaw = 0.5 } }\n", "yaw");
        assert_toml_rejects_key::<RandomParams>("heading = \"backward\"\n", "backward");
    }
}
