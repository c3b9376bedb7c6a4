//! Quadrotor airframe parameters, the rotor model and the mixer.
//!
//! Rotor layout ("+" configuration, as the RotorS hummingbird): rotor 0 on
//! +x (front), 1 on +y (left), 2 on -x (back), 3 on -y (right), all at
//! `arm_length_m` from the centre of mass, thrust along body +z. Rotors 0
//! and 2 turn so that their reaction torque on the body is +z, rotors 1 and
//! 3 the opposite way.

use nalgebra::{Vector3, Vector4};
use serde::{Deserialize, Serialize};

/// Direction of each rotor's reaction torque about body z.
const YAW_SIGN: [f64; 4] = [1.0, -1.0, 1.0, -1.0];

/// Physical parameters of the quadrotor. Defaults are the RotorS
/// hummingbird (AscTec Hummingbird, `rotors_description/urdf/hummingbird.xacro`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Total mass including rotors, kg.
    pub mass_kg: f64,
    /// Principal moments of inertia about body x, y, z, kg m^2.
    pub inertia_kg_m2: [f64; 3],
    /// Distance from the centre of mass to each rotor axis, m.
    pub arm_length_m: f64,
    /// Thrust coefficient kf: thrust = kf * w^2, N / (rad/s)^2.
    pub thrust_coefficient: f64,
    /// Moment coefficient km: yaw reaction torque = km * thrust, m.
    pub moment_coefficient_m: f64,
    /// First-order motor time constant when speeding up, s.
    pub motor_time_constant_up_s: f64,
    /// First-order motor time constant when slowing down, s.
    pub motor_time_constant_down_s: f64,
    /// Lowest rotor speed the motors hold in flight, rad/s.
    pub rotor_speed_min_rad_s: f64,
    /// Highest rotor speed, rad/s.
    pub rotor_speed_max_rad_s: f64,
    /// Rotor drag coefficient c: each rotor adds the force
    /// `-c * |w| * v_perp` (v_perp: body velocity perpendicular to the rotor
    /// axis), N / ((m/s) (rad/s)), as in RotorS.
    pub rotor_drag_coefficient: f64,
    /// Half extents of the collision box around the frame and rotors, m.
    pub collision_half_extents_m: [f64; 3],
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            mass_kg: 0.716,
            inertia_kg_m2: [0.007, 0.007, 0.012],
            arm_length_m: 0.17,
            thrust_coefficient: 8.54858e-6,
            moment_coefficient_m: 0.016,
            motor_time_constant_up_s: 0.0125,
            motor_time_constant_down_s: 0.025,
            rotor_speed_min_rad_s: 0.0,
            rotor_speed_max_rad_s: 838.0,
            rotor_drag_coefficient: 8.06428e-5,
            collision_half_extents_m: [0.22, 0.22, 0.05],
        }
    }
}

/// Errors in vehicle parameters.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VehicleError {
    /// A parameter that must be positive and finite is not.
    #[error("vehicle.{field} = {value} must be a finite number > 0")]
    NotPositive {
        /// The [`VehicleParams`] field, as its scenario key names it
        /// (`collision_half_extents_m[2]` for one component).
        field: &'static str,
        /// The value it was given, in the field's own unit.
        value: f64,
    },
    /// A parameter that may be zero, but not negative or infinite, is.
    #[error("vehicle.{field} = {value} must be a finite number >= 0")]
    Negative {
        /// The [`VehicleParams`] field, as its scenario key names it.
        field: &'static str,
        /// The value it was given, in the field's own unit.
        value: f64,
    },
    /// The speed limits are inverted or cannot lift the vehicle.
    #[error(
        "vehicle rotor speeds [{min}, {max}] rad/s cannot hover: hovering needs {hover:.1} rad/s per rotor"
    )]
    CannotHover {
        /// The lowest rotor speed allowed, rad/s.
        min: f64,
        /// The highest rotor speed allowed, rad/s.
        max: f64,
        /// The rotor speed at which four rotors carry the vehicle's weight,
        /// rad/s; it must lie strictly between `min` and `max`.
        hover: f64,
    },
}

