//! Truncated Taylor series of order 4 ("jets"): forward-mode automatic
//! differentiation up to the fourth derivative, for the chain rule through
//! a reparametrisation (Griewank and Walther, "Evaluating Derivatives", 2nd
//! ed., SIAM 2008, chapter 13: Taylor arithmetic).
//!
//! The jet of `x` at `e = 0` holds the Taylor coefficients `x_k = x^(k)(0) /
//! k!`, so that `x(e) = sum_k x_k e^k + O(e^5)`; powers, dot products and
//! compositions of jets are the jets of the powers, dot products and
//! compositions of the functions. A scalar jet is a `Jet<1>`.

use nalgebra::SVector;

use super::Derivatives;

/// Highest derivative a jet carries.
const ORDER: usize = 4;

/// `k!` for `k = 0 ..= ORDER`.
const FACTORIALS: [f64; ORDER + 1] = [1.0, 1.0, 2.0, 6.0, 24.0];

/// Taylor coefficients, up to `e^4`, of a `D`-vector function at one point.
pub(crate) type Jet<const D: usize> = [SVector<f64, D>; ORDER + 1];

/// The jet of a function from its value and first four derivatives.
pub(crate) fn from_derivatives<const D: usize>(d: &Derivatives<D>) -> Jet<D> {
    std::array::from_fn(|k| d[k] / FACTORIALS[k])
}

/// The value and first four derivatives of a function from its jet.
pub(crate) fn to_derivatives<const D: usize>(jet: &Jet<D>) -> Derivatives<D> {
    std::array::from_fn(|k| jet[k] * FACTORIALS[k])
}

/// The jet of `f(x(e))` from the jet of `f` at `x(0)` (in powers of `x -
/// x(0)`) and the jet of `x`, by Horner's rule in `x(e) - x(0)`, which
/// starts at `e^1`: coefficient `k` of the result uses those of `f` and `x`
/// up to `k` only.
pub(crate) fn compose<const D: usize>(f: &Jet<D>, x: &Jet<1>) -> Jet<D> {
    let mut sum: Jet<D> = [SVector::zeros(); ORDER + 1];
    for outer in f.iter().rev() {
        // sum <- sum * (x - x(0)) + outer, highest coefficient first so
        // that each reads the old lower ones.
        for m in (1..=ORDER).rev() {
            sum[m] = (1..=m).fold(SVector::zeros(), |term, j| term + sum[m - j] * x[j].x);
        }
        sum[0] = *outer;
    }
    sum
}

/// The jet of `a . b`.
pub(crate) fn dot<const D: usize>(a: &Jet<D>, b: &Jet<D>) -> Jet<1> {
    std::array::from_fn(|k| SVector::<f64, 1>::new((0..=k).map(|j| a[j].dot(&b[k - j])).sum()))
}

/// The jet of `x^exponent` for a positive value `x(0)`, by the recurrence
/// `k x_0 y_k = sum_(j=1..k) ((exponent + 1) j - k) x_j y_(k-j)` that
/// follows from `x y' = exponent x' y` (Griewank and Walther, Table 13.2).
pub(crate) fn powf(x: &Jet<1>, exponent: f64) -> Jet<1> {
    let mut y: Jet<1> = [SVector::zeros(); ORDER + 1];
    y[0].x = x[0].x.powf(exponent);
    for k in 1..=ORDER {
        let sum: f64 = (1..=k)
            .map(|j| ((exponent + 1.0) * j as f64 - k as f64) * x[j].x * y[k - j].x)
            .sum();
        y[k].x = sum / (k as f64 * x[0].x);
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector1, Vector2};

    fn scalar(coefficients: [f64; ORDER + 1]) -> Jet<1> {
        coefficients.map(Vector1::new)
    }

    #[test]
    fn powf_matches_the_binomial_series() {
        // (1 + e)^a = sum_k binom(a, k) e^k.
        let exponents = [-0.5, 0.5, -1.0, 2.0, 1.0 / 3.0];
        assert!(!exponents.is_empty());
        for a in exponents {
            let jet = powf(&scalar([1.0, 1.0, 0.0, 0.0, 0.0]), a);
            let mut binomial = 1.0;
            for (k, coefficient) in jet.iter().enumerate() {
                assert!(
                    (coefficient.x - binomial).abs() < 1e-14,
                    "a {a}, k {k}: {} vs {binomial}",
                    coefficient.x
                );
                binomial *= (a - k as f64) / (k as f64 + 1.0);
            }
        }
    }

    #[test]
    fn composition_applies_the_chain_rule_to_fourth_order() {
        // exp(0.3 + sin e): the derivatives of exp(sin e) at 0 are
        // [1, 1, 1, 0, -3], times exp(0.3).
        let exp_at = from_derivatives(&[Vector1::new(0.3_f64.exp()); 5]);
        let inner = scalar([0.3, 1.0, 0.0, -1.0 / 6.0, 0.0]);
        let outer = to_derivatives(&compose(&exp_at, &inner));
        let expected = [1.0, 1.0, 1.0, 0.0, -3.0];
        for k in 0..=ORDER {
            assert!(
                (outer[k].x - 0.3_f64.exp() * expected[k]).abs() < 1e-13,
                "order {k}: {}",
                outer[k].x
            );
        }
    }

    #[test]
    fn dot_of_vector_jets_is_the_jet_of_the_dot_product() {
        // (cos e, sin e) . (cos e, sin e) = 1.
        let unit: Derivatives<2> = [
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, 1.0),
            Vector2::new(-1.0, 0.0),
            Vector2::new(0.0, -1.0),
            Vector2::new(1.0, 0.0),
        ];
        let circle = compose(&from_derivatives(&unit), &scalar([0.0, 1.0, 0.0, 0.0, 0.0]));
        let squared = dot(&circle, &circle);
        assert!((squared[0].x - 1.0).abs() < 1e-15);
        for (k, coefficient) in squared.iter().enumerate().skip(1) {
            assert!(coefficient.x.abs() < 1e-15, "order {k}: {}", coefficient.x);
        }
    }
}
