//! Geometric tracking control on SE(3), after T. Lee, M. Leok and
//! N. H. McClamroch, "Geometric tracking control of a quadrotor UAV on
//! SE(3)", CDC 2010, with differential-flatness feed-forward (Mellinger and
//! Kumar 2011) and rotor-drag compensation (Faessler et al. 2018).
//!
//! Lee's paper is z-down; here the world is z-up, so thrust pushes along
//! body +z against gravity along world -z. The commanded attitude `R_c` has
//! `b3_c` along the desired thrust vector and `b1_c` as close as possible to
//! the reference heading. Its angular velocity and acceleration
//! (`Omega_c`, `dOmega_c`) come from jets over the reference jerk, snap and
//! yaw derivatives, treating the feedback part of the thrust vector as
//! constant over the instant.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use super::jet::{Jet, JetVec3, body_rates};
use crate::dynamics::GRAVITY_M_S2;
use crate::dynamics::vehicle::VehicleParams;
use crate::dynamics::world::BodyState;
use crate::trajectory::FlatState;
use muse_core::lie::SE3;

/// Controller gains as closed-loop bandwidths; the gain matrices follow from
/// the vehicle's mass and inertia (`k_x = m w^2`, `k_v = 2 zeta m w`,
/// `k_R = J w^2`, `k_Omega = 2 zeta J w`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerGains {
    /// Position loop natural frequency, rad/s.
    pub position_bandwidth_rad_s: f64,
    /// Roll and pitch attitude loop natural frequency, rad/s.
    pub attitude_bandwidth_rad_s: f64,
    /// Yaw loop natural frequency, rad/s.
    pub yaw_bandwidth_rad_s: f64,
    /// Damping ratio of every loop.
    pub damping_ratio: f64,
}

impl Default for ControllerGains {
    fn default() -> Self {
        Self {
            position_bandwidth_rad_s: 5.0,
            attitude_bandwidth_rad_s: 25.0,
            yaw_bandwidth_rad_s: 10.0,
            damping_ratio: 0.9,
        }
    }
}

/// One controller output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Collective thrust, N.
    pub thrust_n: f64,
    /// Body torque, N m.
    pub torque_body: Vector3<f64>,
    /// Rotor speed commands from the mixer, rad/s.
    pub rotor_speed_commands_rad_s: Vector4<f64>,
}

/// The commanded attitude for a thrust vector and heading, with its body
/// angular velocity and acceleration.
struct AttitudeCommand {
    rotation: Matrix3<f64>,
    angular_velocity: Vector3<f64>,
    angular_acceleration: Vector3<f64>,
}

/// Lee et al.'s controller for one vehicle.
#[derive(Debug, Clone)]
pub struct GeometricController {
    params: VehicleParams,
    k_position: f64,
    k_velocity: f64,
    k_attitude: Vector3<f64>,
    k_rate: Vector3<f64>,
}

impl GeometricController {
    /// A controller for the given vehicle with the given bandwidths.
    pub fn new(params: &VehicleParams, gains: &ControllerGains) -> Self {
        let m = params.mass_kg;
        let j = params.inertia();
        let zeta = gains.damping_ratio;
        let (wp, wa, wy) = (
            gains.position_bandwidth_rad_s,
            gains.attitude_bandwidth_rad_s,
            gains.yaw_bandwidth_rad_s,
        );
        let w_att = Vector3::new(wa, wa, wy);
        Self {
            params: params.clone(),
            k_position: m * wp * wp,
            k_velocity: 2.0 * zeta * m * wp,
            k_attitude: j.component_mul(&w_att.component_mul(&w_att)),
            k_rate: 2.0 * zeta * j.component_mul(&w_att),
        }
    }

