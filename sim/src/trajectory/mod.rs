//! Reference trajectories for the geometric SE(3) controller (Lee, Leok and
//! McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)",
//! CDC 2010), with the differential-flatness feed-forward of Mellinger and
//! Kumar ("Minimum snap trajectory generation and control for quadrotors",
//! ICRA 2011): position and its first four time derivatives, and yaw with
//! two.
//!
//! World frame: z up, gravity along -z, origin at the centre of the arena
//! floor. Time `t_s` is in seconds from the start of the trajectory.
//!
//! Every derivative is analytic (no finite differences at run time), and
//! `sample` costs at most about a microsecond (the random loop's
//! arc-length inversion; a few hundred floating-point operations for the
//! others) with no allocation. Positions are C4 in time (the square, random
//! loop and replay are uniform quintic B-splines, the random loop
//! reparametrised by arc length; the circle and figure-8 trigonometric);
//! yaw is unwrapped (continuous across laps), C4 when constant or fitted, C2
//! when it follows the velocity. A replay holds still before its start and
//! after its end, so its velocity steps to zero there if the recording
//! starts or ends in motion.
//!
//! - [`Hover`]: a fixed point.
//! - [`Circle`]: constant speed circle.
//! - [`Figure8`]: a lemniscate of Gerono.
//! - [`Square`]: a square with smoothed corners (closed quintic B-spline).
//! - [`RandomLoop`]: a closed quintic B-spline shaped by a seeded smooth
//!   random walk inside a [`FlightVolume`], flown at constant speed within
//!   bounds on acceleration, forward yaw rate and yaw acceleration.
//! - [`Replay`]: a robust smoothing-spline fit of a recorded flight (bursts
//!   of poses merged, mis-stamped poses down-weighted), shifted into a
//!   [`FlightVolume`].

mod arc_length;
mod banded;
mod bspline;
mod circle;
mod figure8;
mod heading;
mod hover;
mod jet;
mod lapped;
mod quadrature;
mod random;
mod replay;
mod spline_loop;
mod square;
#[cfg(test)]
mod testing;

pub use circle::{Circle, CircleParams};
pub use figure8::{Figure8, Figure8Params};
pub use heading::{FORWARD_FULL_SPEED_M_S, Heading};
pub use hover::{Hover, HoverParams};
pub use random::{RandomLoop, RandomParams};
pub use replay::{Replay, ReplayHeading, ReplayParams};
pub use square::{Square, SquareParams};

use nalgebra::{SVector, Vector3};

/// Differentially flat outputs of a quadrotor reference at one instant
/// (world frame, z up). Position, its derivatives and yaw determine the
/// full state and inputs of the vehicle (Mellinger and Kumar 2011).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatState {
    /// Position of the vehicle centre in the world frame, m.
    pub position: Vector3<f64>,
    /// Velocity in the world frame, m/s.
    pub velocity: Vector3<f64>,
    /// Acceleration in the world frame (without gravity), m/s^2.
    pub acceleration: Vector3<f64>,
    /// Jerk in the world frame, m/s^3.
    pub jerk: Vector3<f64>,
    /// Snap in the world frame, m/s^4.
    pub snap: Vector3<f64>,
    /// Heading of the body x axis about world z, rad, unwrapped (continuous
    /// in time, not reduced to (-pi, pi]).
    pub yaw: f64,
    /// Time derivative of `yaw`, rad/s.
    pub yaw_rate: f64,
    /// Second time derivative of `yaw`, rad/s^2.
    pub yaw_acceleration: f64,
}

/// A reference trajectory: flat outputs as a function of time. `sample` is
/// called at the 1 kHz control rate and does not allocate.
pub trait Trajectory: Send + Sync {
    /// The flat outputs at `t_s` seconds from the start of the trajectory.
    fn sample(&self, t_s: f64) -> FlatState;
}

/// The axis-aligned box the vehicle centre may occupy (the arena minus its
/// wall band, clearances and the vehicle radius), world frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightVolume {
    /// Lowest corner, m.
    pub min: Vector3<f64>,
    /// Highest corner, m.
    pub max: Vector3<f64>,
}

impl FlightVolume {
    /// Centre of the box, m.
    pub fn center(&self) -> Vector3<f64> {
        0.5 * (self.min + self.max)
    }

    /// Edge lengths of the box along x, y, z, m.
    pub fn size(&self) -> Vector3<f64> {
        self.max - self.min
    }

    /// Whether a world point lies inside the box (boundary included).
    pub fn contains(&self, point: &Vector3<f64>) -> bool {
        (0..3).all(|i| point[i] >= self.min[i] && point[i] <= self.max[i])
    }

