//! Second-order forward-mode differentiation ("jets"): a value with its
//! first and second time derivatives, carried through the arithmetic that
//! builds a reference attitude, so the controller gets exact feed-forward
//! angular velocity and acceleration without deriving them by hand.

use std::ops::{Add, Mul, Neg, Sub};

use nalgebra::{Matrix3, Vector3};

/// A scalar with its first and second time derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet {
    /// Value.
    pub v: f64,
    /// First derivative.
    pub d: f64,
    /// Second derivative.
    pub dd: f64,
}

impl Jet {
    /// A jet from its value and two derivatives.
    pub fn new(v: f64, d: f64, dd: f64) -> Self {
        Self { v, d, dd }
    }

    /// A constant.
    pub fn constant(v: f64) -> Self {
        Self::new(v, 0.0, 0.0)
    }

    /// Square root (value must be positive).
    pub fn sqrt(self) -> Self {
        let s = self.v.sqrt();
        Self::new(
            s,
            self.d / (2.0 * s),
            self.dd / (2.0 * s) - self.d * self.d / (4.0 * s * s * s),
        )
    }

    /// Reciprocal (value must be non-zero).
    pub fn recip(self) -> Self {
        let r = 1.0 / self.v;
        Self::new(
            r,
            -self.d * r * r,
            (2.0 * self.d * self.d * r - self.dd) * r * r,
        )
    }

    /// Sine.
    pub fn sin(self) -> Self {
        let (s, c) = self.v.sin_cos();
        Self::new(s, c * self.d, c * self.dd - s * self.d * self.d)
    }

    /// Cosine.
    pub fn cos(self) -> Self {
        let (s, c) = self.v.sin_cos();
        Self::new(c, -s * self.d, -s * self.dd - c * self.d * self.d)
    }
}

impl Add for Jet {
    type Output = Jet;
    fn add(self, o: Jet) -> Jet {
        Jet::new(self.v + o.v, self.d + o.d, self.dd + o.dd)
    }
}

impl Sub for Jet {
    type Output = Jet;
    fn sub(self, o: Jet) -> Jet {
        Jet::new(self.v - o.v, self.d - o.d, self.dd - o.dd)
    }
}

impl Neg for Jet {
    type Output = Jet;
    fn neg(self) -> Jet {
        Jet::new(-self.v, -self.d, -self.dd)
    }
}

impl Mul for Jet {
    type Output = Jet;
    fn mul(self, o: Jet) -> Jet {
        Jet::new(
            self.v * o.v,
            self.d * o.v + self.v * o.d,
            self.dd * o.v + 2.0 * self.d * o.d + self.v * o.dd,
        )
    }
}

/// A 3-vector of jets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JetVec3(pub [Jet; 3]);

impl JetVec3 {
    /// A vector jet from a value and its two derivatives.
    pub fn new(v: &Vector3<f64>, d: &Vector3<f64>, dd: &Vector3<f64>) -> Self {
        Self([0, 1, 2].map(|i| Jet::new(v[i], d[i], dd[i])))
    }

    /// Dot product.
    pub fn dot(&self, o: &JetVec3) -> Jet {
        self.0[0] * o.0[0] + self.0[1] * o.0[1] + self.0[2] * o.0[2]
    }

    /// Cross product.
    pub fn cross(&self, o: &JetVec3) -> JetVec3 {
        let (a, b) = (&self.0, &o.0);
        JetVec3([
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ])
    }

    /// Scales by a scalar jet.
    pub fn scale(&self, s: Jet) -> JetVec3 {
        JetVec3(self.0.map(|c| c * s))
    }

    /// Unit vector along this one (norm must be non-zero).
    pub fn normalize(&self) -> JetVec3 {
        self.scale(self.dot(self).sqrt().recip())
    }

    /// The value, first and second derivative as plain vectors.
    pub fn parts(&self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let c = &self.0;
        (
            Vector3::new(c[0].v, c[1].v, c[2].v),
            Vector3::new(c[0].d, c[1].d, c[2].d),
            Vector3::new(c[0].dd, c[1].dd, c[2].dd),
        )
    }
}

/// A rotation matrix with its two derivatives, from jet columns; gives the
/// body angular velocity `vee(R^T dR)` and acceleration
/// `vee(R^T ddR - hat(w)^2)` (from `dR = R hat(w)`).
pub fn body_rates(columns: [&JetVec3; 3]) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let parts = columns.map(|c| c.parts());
    let r = Matrix3::from_columns(&[parts[0].0, parts[1].0, parts[2].0]);
    let dr = Matrix3::from_columns(&[parts[0].1, parts[1].1, parts[2].1]);
    let ddr = Matrix3::from_columns(&[parts[0].2, parts[1].2, parts[2].2]);
    let w_hat = r.transpose() * dr;
    let omega = Vector3::new(w_hat[(2, 1)], w_hat[(0, 2)], w_hat[(1, 0)]);
    let alpha_hat = r.transpose() * ddr - w_hat * w_hat;
    let alpha = Vector3::new(alpha_hat[(2, 1)], alpha_hat[(0, 2)], alpha_hat[(1, 0)]);
    (r, omega, alpha)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn finite_difference(f: impl Fn(f64) -> f64, t: f64) -> (f64, f64) {
        let h = 1e-4;
        (
            (f(t + h) - f(t - h)) / (2.0 * h),
            (f(t + h) - 2.0 * f(t) + f(t - h)) / (h * h),
        )
    }

    #[test]
    fn jet_derivatives_match_finite_differences() {
        let x = |t: f64| Jet::new(1.3 + 0.4 * t * t, 0.8 * t, 0.8);
        let composite = |t: f64| ((x(t) * x(t)).sqrt().recip() * x(t).sin() + x(t).cos()).v;
        let composite_jet = |t: f64| (x(t) * x(t)).sqrt().recip() * x(t).sin() + x(t).cos();
        for t in [-0.7, 0.1, 0.9, 2.0] {
            let (d, dd) = finite_difference(composite, t);
            let jet = composite_jet(t);
            assert!((jet.d - d).abs() < 1e-6, "t={t}: {} vs {d}", jet.d);
            assert!((jet.dd - dd).abs() < 1e-4, "t={t}: {} vs {dd}", jet.dd);
        }
    }

    #[test]
    fn body_rates_of_a_constant_rate_spin_are_that_rate() {
        let rate = 0.7;
        let angle = Jet::new(0.3, rate, 0.0);
        let (c, s) = (angle.cos(), angle.sin());
        let zero = Jet::constant(0.0);
        let one = Jet::constant(1.0);
        let x = JetVec3([c, s, zero]);
        let y = JetVec3([-s, c, zero]);
        let z = JetVec3([zero, zero, one]);
        let (_, omega, alpha) = body_rates([&x, &y, &z]);
        assert!((omega - Vector3::new(0.0, 0.0, rate)).norm() < 1e-12);
        assert!(alpha.norm() < 1e-12);
    }
}