    /// The body state and rotor speeds that fly the reference exactly at
    /// this instant (no error, rotors at the feed-forward thrust): the state
    /// a flight starts in.
    pub fn feedforward_state(&self, reference: &FlatState) -> (BodyState, Vector4<f64>) {
        let thrust_vector = self.params.mass_kg * (reference.acceleration + gravity_compensation());
        let command = attitude_command(&thrust_vector, reference, self.params.mass_kg);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            command.rotation,
        ));
        let state = BodyState {
            world_from_body: SE3::from_parts(reference.position.into(), rotation),
            velocity_world: reference.velocity,
            angular_velocity_body: command.angular_velocity,
        };
        let j = self.params.inertia();
        let w = command.angular_velocity;
        let torque = j.component_mul(&command.angular_acceleration) + w.cross(&j.component_mul(&w));
        let speeds = self
            .params
            .rotor_speeds_for_wrench(thrust_vector.norm(), &torque);
        (state, speeds)
    }

    /// One control update: thrust and torque that drive the vehicle onto the
    /// reference, mixed into rotor speed commands. `rotor_speeds_rad_s` are
    /// the current speeds, used to estimate the rotor drag to cancel.
    pub fn update(
        &self,
        state: &BodyState,
        reference: &FlatState,
        rotor_speeds_rad_s: &Vector4<f64>,
    ) -> ControlOutput {
        let m = self.params.mass_kg;
        let rotation = state
            .world_from_body
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let e_x = state.world_from_body.translation.vector - reference.position;
        let e_v = state.velocity_world - reference.velocity;
        let velocity_body = rotation.transpose() * state.velocity_world;
        let drag_world = rotation
            * self
                .params
                .rotor_drag_body(&velocity_body, rotor_speeds_rad_s);
        let thrust_vector = -self.k_position * e_x - self.k_velocity * e_v
            + m * (reference.acceleration + gravity_compensation())
            - drag_world;

        let command = attitude_command(&thrust_vector, reference, m);
        let r_c = command.rotation;
        let thrust_n = thrust_vector.dot(&(rotation * Vector3::z())).max(0.0);
        let e_r_matrix = 0.5 * (r_c.transpose() * rotation - rotation.transpose() * r_c);
        let e_r = Vector3::new(e_r_matrix[(2, 1)], e_r_matrix[(0, 2)], e_r_matrix[(1, 0)]);
        let omega = state.angular_velocity_body;
        let r_t_rc = rotation.transpose() * r_c;
        let omega_c_in_body = r_t_rc * command.angular_velocity;
        let e_omega = omega - omega_c_in_body;
        let j = self.params.inertia();
        let feedforward = omega.cross(&j.component_mul(&omega))
            - j.component_mul(
                &(omega.cross(&omega_c_in_body) - r_t_rc * command.angular_acceleration),
            );
        let torque_body = -self.k_attitude.component_mul(&e_r)
            - self.k_rate.component_mul(&e_omega)
            + feedforward;
        ControlOutput {
            thrust_n,
            torque_body,
            rotor_speed_commands_rad_s: self.params.rotor_speeds_for_wrench(thrust_n, &torque_body),
        }
    }
}

/// The thrust acceleration that cancels gravity, m/s^2 (world +z).
fn gravity_compensation() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, GRAVITY_M_S2)
}

/// Lee's commanded attitude for a thrust vector (N): `b3_c` along it, `b1_c`
/// the heading projected onto the plane normal to `b3_c`. The vector's
/// derivatives are the feed-forward ones, `m * jerk` and `m * snap`.
fn attitude_command(
    thrust_vector: &Vector3<f64>,
    reference: &FlatState,
    mass_kg: f64,
) -> AttitudeCommand {
    let thrust = JetVec3::new(
        thrust_vector,
        &(mass_kg * reference.jerk),
        &(mass_kg * reference.snap),
    );
    let yaw = Jet::new(
        reference.yaw,
        reference.yaw_rate,
        reference.yaw_acceleration,
    );
    let heading = JetVec3([yaw.cos(), yaw.sin(), Jet::constant(0.0)]);
    let b3 = thrust.normalize();
    let b2 = b3.cross(&heading).normalize();
    let b1 = b2.cross(&b3);
    let (rotation, angular_velocity, angular_acceleration) = body_rates([&b1, &b2, &b3]);
    AttitudeCommand {
        rotation,
        angular_velocity,
        angular_acceleration,
    }
}