    /// The box must be finite with `min < max` on every axis.
    fn validate(&self) -> Result<(), TrajectoryError> {
        let ordered = (0..3).all(|i| self.min[i] < self.max[i]);
        if ordered
            && self
                .min
                .iter()
                .chain(self.max.iter())
                .all(|v| v.is_finite())
        {
            Ok(())
        } else {
            Err(TrajectoryError::InvalidVolume {
                min: self.min.into(),
                max: self.max.into(),
            })
        }
    }

    /// Checks that the box `[min, max]` swept by a trajectory lies inside the
    /// volume; `trajectory` names it in the error.
    fn require_contains_box(
        &self,
        trajectory: &'static str,
        min: Vector3<f64>,
        max: Vector3<f64>,
    ) -> Result<(), TrajectoryError> {
        self.validate()?;
        if self.contains(&min) && self.contains(&max) {
            Ok(())
        } else {
            Err(TrajectoryError::OutsideVolume {
                trajectory,
                min: min.into(),
                max: max.into(),
                volume_min: self.min.into(),
                volume_max: self.max.into(),
            })
        }
    }
}

/// Errors in trajectory parameters or in a recording to replay.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// A parameter is out of its range; `field` is its path in the scenario
    /// file, e.g. `circle.radius_m`.
    #[error("{field} = {value} is invalid: expected {expected}")]
    InvalidParameter {
        /// Path of the offending field.
        field: &'static str,
        /// The value given, as written.
        value: String,
        /// What the field must be.
        expected: &'static str,
    },
    /// The trajectory leaves the flight volume.
    #[error(
        "the {trajectory} spans {} .. {} m, which leaves the flight volume {} .. {} m",
        Millimetres(.min), Millimetres(.max), Millimetres(.volume_min), Millimetres(.volume_max)
    )]
    OutsideVolume {
        /// Which trajectory.
        trajectory: &'static str,
        /// Lowest corner of the box the trajectory sweeps, m.
        min: [f64; 3],
        /// Highest corner of the box the trajectory sweeps, m.
        max: [f64; 3],
        /// Lowest corner of the flight volume, m.
        volume_min: [f64; 3],
        /// Highest corner of the flight volume, m.
        volume_max: [f64; 3],
    },
    /// The flight volume itself is empty or not finite.
    #[error(
        "flight volume {} .. {} m must be finite with min < max on every axis",
        Millimetres(.min), Millimetres(.max)
    )]
    InvalidVolume {
        /// Lowest corner given, m.
        min: [f64; 3],
        /// Highest corner given, m.
        max: [f64; 3],
    },
    /// Too few poses are left to fit once `replay.start_s` is skipped.
    #[error("replay needs at least {needed} poses after replay.start_s, got {got}")]
    TooFewSamples {
        /// Poses left.
        got: usize,
        /// Poses needed.
        needed: usize,
    },
    /// The recording's timestamps go backwards.
    #[error("pose {index} has timestamp {timestamp_ns} ns, earlier than the pose before it")]
    TimestampsDecrease {
        /// Index of the offending pose in the recording.
        index: usize,
        /// Its timestamp, ns.
        timestamp_ns: i64,
    },
    /// A recorded pose holds NaN or infinity.
    #[error("pose {index} of the recording is not finite")]
    NonFinitePose {
        /// Index of the offending pose in the recording.
        index: usize,
    },
    /// The body axis that defines the recorded heading is too close to
    /// vertical for its heading to mean anything.
    #[error(
        "replay.recorded_forward_axis_body = {axis:?} is within 60 degrees of vertical at pose {index} (horizontal part {horizontal:.2} < 0.5); choose a body axis that stays near horizontal (EuRoC's IMU frame has x up: use [0, 0, 1])"
    )]
    RecordedHeadingUndefined {
        /// The axis given, body frame.
        axis: [f64; 3],
        /// Index of the first pose where it is too steep.
        index: usize,
        /// Length of its horizontal part there (1 = level).
        horizontal: f64,
    },
    /// The recorded flight is larger than the flight volume on some axis.
    #[error(
        "the recording spans {:.2} x {:.2} x {:.2} m and needs an arena whose flight volume is at least {:.2} x {:.2} x {:.2} m; this flight volume is {:.2} x {:.2} x {:.2} m",
        .extent_m[0], .extent_m[1], .extent_m[2], .extent_m[0], .extent_m[1], .extent_m[2],
        .volume_size_m[0], .volume_size_m[1], .volume_size_m[2]
    )]
    RecordingDoesNotFit {
        /// Extent of the fitted flight along x, y, z, m.
        extent_m: [f64; 3],
        /// Size of the flight volume along x, y, z, m.
        volume_size_m: [f64; 3],
    },
    /// None of the random loops drawn keeps within the dynamic bounds.
    #[error(
        "none of the {draws} random loops drawn from random.seed = {seed} keeps within random.max_acceleration_m_s2 = {max_acceleration_m_s2} m/s^2, random.max_yaw_rate_rad_s = {max_yaw_rate_rad_s} rad/s and random.max_yaw_acceleration_rad_s2 = {max_yaw_acceleration_rad_s2} rad/s^2 at random.speed_m_s = {speed_m_s} m/s (the closest needs {closest_acceleration_m_s2:.2} m/s^2, {closest_yaw_rate_rad_s:.2} rad/s and {closest_yaw_acceleration_rad_s2:.2} rad/s^2); lower the speed or random.waypoint_count, raise the bounds, or enlarge the flight volume"
    )]
    RandomLoopTooDemanding {
        /// Waypoint sets drawn.
        draws: usize,
        /// The generator's seed.
        seed: u64,
        /// Speed along the loop, m/s.
        speed_m_s: f64,
        /// Acceleration bound, m/s^2.
        max_acceleration_m_s2: f64,
        /// Forward yaw-rate bound, rad/s.
        max_yaw_rate_rad_s: f64,
        /// Forward yaw-acceleration bound, rad/s^2.
        max_yaw_acceleration_rad_s2: f64,
        /// Peak acceleration of the draw that came closest, m/s^2.
        closest_acceleration_m_s2: f64,
        /// Peak forward yaw rate of the draw that came closest, rad/s.
        closest_yaw_rate_rad_s: f64,
        /// Peak forward yaw acceleration of the draw that came closest,
        /// rad/s^2.
        closest_yaw_acceleration_rad_s2: f64,
    },
    /// The smoothing fit's normal equations are not positive definite (for
    /// example every pose at the same instant).
    #[error("the smoothing-spline fit of the recording is singular")]
    SingularFit,
}

