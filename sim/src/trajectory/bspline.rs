//! Uniform quintic B-splines, the one spline implementation behind the
//! square, the random loop and the replay: evaluation of the value and four
//! time derivatives, closed (periodic) and open variants, arc length, and
//! the penalised least-squares fit that smooths recorded flights.
//!
//! A uniform B-spline of degree 5 is C4 across its knots, so snap is
//! continuous; it lies in the convex hull of its control points (each span
//! is a convex combination of six of them), and translating the control
//! points translates the curve (affine invariance). References: de Boor, "A
//! Practical Guide to Splines" (2001); the matrix form of the uniform basis
//! is Qin, "General matrix representations for B-splines", The Visual
//! Computer 16 (2000).

use nalgebra::SVector;

use super::Derivatives;
use super::banded::{NotPositiveDefinite, SymmetricBanded};
use super::quadrature::{GAUSS_LEGENDRE_5, integrate};

/// Polynomial degree of every spline here.
const DEGREE: usize = 5;

/// Control points that shape one span.
const SPAN_POINTS: usize = DEGREE + 1;

/// Huber's tuning constant, in residual standard deviations: 95 %
/// efficiency when the residuals are in fact normal (Huber 1981).
const HUBER_TUNING: f64 = 1.345;

/// `sigma = MAD_TO_SIGMA * median |residual|` for normal residuals.
const MAD_TO_SIGMA: f64 = 1.4826;

/// Largest control-point move at which the robust fit has converged (units
/// of the values: 10 micrometres for positions in metres).
const ROBUST_TOLERANCE: f64 = 1e-5;

/// Most reweighting steps of the robust fit.
const ROBUST_MAX_STEPS: usize = 30;

/// `BASIS[p][k] / 120` is the coefficient of `tau^p` in the weight of the
/// span's `k`-th control point, `tau` in [0, 1] across the span (Qin 2000).
const BASIS: [[f64; SPAN_POINTS]; SPAN_POINTS] = [
    [1.0, 26.0, 66.0, 26.0, 1.0, 0.0],
    [-5.0, -50.0, 0.0, 50.0, 5.0, 0.0],
    [10.0, 20.0, -60.0, 20.0, 10.0, 0.0],
    [-10.0, 20.0, 0.0, -20.0, 10.0, 0.0],
    [5.0, -20.0, 30.0, -20.0, 5.0, 0.0],
    [-1.0, 5.0, -10.0, 10.0, -5.0, 1.0],
];

/// `DERIVATIVE_BASIS[order][p][k]`: the coefficient of `tau^(p - order)` in
/// the `order`-th `tau`-derivative of the weight of the span's `k`-th
/// control point, `p! / (p - order)! * BASIS[p][k] / 120` (zero for `p <
/// order`).
const DERIVATIVE_BASIS: [[[f64; SPAN_POINTS]; SPAN_POINTS]; SPAN_POINTS] = derivative_basis();

/// Builds [`DERIVATIVE_BASIS`] at compile time.
const fn derivative_basis() -> [[[f64; SPAN_POINTS]; SPAN_POINTS]; SPAN_POINTS] {
    let mut table = [[[0.0; SPAN_POINTS]; SPAN_POINTS]; SPAN_POINTS];
    let mut order = 0;
    while order < SPAN_POINTS {
        let mut p = order;
        while p < SPAN_POINTS {
            // d^order/dtau^order tau^p = p! / (p - order)! tau^(p - order).
            let mut falling = 1.0;
            let mut f = p - order + 1;
            while f <= p {
                falling *= f as f64;
                f += 1;
            }
            let mut k = 0;
            while k < SPAN_POINTS {
                table[order][p][k] = falling * BASIS[p][k] / 120.0;
                k += 1;
            }
            p += 1;
        }
        order += 1;
    }
    table
}

/// Weights of a span's six control points at `tau` in [0, 1] for the
/// `order`-th derivative (0 to 5) with respect to `tau`, by Horner's rule.
fn basis_row(order: usize, tau: f64) -> [f64; SPAN_POINTS] {
    let table = &DERIVATIVE_BASIS[order];
    let mut row = [0.0; SPAN_POINTS];
    for coefficients in table[order..].iter().rev() {
        for (weight, &coefficient) in row.iter_mut().zip(coefficients) {
            *weight = *weight * tau + coefficient;
        }
    }
    row
}

