//! A closed B-spline flown at constant speed: its arc-length
//! parametrisation, with exact derivatives up to snap.
//!
//! The curve `c(u)` is a closed uniform quintic B-spline with unit knot
//! spacing; its arc length is `s(u) = integral_0^u |c'(w)| dw`. Flown at
//! speed `v`, the position is `p(t) = c(u(v t))`, `u(s)` the inverse of
//! `s(u)`. Evaluating it takes two steps.
//!
//! 1. `u(s)` by Newton's method on `s(u) = s`: a table holds `s` at 32
//!    nodes per span; between the bracketing nodes a cubic Hermite guess
//!    (slopes `1 / |c'|`) starts the iteration, and each step integrates
//!    `|c'|` from the lower node by 5-point Gauss-Legendre quadrature
//!    (exact to rounding over a thirty-second of a span, where `|c'|` is a
//!    smooth, non-vanishing function). One or two steps reach machine
//!    precision; at a node the value is the table's, so `u(s)` is
//!    continuous.
//! 2. The derivatives of `u` with respect to `s` from the differential
//!    equation `du/ds = |c'(u)|^-1`, by Taylor arithmetic ([`super::jet`]):
//!    the jet of `|c'(u0 + h)|^-1` in `h` follows from the spline's
//!    derivatives at `u0`; composed with the jet of `u` known to order `k -
//!    1`, it gives that of `du/ds` to order `k - 1`, hence the `k`-th
//!    coefficient of `u`. Composing `c` with the jet of `u` gives the jet
//!    of `p` (Faa di Bruno's formula done by the arithmetic), and `d^k p /
//!    dt^k = v^k d^k p / ds^k`.
//!
//! Since `|c'|` is C3 (the spline is C4), `u(s)` is C4 and so is `p(t)`:
//! snap is continuous. The speed is `v` exactly (to rounding), and the path
//! is the spline's, inside the convex hull of its control points. Sampling
//! costs about half a microsecond and does not allocate.

use nalgebra::{Vector1, Vector3};

use super::Derivatives;
use super::bspline::UniformBSpline;
use super::jet::{Jet, compose, dot, from_derivatives, powf, to_derivatives};

/// Nodes of the arc-length table per span of the spline.
const NODES_PER_SPAN: usize = 32;

/// Most Newton steps for `u(s)`; from the Hermite guess one or two reach
/// machine precision.
const NEWTON_STEPS: usize = 8;

/// A Newton step (in knots) after which `u(s)` has converged: the error
/// left is about `|c''| / (2 |c'|)` times its square, below `1e-13` knots
/// for any loop whose parametric speed changes by less than a factor 20
/// per knot.
const NEWTON_TOLERANCE: f64 = 1e-7;

/// Checks of `|c'|` per table interval for a stop of the curve.
const REGULARITY_CHECKS: usize = 4;

/// Smallest `|c'|`, as a share of its mean, that still counts as moving:
/// below it the inverse `u(s)` is too steep to evaluate reliably.
const MIN_RATE_SHARE: f64 = 1e-6;

/// A closed uniform quintic B-spline traversed at constant speed, its
/// derivatives analytic (see the module documentation). Time `t_s` wraps
/// with the period, length over speed.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ArcLengthLoop {
    /// The spline with unit knot spacing: parameter `u` in knots.
    curve: UniformBSpline<3>,
    /// Arc length from `u = 0` to node `j` at `u = j / NODES_PER_SPAN`, m;
    /// the last entry is the length of a lap.
    node_length_m: Vec<f64>,
    /// `|c'(u)|` at each node, m per knot.
    node_rate_m: Vec<f64>,
    /// Speed along the curve, m/s.
    speed_m_s: f64,
}