/// Displays a point in metres with three decimals (millimetres), as
/// `[x, y, z]`.
struct Millimetres<'a>(&'a [f64; 3]);

impl std::fmt::Display for Millimetres<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x, y, z] = self.0;
        write!(f, "[{x:.3}, {y:.3}, {z:.3}]")
    }
}

/// Position and its first four time derivatives (value, velocity,
/// acceleration, jerk, snap) of a `D`-dimensional curve, SI units.
pub(crate) type Derivatives<const D: usize> = [SVector<f64, D>; 5];

/// Assembles a flat state from translational derivatives and
/// `[yaw, yaw_rate, yaw_acceleration]`.
fn flat_state(d: &Derivatives<3>, yaw: [f64; 3]) -> FlatState {
    FlatState {
        position: d[0],
        velocity: d[1],
        acceleration: d[2],
        jerk: d[3],
        snap: d[4],
        yaw: yaw[0],
        yaw_rate: yaw[1],
        yaw_acceleration: yaw[2],
    }
}

/// Checks that a parameter is finite and strictly positive.
fn require_positive(field: &'static str, value: f64) -> Result<f64, TrajectoryError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(TrajectoryError::InvalidParameter {
            field,
            value: value.to_string(),
            expected: "a finite number > 0",
        })
    }
}

/// Checks that a point parameter is finite and converts it.
fn require_finite_point(
    field: &'static str,
    value: [f64; 3],
) -> Result<Vector3<f64>, TrajectoryError> {
    if value.iter().all(|v| v.is_finite()) {
        Ok(Vector3::from(value))
    } else {
        Err(TrajectoryError::InvalidParameter {
            field,
            value: format!("{value:?}"),
            expected: "three finite numbers, m",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn volume_errors_print_metres_to_the_millimetre() {
        let error = TrajectoryError::OutsideVolume {
            trajectory: "circle",
            min: [-2.123_456_789, -1.0, 0.3],
            max: [2.0004999, 1.25, 1.999_999_9],
            volume_min: [-2.5, -1.5, 0.35],
            volume_max: [2.5, 1.5, 2.65],
        };
        assert_eq!(
            error.to_string(),
            "the circle spans [-2.123, -1.000, 0.300] .. [2.000, 1.250, 2.000] m, which leaves \
             the flight volume [-2.500, -1.500, 0.350] .. [2.500, 1.500, 2.650] m"
        );
        let empty = TrajectoryError::InvalidVolume {
            min: [0.1, 0.0, f64::NAN],
            max: [0.0, 1.0 / 3.0, 1.0],
        };
        assert_eq!(
            empty.to_string(),
            "flight volume [0.100, 0.000, NaN] .. [0.000, 0.333, 1.000] m must be finite with \
             min < max on every axis"
        );
    }
}