/// Weights of a span's six control points at `tau` in [0, 1], for the value
/// (row 0) and the first four derivatives with respect to `tau` (rows 1-4).
fn basis_weights(tau: f64) -> [[f64; SPAN_POINTS]; 5] {
    std::array::from_fn(|order| basis_row(order, tau))
}

/// `G[a][b] = integral over one span of B_a^(order)(t) B_b^(order)(t) dt`,
/// the Gram matrix of the `order`-th time derivative of the span's basis
/// functions for knot spacing `knot_spacing_s`, in s^(1 - 2 order); exact
/// for `order >= 1` (the integrand has degree at most 8).
fn derivative_gram(order: usize, knot_spacing_s: f64) -> [[f64; SPAN_POINTS]; SPAN_POINTS] {
    let scale = knot_spacing_s.powi(1 - 2 * order as i32);
    let mut gram = [[0.0; SPAN_POINTS]; SPAN_POINTS];
    for &(node, weight) in &GAUSS_LEGENDRE_5 {
        let basis = basis_weights(node)[order];
        for a in 0..SPAN_POINTS {
            for b in 0..SPAN_POINTS {
                gram[a][b] += weight * scale * basis[a] * basis[b];
            }
        }
    }
    gram
}

/// A uniform quintic B-spline in `D` dimensions over time, starting at
/// `t = 0`. Open: `n` control points give `n - 5` spans. Closed: `n` control
/// points give `n` spans and the curve repeats with period `n * h`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct UniformBSpline<const D: usize> {
    control_points: Vec<SVector<f64, D>>,
    knot_spacing_s: f64,
    closed: bool,
}

impl<const D: usize> UniformBSpline<D> {
    /// A closed (periodic) spline; needs at least one control point and a
    /// positive knot spacing, which callers guarantee.
    pub(crate) fn closed(control_points: Vec<SVector<f64, D>>, knot_spacing_s: f64) -> Self {
        Self {
            control_points,
            knot_spacing_s,
            closed: true,
        }
    }

    /// Number of spans.
    pub(crate) fn span_count(&self) -> usize {
        if self.closed {
            self.control_points.len()
        } else {
            self.control_points.len() - DEGREE
        }
    }

    /// Length of the domain (open) or the period (closed), s.
    pub(crate) fn duration_s(&self) -> f64 {
        self.span_count() as f64 * self.knot_spacing_s
    }

    /// The same curve traversed in `duration_s` instead (knots rescaled).
    pub(crate) fn with_duration(mut self, duration_s: f64) -> Self {
        self.knot_spacing_s = duration_s / self.span_count() as f64;
        self
    }

    /// Moves the curve by `offset` (exact, by affine invariance).
    pub(crate) fn translate(&mut self, offset: &SVector<f64, D>) {
        for point in &mut self.control_points {
            *point += offset;
        }
    }

    /// The control points, whose convex hull holds the curve.
    pub(crate) fn control_points(&self) -> &[SVector<f64, D>] {
        &self.control_points
    }

    /// Span index and local parameter in [0, 1] of time `t_s`; an open
    /// spline clamps `t_s` to its domain, a closed one wraps it.
    fn locate(&self, t_s: f64) -> (usize, f64) {
        let spans = self.span_count();
        let u = t_s / self.knot_spacing_s;
        if self.closed {
            let whole = u.floor();
            let span = (whole as i64).rem_euclid(spans as i64) as usize;
            (span, u - whole)
        } else {
            let u = u.clamp(0.0, spans as f64);
            let span = (u.floor() as usize).min(spans - 1);
            (span, u - span as f64)
        }
    }

    /// Control point `k` of span `span`.
    fn span_point(&self, span: usize, k: usize) -> &SVector<f64, D> {
        let (index, count) = (span + k, self.control_points.len());
        // A closed spline wraps; one subtraction does unless it has fewer
        // than six control points (and spares a division on the hot path).
        &self.control_points[if index < count {
            index
        } else if index < 2 * count {
            index - count
        } else {
            index % count
        }]
    }

