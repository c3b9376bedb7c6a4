//! A closed quintic B-spline, timed one of two ways: the curve of the square
//! and the random loop.

use nalgebra::Vector3;

use super::Derivatives;
use super::arc_length::ArcLengthLoop;
use super::bspline::UniformBSpline;
use super::lapped::ClosedCurve;

/// A closed uniform quintic B-spline and how it is timed.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum SplineLoop {
    /// Knots evenly spaced in time, scaled so the mean speed is the one
    /// asked: the speed follows the spacing of the control points.
    EvenKnots(UniformBSpline<3>),
    /// Constant speed along the curve (arc-length parametrisation).
    ConstantSpeed(ArcLengthLoop),
}

impl SplineLoop {
    /// The closed spline over `control_points` (at least 6) with knots
    /// evenly spaced in time, so that its length over its period is the
    /// mean speed `speed_m_s` (positive).
    pub(crate) fn even_knots(control_points: Vec<Vector3<f64>>, speed_m_s: f64) -> Self {
        let unit = UniformBSpline::closed(control_points, 1.0);
        let length_m = unit.arc_length();
        Self::EvenKnots(unit.with_duration(length_m / speed_m_s))
    }

    /// The control points, whose convex hull holds the curve, m.
    pub(crate) fn control_points(&self) -> &[Vector3<f64>] {
        match self {
            Self::EvenKnots(spline) => spline.control_points(),
            Self::ConstantSpeed(path) => path.control_points(),
        }
    }
}

impl ClosedCurve for SplineLoop {
    fn period_s(&self) -> f64 {
        match self {
            Self::EvenKnots(spline) => spline.duration_s(),
            Self::ConstantSpeed(path) => path.period_s(),
        }
    }

    fn evaluate(&self, t_s: f64) -> Derivatives<3> {
        match self {
            Self::EvenKnots(spline) => spline.evaluate(t_s),
            Self::ConstantSpeed(path) => path.evaluate(t_s),
        }
    }
}