impl ArcLengthLoop {
    /// The closed spline over `control_points` (at least 6), flown at
    /// `speed_m_s` (positive). `None` if the curve stops somewhere
    /// (`|c'|` vanishes, as where six control points coincide): a stop
    /// has no constant-speed traversal.
    pub(crate) fn new(control_points: Vec<Vector3<f64>>, speed_m_s: f64) -> Option<Self> {
        let curve = UniformBSpline::closed(control_points, 1.0);
        let nodes = curve.span_count() * NODES_PER_SPAN;
        let step = 1.0 / NODES_PER_SPAN as f64;
        let mut node_length_m = Vec::with_capacity(nodes + 1);
        let mut length = 0.0;
        node_length_m.push(length);
        for j in 0..nodes {
            length += curve.arc_length_between(j as f64 * step, (j + 1) as f64 * step, 1);
            node_length_m.push(length);
        }
        let rate = |u: f64| curve.derivative(1, u).norm();
        let node_rate_m: Vec<f64> = (0..=nodes).map(|j| rate(j as f64 * step)).collect();
        let checks = nodes * REGULARITY_CHECKS;
        let slowest = (0..checks)
            .map(|k| rate(k as f64 * curve.duration_s() / checks as f64))
            .fold(f64::INFINITY, f64::min);
        let mean_rate = length / curve.duration_s();
        (slowest > MIN_RATE_SHARE * mean_rate).then_some(Self {
            curve,
            node_length_m,
            node_rate_m,
            speed_m_s,
        })
    }

    /// Length of one lap, m.
    pub(crate) fn length_m(&self) -> f64 {
        self.node_length_m[self.node_length_m.len() - 1]
    }

    /// Time of one lap, s.
    pub(crate) fn period_s(&self) -> f64 {
        self.length_m() / self.speed_m_s
    }

    /// The control points, whose convex hull holds the curve, m.
    pub(crate) fn control_points(&self) -> &[Vector3<f64>] {
        self.curve.control_points()
    }

    /// The spline parameter `u` (knots) at arc length `s_m` in `[0,
    /// length]`.
    fn parameter_at(&self, s_m: f64) -> f64 {
        let last = self.node_length_m.len() - 2;
        let j = self
            .node_length_m
            .partition_point(|&length| length <= s_m)
            .saturating_sub(1)
            .min(last);
        let step = 1.0 / NODES_PER_SPAN as f64;
        let start_u = j as f64 * step;
        let (start_s, end_s) = (self.node_length_m[j], self.node_length_m[j + 1]);
        let width = end_s - start_s;
        // Cubic Hermite guess across the interval, x in [0, 1], slopes in
        // knots per interval width.
        let x = (s_m - start_s) / width;
        let slope_start = width / (self.node_rate_m[j] * step);
        let slope_end = width / (self.node_rate_m[j + 1] * step);
        let hermite =
            x * (1.0 - x) * ((1.0 - x) * slope_start - x * slope_end) + x * x * (3.0 - 2.0 * x);
        let mut u = start_u + step * hermite;
        for _ in 0..NEWTON_STEPS {
            let residual_m = start_s + self.curve.arc_length_between(start_u, u, 1) - s_m;
            let correction = residual_m / self.curve.derivative(1, u).norm();
            u -= correction;
            if correction.abs() < NEWTON_TOLERANCE {
                break;
            }
        }
        u
    }