    /// Value and the first four time derivatives at `t_s` (units of the
    /// control points per s^order). No allocation.
    pub(crate) fn evaluate(&self, t_s: f64) -> Derivatives<D> {
        let (span, tau) = self.locate(t_s);
        let weights = basis_weights(tau);
        let mut out = [SVector::<f64, D>::zeros(); 5];
        let mut time_scale = 1.0;
        for (order, (value, row)) in out.iter_mut().zip(weights.iter()).enumerate() {
            if order > 0 {
                time_scale /= self.knot_spacing_s;
            }
            for (k, &weight) in row.iter().enumerate() {
                *value += self.span_point(span, k) * (weight * time_scale);
            }
        }
        out
    }

    /// The `order`-th time derivative alone (0 to 4) at `t_s`, cheaper than
    /// [`UniformBSpline::evaluate`]. No allocation.
    pub(crate) fn derivative(&self, order: usize, t_s: f64) -> SVector<f64, D> {
        let (span, tau) = self.locate(t_s);
        let time_scale = self.knot_spacing_s.powi(-(order as i32));
        basis_row(order, tau)
            .iter()
            .enumerate()
            .fold(SVector::zeros(), |sum, (k, &weight)| {
                sum + self.span_point(span, k) * (weight * time_scale)
            })
    }

    /// Length of the curve from `start_s` to `end_s` (inside one span for
    /// full accuracy), by Gauss-Legendre quadrature of the speed in
    /// `pieces` equal pieces.
    pub(crate) fn arc_length_between(&self, start_s: f64, end_s: f64, pieces: usize) -> f64 {
        integrate(|t| self.derivative(1, t).norm(), start_s, end_s, pieces)
    }

    /// Length of the curve over its domain (open) or one period (closed),
    /// by Gauss-Legendre quadrature of the speed, four pieces per span.
    pub(crate) fn arc_length(&self) -> f64 {
        let h = self.knot_spacing_s;
        (0..self.span_count())
            .map(|span| {
                let start = span as f64 * h;
                self.arc_length_between(start, start + h, 4)
            })
            .sum()
    }

    /// Penalised least-squares fit of an open spline over `[0, duration_s]`
    /// to samples `(times_s[i], values[i])` with weights `weights_s[i]`,
    /// minimising `sum_i weights_s[i] |s(t_i) - v_i|^2 + sum_(order,
    /// weight) weight * integral |d^order s / dt^order|^2 dt` over
    /// `penalties`. A sample's weight is the time it stands for, s (for
    /// evenly spaced samples the spacing, so the data term approximates an
    /// integral over time and the penalty weights do not depend on the
    /// sample rate; a penalty weight is in s^(2 order)). The knot spacing is
    /// the requested one rounded so a whole number of spans covers the
    /// domain. The normal equations are banded (width 6) and solved by
    /// banded Cholesky in `O(spans)`. Callers guarantee `duration_s > 0`,
    /// positive spacing, equal lengths, non-negative weights and penalty
    /// orders of 1 to 4.
    pub(crate) fn fit(
        times_s: &[f64],
        values: &[SVector<f64, D>],
        weights_s: &[f64],
        duration_s: f64,
        knot_spacing_s: f64,
        penalties: &[(usize, f64)],
    ) -> Result<Self, NotPositiveDefinite> {
        let spans = ((duration_s / knot_spacing_s).round() as usize).max(1);
        let mut spline = Self {
            control_points: vec![SVector::zeros(); spans + DEGREE],
            knot_spacing_s: duration_s / spans as f64,
            closed: false,
        };
        let mut normal = SymmetricBanded::<SPAN_POINTS>::zeros(spans + DEGREE);
        let mut rhs = vec![SVector::<f64, D>::zeros(); spans + DEGREE];
        for ((&t, value), &sample_weight) in times_s.iter().zip(values).zip(weights_s) {
            let (span, tau) = spline.locate(t);
            let weights = basis_weights(tau)[0];
            for a in 0..SPAN_POINTS {
                rhs[span + a] += value * (sample_weight * weights[a]);
                for b in 0..=a {
                    normal.add(span + a, span + b, sample_weight * weights[a] * weights[b]);
                }
            }
        }
        for &(order, weight) in penalties {
            let gram = derivative_gram(order, spline.knot_spacing_s);
            for span in 0..spans {
                for (a, row) in gram.iter().enumerate() {
                    for (b, &entry) in row.iter().enumerate().take(a + 1) {
                        normal.add(span + a, span + b, weight * entry);
                    }
                }
            }
        }
        normal.cholesky()?.solve_in_place(&mut rhs);
        spline.control_points = rhs;
        Ok(spline)
    }