impl VehicleParams {
    /// Checks that the parameters describe a vehicle that can fly.
    pub fn validate(&self, gravity_m_s2: f64) -> Result<(), VehicleError> {
        let positive = [
            ("mass_kg", self.mass_kg),
            ("inertia_kg_m2[0]", self.inertia_kg_m2[0]),
            ("inertia_kg_m2[1]", self.inertia_kg_m2[1]),
            ("inertia_kg_m2[2]", self.inertia_kg_m2[2]),
            ("arm_length_m", self.arm_length_m),
            ("thrust_coefficient", self.thrust_coefficient),
            ("moment_coefficient_m", self.moment_coefficient_m),
            ("motor_time_constant_up_s", self.motor_time_constant_up_s),
            (
                "motor_time_constant_down_s",
                self.motor_time_constant_down_s,
            ),
            ("rotor_speed_max_rad_s", self.rotor_speed_max_rad_s),
            (
                "collision_half_extents_m[0]",
                self.collision_half_extents_m[0],
            ),
            (
                "collision_half_extents_m[1]",
                self.collision_half_extents_m[1],
            ),
            (
                "collision_half_extents_m[2]",
                self.collision_half_extents_m[2],
            ),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(VehicleError::NotPositive { field, value });
            }
        }
        if !(self.rotor_drag_coefficient.is_finite() && self.rotor_drag_coefficient >= 0.0) {
            return Err(VehicleError::Negative {
                field: "rotor_drag_coefficient",
                value: self.rotor_drag_coefficient,
            });
        }
        let hover = self.hover_rotor_speed_rad_s(gravity_m_s2);
        let (min, max) = (self.rotor_speed_min_rad_s, self.rotor_speed_max_rad_s);
        if !(min.is_finite() && min >= 0.0 && min < hover && hover < max) {
            return Err(VehicleError::CannotHover { min, max, hover });
        }
        Ok(())
    }

    /// Rotor speed at which four rotors carry the vehicle's weight, rad/s.
    pub fn hover_rotor_speed_rad_s(&self, gravity_m_s2: f64) -> f64 {
        (self.mass_kg * gravity_m_s2 / (4.0 * self.thrust_coefficient)).sqrt()
    }

    /// Radius of the sphere around the centre of mass that holds the whole
    /// collision box, m; used to keep trajectories clear of obstacles.
    pub fn bounding_radius_m(&self) -> f64 {
        Vector3::from(self.collision_half_extents_m).norm()
    }

    /// Radius of the vehicle's collision box seen from above, m.
    pub fn horizontal_radius_m(&self) -> f64 {
        self.collision_half_extents_m[0].hypot(self.collision_half_extents_m[1])
    }

    /// Half the height of the vehicle's collision box, m.
    pub fn half_height_m(&self) -> f64 {
        self.collision_half_extents_m[2]
    }

    /// Diagonal inertia tensor, kg m^2.
    pub fn inertia(&self) -> Vector3<f64> {
        Vector3::from(self.inertia_kg_m2)
    }

    /// Collective thrust (N, along body z) and body torque (N m) produced by
    /// the four rotors at the given speeds (rad/s).
    pub fn wrench_from_rotor_speeds(
        &self,
        rotor_speeds_rad_s: &Vector4<f64>,
    ) -> (f64, Vector3<f64>) {
        let thrust = rotor_speeds_rad_s.map(|w| self.thrust_coefficient * w * w);
        let l = self.arm_length_m;
        let torque = Vector3::new(
            l * (thrust[1] - thrust[3]),
            l * (thrust[2] - thrust[0]),
            self.moment_coefficient_m * (0..4).map(|i| YAW_SIGN[i] * thrust[i]).sum::<f64>(),
        );
        (thrust.sum(), torque)
    }

    /// The mixer: rotor speed commands (rad/s) for the collective thrust (N)
    /// and body torque (N m) asked for. When the rotors cannot produce it
    /// all, roll and pitch come first, then collective thrust, then yaw (the
    /// priorities of PX4's mixer): roll/pitch differences are scaled to fit
    /// the thrust range, the collective is shifted as little as possible to
    /// fit them, and the yaw differences are scaled to what room is left.
    pub fn rotor_speeds_for_wrench(
        &self,
        thrust_n: f64,
        torque_body: &Vector3<f64>,
    ) -> Vector4<f64> {
        let l = self.arm_length_m;
        let t_min = self.thrust_coefficient * self.rotor_speed_min_rad_s.powi(2);
        let t_max = self.thrust_coefficient * self.rotor_speed_max_rad_s.powi(2);
        let mut roll_pitch = Vector4::new(
            -torque_body.y / (2.0 * l),
            torque_body.x / (2.0 * l),
            torque_body.y / (2.0 * l),
            -torque_body.x / (2.0 * l),
        );
        let yaw = Vector4::from(YAW_SIGN) * (torque_body.z / (4.0 * self.moment_coefficient_m));

        let spread = roll_pitch.max() - roll_pitch.min();
        if spread > t_max - t_min {
            roll_pitch *= (t_max - t_min) / spread;
        }
        let lowest_collective = t_min - roll_pitch.min();
        let highest_collective = t_max - roll_pitch.max();
        let collective =
            (thrust_n / 4.0).clamp(lowest_collective, highest_collective.max(lowest_collective));
        let base = roll_pitch.add_scalar(collective);

        let mut yaw_scale = 1.0f64;
        for i in 0..4 {
            if yaw[i] > 0.0 {
                yaw_scale = yaw_scale.min((t_max - base[i]) / yaw[i]);
            } else if yaw[i] < 0.0 {
                yaw_scale = yaw_scale.min((t_min - base[i]) / yaw[i]);
            }
        }
        let per_rotor = base + yaw * yaw_scale.max(0.0);
        let (w_min, w_max) = (self.rotor_speed_min_rad_s, self.rotor_speed_max_rad_s);
        per_rotor.map(|t| {
            (t.max(0.0) / self.thrust_coefficient)
                .sqrt()
                .clamp(w_min, w_max)
        })
    }

    /// Rotor drag force in the body frame (N) at the given body-frame
    /// velocity (m/s) and rotor speeds (rad/s).
    pub fn rotor_drag_body(
        &self,
        velocity_body: &Vector3<f64>,
        rotor_speeds_rad_s: &Vector4<f64>,
    ) -> Vector3<f64> {
        let v_perp = Vector3::new(velocity_body.x, velocity_body.y, 0.0);
        let total_speed: f64 = rotor_speeds_rad_s.iter().map(|w| w.abs()).sum();
        -self.rotor_drag_coefficient * total_speed * v_perp
    }
}