    /// Position and its first four time derivatives at `t_s` (wrapped to
    /// one lap), world frame, SI units.
    pub(crate) fn evaluate(&self, t_s: f64) -> Derivatives<3> {
        let period = self.period_s();
        let lap_t_s = t_s - period * (t_s / period).floor();
        let s_m = (self.speed_m_s * lap_t_s).clamp(0.0, self.length_m());
        let u0 = self.parameter_at(s_m);
        let c = from_derivatives(&self.curve.evaluate(u0));
        // The jet in h of |c'(u0 + h)|^-1 = du/ds: c'(u0 + h) has
        // coefficients (k + 1) c_(k+1). Its last coefficient would need the
        // fifth derivative of c (left zero), but coefficient k of u below
        // reads coefficients up to k - 1 <= 3 only.
        let tangent: Jet<3> = std::array::from_fn(|k| {
            c.get(k + 1)
                .map_or(Vector3::zeros(), |ck| ck * (k + 1) as f64)
        });
        let rate_in_u = powf(&dot(&tangent, &tangent), -0.5);
        // The jet of u(s0 + e) from du/ds = rate(u), a coefficient at a time.
        let mut u: Jet<1> = [Vector1::zeros(); 5];
        u[0].x = u0;
        for k in 1..5 {
            u[k].x = compose(&rate_in_u, &u)[k - 1].x / k as f64;
        }
        let along_s = to_derivatives(&compose(&c, &u));
        let mut speed_power = 1.0;
        along_s.map(|derivative| {
            let scaled = derivative * speed_power;
            speed_power *= self.speed_m_s;
            scaled
        })
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::TAU;
    use std::time::Instant;

    use super::*;
    use crate::trajectory::testing::seeded_times;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// `count` control points evenly around an ellipse with semi-axes 2 and
    /// 1 m at height 1 m (a loop whose parametric speed varies twofold).
    fn ellipse(count: usize) -> Vec<Vector3<f64>> {
        (0..count)
            .map(|k| {
                let angle = TAU * k as f64 / count as f64;
                Vector3::new(2.0 * angle.cos(), angle.sin(), 1.0)
            })
            .collect()
    }

    /// `count` control points drawn in the unit cube from seed `seed`.
    fn random_points(seed: u64, count: usize) -> Vec<Vector3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| Vector3::from_fn(|_, _| rng.random_range(0.0..1.0)))
            .collect()
    }

    #[test]
    fn speed_is_constant_and_the_path_is_the_splines() {
        let loops = [ellipse(8), random_points(1, 9), random_points(2, 14)];
        assert!(!loops.is_empty());
        for (index, points) in loops.into_iter().enumerate() {
            let spline = UniformBSpline::closed(points.clone(), 1.0);
            let path = ArcLengthLoop::new(points, 1.7).expect("a moving curve");
            let reference: f64 = (0..spline.span_count())
                .map(|span| spline.arc_length_between(span as f64, span as f64 + 1.0, 64))
                .sum();
            assert!(
                (path.length_m() - reference).abs() < 1e-10 * reference,
                "loop {index}: {} vs {reference}",
                path.length_m()
            );
            let times = seeded_times(index as u64, -3.0, 3.0 * path.period_s(), 500);
            for &t in &times {
                let d = path.evaluate(t);
                assert!(
                    (d[1].norm() - 1.7).abs() < 1e-9,
                    "loop {index}, t {t}: speed {}",
                    d[1].norm()
                );
                // Tangential acceleration vanishes at constant speed.
                assert!(d[1].dot(&d[2]).abs() < 1e-8 * (1.0 + d[2].norm()));
                // The point lies on the spline at the parameter Newton found.
                let lap_t = t - path.period_s() * (t / path.period_s()).floor();
                let u = path.parameter_at(1.7 * lap_t);
                assert!((spline.evaluate(u)[0] - d[0]).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn arc_length_of_the_parameter_found_is_the_arc_length_asked() {
        let path = ArcLengthLoop::new(random_points(3, 10), 1.0).expect("a moving curve");
        let lengths: Vec<f64> = (0..=200)
            .map(|k| path.length_m() * k as f64 / 200.0)
            .collect();
        assert!(!lengths.is_empty());
        for s in lengths {
            let u = path.parameter_at(s);
            // Integrate from 0 independently, 64 pieces per knot.
            let whole = u.floor() as usize;
            let spline = &path.curve;
            let mut length: f64 = (0..whole)
                .map(|span| spline.arc_length_between(span as f64, span as f64 + 1.0, 64))
                .sum();
            length += spline.arc_length_between(whole as f64, u, 64);
            assert!(
                (length - s).abs() < 1e-10,
                "s {s}: {length} ({:e})",
                length - s
            );
        }
    }

    #[test]
    fn a_curve_that_stops_has_no_constant_speed_traversal() {
        // Six equal control points make a span stand still.
        let mut points = ellipse(8);
        points.extend(std::iter::repeat_n(points[7], 5));
        assert!(ArcLengthLoop::new(points, 1.0).is_none());
    }

    #[test]
    fn sampling_takes_about_half_a_microsecond() {
        let path = ArcLengthLoop::new(random_points(4, 12), 1.2).expect("a moving curve");
        let times = seeded_times(4, 0.0, path.period_s(), 20_000);
        // The best of three runs, so that a busy machine does not fail it.
        let per_sample_us = (0..3)
            .map(|_| {
                let started = Instant::now();
                let checksum: f64 = times.iter().map(|&t| path.evaluate(t)[4].x).sum();
                assert!(checksum.is_finite());
                started.elapsed().as_secs_f64() * 1e6 / times.len() as f64
            })
            .fold(f64::INFINITY, f64::min);
        eprintln!("arc-length loop: {per_sample_us:.2} us per sample");
        // Generous: a release build takes about half a microsecond, a
        // debug build a few.
        assert!(per_sample_us < 50.0, "{per_sample_us} us per sample");
    }
}