    /// Robust version of [`UniformBSpline::fit`]: a Huber M-estimate
    /// (Huber, "Robust Statistics", 1981), minimising `sum_i weights_s[i]
    /// rho(|s(t_i) - v_i|)` plus the same penalties, where `rho(r) = r^2 / 2`
    /// up to the threshold `c = 1.345 sigma` and `c r - c^2 / 2` beyond, so
    /// a sample far off the curve pulls on it with a bounded force instead
    /// of one growing with its distance. `sigma` is the residual scale of
    /// the least-squares fit, `1.4826 * median |residual|` (the normal
    /// distribution's standard deviation for that median), but at least
    /// `min_scale`. Solved by iteratively reweighted least squares, each
    /// step a majorise-minimise step of the convex objective, so it
    /// descends to the unique minimum; it stops once no control point
    /// moves by more than [`ROBUST_TOLERANCE`] (units of the values) or
    /// after [`ROBUST_MAX_STEPS`] steps. Returns the spline and the
    /// weights of its last step (`weights_s[i]` scaled by `min(1, c /
    /// |residual|)`). Same conditions as [`UniformBSpline::fit`].
    pub(crate) fn fit_huber(
        times_s: &[f64],
        values: &[SVector<f64, D>],
        weights_s: &[f64],
        duration_s: f64,
        knot_spacing_s: f64,
        penalties: &[(usize, f64)],
        min_scale: f64,
    ) -> Result<(Self, Vec<f64>), NotPositiveDefinite> {
        let fit = |weights: &[f64]| {
            Self::fit(
                times_s,
                values,
                weights,
                duration_s,
                knot_spacing_s,
                penalties,
            )
        };
        let residuals = |spline: &Self| -> Vec<f64> {
            times_s
                .iter()
                .zip(values)
                .map(|(&t, value)| (spline.evaluate(t)[0] - value).norm())
                .collect()
        };
        let mut spline = fit(weights_s)?;
        let mut residual = residuals(&spline);
        let mut weights = weights_s.to_vec();
        for _ in 0..ROBUST_MAX_STEPS {
            let threshold = HUBER_TUNING * (MAD_TO_SIGMA * median(&residual)).max(min_scale);
            for ((weight, &given), &r) in weights.iter_mut().zip(weights_s).zip(&residual) {
                *weight = if r > threshold {
                    given * threshold / r
                } else {
                    given
                };
            }
            let next = fit(&weights)?;
            let moved = next
                .control_points
                .iter()
                .zip(&spline.control_points)
                .map(|(a, b)| (a - b).amax())
                .fold(0.0, f64::max);
            spline = next;
            if moved <= ROBUST_TOLERANCE {
                break;
            }
            residual = residuals(&spline);
        }
        Ok((spline, weights))
    }
}

