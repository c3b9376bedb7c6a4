//! Gauss-Legendre quadrature, for arc lengths and spline penalty matrices.

/// Nodes and weights of 5-point Gauss-Legendre quadrature on [0, 1]; exact
/// for polynomials up to degree 9 (Abramowitz and Stegun, Table 25.4).
pub(crate) const GAUSS_LEGENDRE_5: [(f64, f64); 5] = [
    (0.046_910_077_030_668_004, 0.118_463_442_528_094_54),
    (0.230_765_344_947_158_45, 0.239_314_335_249_683_23),
    (0.5, 0.284_444_444_444_444_44),
    (0.769_234_655_052_841_6, 0.239_314_335_249_683_23),
    (0.953_089_922_969_332, 0.118_463_442_528_094_54),
];

/// Integral of `f` over `[a, b]`, split into `intervals` equal pieces, each
/// integrated with [`GAUSS_LEGENDRE_5`].
pub(crate) fn integrate(f: impl Fn(f64) -> f64, a: f64, b: f64, intervals: usize) -> f64 {
    let pieces = intervals.max(1);
    let width = (b - a) / pieces as f64;
    (0..pieces)
        .map(|piece| {
            let start = a + piece as f64 * width;
            GAUSS_LEGENDRE_5
                .iter()
                .map(|&(node, weight)| weight * f(start + node * width))
                .sum::<f64>()
        })
        .sum::<f64>()
        * width
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_and_degree_nine_is_exact() {
        let total: f64 = GAUSS_LEGENDRE_5.iter().map(|&(_, w)| w).sum();
        assert!((total - 1.0).abs() < 1e-15);
        // Integral of x^9 over [0, 2] is 2^10 / 10.
        let value = integrate(|x| x.powi(9), 0.0, 2.0, 1);
        assert!((value - 102.4).abs() < 1e-11, "{value}");
    }

    #[test]
    fn smooth_integrand_converges_with_intervals() {
        // Integral of sin over [0, pi] is 2.
        let value = integrate(f64::sin, 0.0, std::f64::consts::PI, 8);
        assert!((value - 2.0).abs() < 1e-12, "{value}");
    }
}
