//! A closed quintic B-spline flown around and around: the body of the square
//! and the random loop.

use nalgebra::Vector3;

use super::Derivatives;
use super::arc_length::ArcLengthLoop;
use super::bspline::UniformBSpline;
use super::heading::{Domain, YawProfile};
use super::{FlatState, Heading, Trajectory, TrajectoryError, flat_state};

/// How a closed spline is timed.
#[derive(Debug, Clone, PartialEq)]
enum Timing {
    /// Knots evenly spaced in time, scaled so the mean speed is the one
    /// asked: the speed follows the spacing of the control points.
    EvenKnots(UniformBSpline<3>),
    /// Constant speed along the curve (arc-length parametrisation).
    ConstantSpeed(ArcLengthLoop),
}

/// A closed uniform quintic B-spline with a yaw profile, repeating with its
/// period.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SplineLoop {
    timing: Timing,
    yaw: YawProfile,
}

impl SplineLoop {
    /// The closed spline over `control_points` (at least 6) with knots
    /// evenly spaced in time, so that its length over its period is the
    /// mean speed `speed_m_s` (positive); `heading_field` names the heading
    /// in errors.
    pub(crate) fn even_knots(
        control_points: Vec<Vector3<f64>>,
        speed_m_s: f64,
        heading: Heading,
        heading_field: &'static str,
    ) -> Result<Self, TrajectoryError> {
        let unit = UniformBSpline::closed(control_points, 1.0);
        let length_m = unit.arc_length();
        Self::new(
            Timing::EvenKnots(unit.with_duration(length_m / speed_m_s)),
            heading,
            heading_field,
        )
    }

    /// A loop flown at constant speed; `heading_field` names the heading in
    /// errors.
    pub(crate) fn constant_speed(
        path: ArcLengthLoop,
        heading: Heading,
        heading_field: &'static str,
    ) -> Result<Self, TrajectoryError> {
        Self::new(Timing::ConstantSpeed(path), heading, heading_field)
    }

    /// The loop with its yaw profile for `heading`.
    fn new(
        timing: Timing,
        heading: Heading,
        heading_field: &'static str,
    ) -> Result<Self, TrajectoryError> {
        let yaw = YawProfile::new(
            heading,
            Domain::Periodic(timing.period_s()),
            |t| timing.evaluate(t),
            heading_field,
        )?;
        Ok(Self { timing, yaw })
    }

    /// Time of one lap, s.
    pub(crate) fn period_s(&self) -> f64 {
        self.timing.period_s()
    }

    /// The control points, whose convex hull holds the curve, m.
    pub(crate) fn control_points(&self) -> &[Vector3<f64>] {
        match &self.timing {
            Timing::EvenKnots(spline) => spline.control_points(),
            Timing::ConstantSpeed(path) => path.control_points(),
        }
    }
}

impl Timing {
    /// Time of one lap, s.
    fn period_s(&self) -> f64 {
        match self {
            Self::EvenKnots(spline) => spline.duration_s(),
            Self::ConstantSpeed(path) => path.period_s(),
        }
    }

    /// Position and its first four time derivatives at `t_s`.
    fn evaluate(&self, t_s: f64) -> Derivatives<3> {
        match self {
            Self::EvenKnots(spline) => spline.evaluate(t_s),
            Self::ConstantSpeed(path) => path.evaluate(t_s),
        }
    }
}

impl Trajectory for SplineLoop {
    fn sample(&self, t_s: f64) -> FlatState {
        let d = self.timing.evaluate(t_s);
        flat_state(&d, self.yaw.evaluate(t_s, &d))
    }
}