/// Median of a non-empty list (the mean of the middle two for an even
/// count); 0 for an empty one.
fn median(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    match sorted.len() {
        0 => 0.0,
        n if n % 2 == 1 => sorted[n / 2],
        n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector1, Vector3};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_points(seed: u64, count: usize) -> Vec<Vector3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                )
            })
            .collect()
    }

    fn open(control_points: Vec<Vector3<f64>>, knot_spacing_s: f64) -> UniformBSpline<3> {
        UniformBSpline {
            control_points,
            knot_spacing_s,
            closed: false,
        }
    }

    #[test]
    fn basis_is_a_partition_of_unity_with_derivatives_summing_to_zero() {
        let taus: Vec<f64> = (0..=20).map(|i| i as f64 / 20.0).collect();
        assert!(!taus.is_empty());
        for tau in taus {
            let weights = basis_weights(tau);
            let sum: f64 = weights[0].iter().sum();
            assert!((sum - 1.0).abs() < 1e-14, "tau {tau}: sum {sum}");
            assert!(
                weights[0].iter().all(|&w| w >= -1e-15),
                "tau {tau}: negative weight"
            );
            for (order, row) in weights.iter().enumerate().skip(1) {
                let sum: f64 = row.iter().sum();
                assert!(sum.abs() < 1e-12, "tau {tau}, order {order}: sum {sum}");
            }
        }
    }

    #[test]
    fn spans_join_with_continuous_value_and_four_derivatives() {
        // C4 of a uniform spline: the end of a span (tau = 1) weighs control
        // points 1..6 exactly as the start of the next (tau = 0) weighs 0..5.
        let end = basis_weights(1.0);
        let start = basis_weights(0.0);
        for order in 0..5 {
            assert!(end[order][0].abs() < 1e-12);
            assert!(start[order][5].abs() < 1e-12);
            for k in 0..5 {
                assert!(
                    (end[order][k + 1] - start[order][k]).abs() < 1e-12,
                    "order {order}, point {k}"
                );
            }
        }
    }

    #[test]
    fn equally_spaced_collinear_points_give_constant_velocity() {
        let step = Vector3::new(0.3, -0.1, 0.2);
        let points: Vec<Vector3<f64>> = (0..10).map(|k| step * k as f64).collect();
        let spline = open(points, 0.5);
        let times: Vec<f64> = (0..=40)
            .map(|i| i as f64 * spline.duration_s() / 40.0)
            .collect();
        assert!(!times.is_empty());
        for t in times {
            let d = spline.evaluate(t);
            // Span k starts at control point k + 2 (weights 1, 26, 66, 26, 1).
            assert!((d[0] - step * (2.0 + t / 0.5)).norm() < 1e-12, "t {t}");
            assert!((d[1] - step / 0.5).norm() < 1e-12, "t {t}");
            for (order, derivative) in d.iter().enumerate().skip(2) {
                assert!(derivative.norm() < 1e-9, "t {t}, order {order}");
            }
        }
    }

    #[test]
    fn closed_spline_repeats_with_its_period() {
        let spline = UniformBSpline::closed(random_points(3, 8), 0.25);
        assert_eq!(spline.duration_s(), 2.0);
        let times: Vec<f64> = (0..50).map(|i| i as f64 * 0.037 - 0.5).collect();
        assert!(!times.is_empty());
        for t in times {
            let a = spline.evaluate(t);
            let b = spline.evaluate(t + 3.0 * spline.duration_s());
            for order in 0..5 {
                assert!(
                    (a[order] - b[order]).norm() < 1e-8 * (1.0 + a[order].norm()),
                    "t {t}, order {order}"
                );
            }
        }
    }

    #[test]
    fn derivative_gram_matches_quadrature_of_the_squared_derivative() {
        let spline = open(random_points(5, 12), 0.2);
        for order in 1..=4 {
            let gram = derivative_gram(order, spline.knot_spacing_s);
            let mut exact = 0.0;
            for span in 0..spline.span_count() {
                for (a, row) in gram.iter().enumerate() {
                    for (b, &entry) in row.iter().enumerate() {
                        exact += entry * spline.span_point(span, a).dot(spline.span_point(span, b));
                    }
                }
            }
            let numeric = integrate(
                |t| spline.evaluate(t)[order].norm_squared(),
                0.0,
                spline.duration_s(),
                7 * 16,
            );
            assert!(
                (exact - numeric).abs() < 1e-9 * numeric,
                "order {order}: {exact} vs {numeric}"
            );
        }
    }

    #[test]
    fn unpenalised_fit_recovers_the_spline_that_made_the_samples() {
        let truth = open(random_points(11, 30), 0.15);
        let duration = truth.duration_s();
        let times: Vec<f64> = (0..2000).map(|i| i as f64 * duration / 1999.0).collect();
        let values: Vec<Vector3<f64>> = times.iter().map(|&t| truth.evaluate(t)[0]).collect();
        let fitted = UniformBSpline::fit(
            &times,
            &values,
            &vec![duration / 2000.0; 2000],
            duration,
            0.15,
            &[],
        )
        .expect("dense samples pin every span");
        assert_eq!(fitted.control_points.len(), truth.control_points.len());
        for (a, b) in fitted.control_points.iter().zip(&truth.control_points) {
            assert!((a - b).norm() < 1e-8, "{a} vs {b}");
        }
    }

    #[test]
    fn penalised_fit_bridges_a_gap_without_data() {
        // Samples of a straight line with no data in [2, 4] s: the penalty
        // alone decides the gap and keeps the line.
        let times: Vec<f64> = (0..=600)
            .map(|i| i as f64 * 0.01)
            .filter(|&t| !(2.0..=4.0).contains(&t))
            .collect();
        let values: Vec<Vector1<f64>> =
            times.iter().map(|&t| Vector1::new(0.5 * t - 1.0)).collect();
        let penalties = [(2, 1e-6), (3, 1e-9)];
        let fitted = UniformBSpline::fit(
            &times,
            &values,
            &vec![0.01; times.len()],
            6.0,
            0.15,
            &penalties,
        )
        .expect("the penalty covers the gap");
        for t in [2.5, 3.0, 3.5] {
            let value = fitted.evaluate(t)[0][0];
            assert!((value - (0.5 * t - 1.0)).abs() < 1e-6, "t {t}: {value}");
        }
    }

    #[test]
    fn huber_fit_of_clean_samples_is_the_least_squares_fit() {
        // Residuals all below the threshold: the weights never change.
        let times: Vec<f64> = (0..=300).map(|i| i as f64 * 0.01).collect();
        let values: Vec<Vector1<f64>> = times.iter().map(|&t| Vector1::new(t.sin())).collect();
        let weights = vec![0.01; times.len()];
        let penalties = [(2, 1e-6), (3, 1e-9)];
        let plain = UniformBSpline::fit(&times, &values, &weights, 3.0, 0.15, &penalties)
            .expect("dense samples");
        let (robust, robust_weights) =
            UniformBSpline::fit_huber(&times, &values, &weights, 3.0, 0.15, &penalties, 1e-3)
                .expect("dense samples");
        assert_eq!(robust, plain);
        assert_eq!(robust_weights, weights);
    }

    #[test]
    fn huber_fit_shrugs_off_outliers_that_drag_least_squares() {
        // A gentle flight (about 1 m/s, 1 m/s^2) sampled at 100 Hz, every
        // seventh sample 3 cm off along a random direction (as a
        // mis-stamped pose would be).
        let truth = open(
            (0..40)
                .map(|k| {
                    let t = 0.3 * k as f64;
                    Vector3::new(t.cos(), (0.7 * t).sin(), 0.2 * (0.4 * t).cos())
                })
                .collect(),
            0.3,
        );
        let duration = truth.duration_s();
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let times: Vec<f64> = (0..(duration * 100.0) as usize)
            .map(|i| i as f64 * 0.01)
            .collect();
        let values: Vec<Vector3<f64>> = times
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                let offset = if i % 7 == 3 {
                    Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)).normalize() * 0.03
                } else {
                    Vector3::zeros()
                };
                truth.evaluate(t)[0] + offset
            })
            .collect();
        let weights = vec![0.01; times.len()];
        let penalties = [(2, 1e-6), (3, 1e-9)];
        let plain = UniformBSpline::fit(&times, &values, &weights, duration, 0.15, &penalties)
            .expect("dense samples");
        let (robust, robust_weights) =
            UniformBSpline::fit_huber(&times, &values, &weights, duration, 0.15, &penalties, 5e-4)
                .expect("dense samples");
        let worst = |spline: &UniformBSpline<3>| {
            times
                .iter()
                .map(|&t| (spline.evaluate(t)[0] - truth.evaluate(t)[0]).norm())
                .fold(0.0, f64::max)
        };
        let (plain_error, robust_error) = (worst(&plain), worst(&robust));
        assert!(plain_error > 2e-3, "least squares off by {plain_error} m");
        assert!(
            robust_error < 0.25 * plain_error,
            "robust fit off by {robust_error} m"
        );
        // The outliers, and only they, lose most of their weight.
        for (i, weight) in robust_weights.iter().enumerate() {
            let outlier = i % 7 == 3;
            assert_eq!(*weight < 0.005, outlier, "sample {i}: weight {weight}");
        }
    }

    #[test]
    fn median_of_odd_even_and_empty_lists() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&[]), 0.0);
    }
}
