//! A closed curve flown lap after lap with a yaw profile: the body of every
//! looping trajectory (circle, figure-8, square, random loop), which differ
//! only in their curve.

use super::heading::{Domain, YawProfile};
use super::{Derivatives, FlatState, Heading, Trajectory, TrajectoryError, flat_state};

/// A closed curve in time, world frame: position and its first four time
/// derivatives, repeating with its period.
pub(crate) trait ClosedCurve {
    /// Time of one lap, s.
    fn period_s(&self) -> f64;

    /// Position (m) and its first four time derivatives at `t_s`.
    fn evaluate(&self, t_s: f64) -> Derivatives<3>;
}

/// A closed curve with the yaw profile of a [`Heading`] along it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Lapped<C> {
    curve: C,
    yaw: YawProfile,
}

impl<C: ClosedCurve> Lapped<C> {
    /// `curve` with the yaw profile for `heading` over its period;
    /// `heading_field` names the heading in errors (`circle.heading`).
    pub(crate) fn new(
        curve: C,
        heading: Heading,
        heading_field: &'static str,
    ) -> Result<Self, TrajectoryError> {
        let yaw = YawProfile::new(
            heading,
            Domain::Periodic(curve.period_s()),
            |t| curve.evaluate(t),
            heading_field,
        )?;
        Ok(Self { curve, yaw })
    }

    /// Time of one lap, s.
    pub(crate) fn period_s(&self) -> f64 {
        self.curve.period_s()
    }

    /// The curve flown.
    pub(crate) fn curve(&self) -> &C {
        &self.curve
    }
}

impl<C: ClosedCurve + Send + Sync> Trajectory for Lapped<C> {
    fn sample(&self, t_s: f64) -> FlatState {
        let d = self.curve.evaluate(t_s);
        flat_state(&d, self.yaw.evaluate(t_s, &d))
    }
}