/// The four motors with their first-order lag.
#[derive(Debug, Clone, PartialEq)]
pub struct Motors {
    /// Current rotor speeds, rad/s.
    pub speeds_rad_s: Vector4<f64>,
}

impl Motors {
    /// Advances the motors by `dt_s` towards the commanded speeds (rad/s),
    /// integrating the first-order lag exactly over the step, with the
    /// speed-up or slow-down time constant as the command asks.
    pub fn step(&mut self, params: &VehicleParams, command_rad_s: &Vector4<f64>, dt_s: f64) {
        for i in 0..4 {
            let target =
                command_rad_s[i].clamp(params.rotor_speed_min_rad_s, params.rotor_speed_max_rad_s);
            let tau = if target > self.speeds_rad_s[i] {
                params.motor_time_constant_up_s
            } else {
                params.motor_time_constant_down_s
            };
            let alpha = 1.0 - (-dt_s / tau).exp();
            self.speeds_rad_s[i] += alpha * (target - self.speeds_rad_s[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixer_inverts_the_rotor_wrench() {
        let params = VehicleParams::default();
        let hover = params.hover_rotor_speed_rad_s(9.81);
        let speeds = Vector4::new(hover * 1.02, hover * 0.97, hover * 1.05, hover * 0.99);
        let (thrust, torque) = params.wrench_from_rotor_speeds(&speeds);
        let back = params.rotor_speeds_for_wrench(thrust, &torque);
        assert!((back - speeds).amax() < 1e-9, "{back} vs {speeds}");
    }

    #[test]
    fn saturated_mixer_keeps_roll_and_pitch_and_gives_up_yaw_first() {
        let params = VehicleParams::default();
        let weight = params.mass_kg * 9.81;
        let roll_pitch = Vector3::new(0.2, -0.1, 0.0);
        let asked = Vector3::new(roll_pitch.x, roll_pitch.y, 0.5);
        let speeds = params.rotor_speeds_for_wrench(weight, &asked);
        let (thrust, torque) = params.wrench_from_rotor_speeds(&speeds);
        assert!(
            (torque.xy() - roll_pitch.xy()).norm() < 1e-9,
            "roll/pitch lost: {torque}"
        );
        assert!((thrust - weight).abs() < 1e-9, "collective lost: {thrust}");
        assert!(
            torque.z > 0.0 && torque.z < 0.5,
            "yaw should be partly given up: {}",
            torque.z
        );
        assert!(
            speeds
                .iter()
                .all(|w| *w >= params.rotor_speed_min_rad_s && *w <= params.rotor_speed_max_rad_s)
        );
    }

    #[test]
    fn hover_speed_carries_the_weight() {
        let params = VehicleParams::default();
        let w = params.hover_rotor_speed_rad_s(9.81);
        let (thrust, torque) = params.wrench_from_rotor_speeds(&Vector4::repeat(w));
        assert!((thrust - params.mass_kg * 9.81).abs() < 1e-12);
        assert!(torque.norm() < 1e-12);
        params.validate(9.81).unwrap();
    }

    #[test]
    fn motor_lag_reaches_63_percent_after_one_time_constant() {
        let params = VehicleParams::default();
        let mut motors = Motors {
            speeds_rad_s: Vector4::repeat(400.0),
        };
        let dt = params.motor_time_constant_up_s / 100.0;
        for _ in 0..100 {
            motors.step(&params, &Vector4::repeat(500.0), dt);
        }
        let fraction = (motors.speeds_rad_s[0] - 400.0) / 100.0;
        assert!(
            (fraction - (1.0 - (-1.0f64).exp())).abs() < 1e-9,
            "{fraction}"
        );
    }

    #[test]
    fn invalid_parameters_name_the_field() {
        let params = VehicleParams {
            mass_kg: -1.0,
            ..VehicleParams::default()
        };
        assert_eq!(
            params.validate(9.81).unwrap_err().to_string(),
            "vehicle.mass_kg = -1 must be a finite number > 0"
        );
        let params = VehicleParams {
            rotor_speed_max_rad_s: 300.0,
            ..VehicleParams::default()
        };
        assert!(matches!(
            params.validate(9.81),
            Err(VehicleError::CannotHover { .. })
        ));
    }

    #[test]
    fn rotor_drag_may_be_zero_but_not_negative() {
        let drag = |rotor_drag_coefficient| VehicleParams {
            rotor_drag_coefficient,
            ..VehicleParams::default()
        };
        assert_eq!(drag(0.0).validate(9.81), Ok(()));
        assert_eq!(
            drag(-1e-5).validate(9.81).unwrap_err().to_string(),
            "vehicle.rotor_drag_coefficient = -0.00001 must be a finite number >= 0"
        );
    }
}
