//! The rapier world: the arena as fixed colliders and the quadrotor as one
//! dynamic rigid body pushed by its four rotors.
//!
//! rapier's own gravity default is -Y; this world sets it to -z
//! ([`GRAVITY_M_S2`] along world -z), since the whole project is z-up.

use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector4};
use rapier3d_f64::prelude::{
    ColliderBuilder, MassProperties, PhysicsWorld, Pose, RigidBodyBuilder, RigidBodyHandle,
    Rotation, Vector as RapierVector,
};

use super::GRAVITY_M_S2;
use super::arena::Arena;
use super::vehicle::{Motors, VehicleParams};
use muse_core::lie::{SE3, so3};

/// Kinematic state of the vehicle body at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// Pose of the body frame (centre of mass, x forward, z along thrust).
    pub world_from_body: SE3,
    /// Linear velocity of the centre of mass in the world frame, m/s.
    pub velocity_world: Vector3<f64>,
    /// Angular velocity of the body in the body frame, rad/s.
    pub angular_velocity_body: Vector3<f64>,
}

/// Kinematics of the body at the start of a physics step, for sensors:
/// central differences of the poses one step before and after, so that
/// integrating them reproduces the poses the world really went through
/// (second order in the step), whatever rapier does inside a step (it splits
/// each step into substeps, applying forces and gyroscopic terms in each).
///
/// With positions `p` and rotations `R` at steps `k-1, k, k+1` and `dt` the
/// step: velocity `(p+ - p-) / 2dt`, acceleration `(p+ - 2p + p-) / dt^2`;
/// with the body-frame rotation increments `d- = log(R-^T R)` and
/// `d+ = log(R^T R+)`: angular velocity `(d- + d+) / 2dt`, angular
/// acceleration `(d+ - d-) / dt^2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepKinematics {
    /// Pose at the start of the step.
    pub world_from_body: SE3,
    /// Velocity at the start of the step, world frame, m/s.
    pub velocity_world: Vector3<f64>,
    /// Acceleration over the step, world frame, m/s^2 (gravity included, as
    /// any contact force: this is what the body really did).
    pub acceleration_world: Vector3<f64>,
    /// Angular velocity, body frame, rad/s.
    pub angular_velocity_body: Vector3<f64>,
    /// Angular acceleration, body frame, rad/s^2.
    pub angular_acceleration_body: Vector3<f64>,
}

/// The physics world of one flight.
pub struct QuadrotorWorld {
    world: PhysicsWorld,
    /// Position one step before the current one, world frame, m.
    previous_position: Vector3<f64>,
    /// Rotation increment `log(R_previous^T R_current)` of the last step,
    /// body frame, rad (kept so each step takes one logarithm, not two).
    turn_in: Vector3<f64>,
    body: RigidBodyHandle,
    motors: Motors,
    params: VehicleParams,
    dt_s: f64,
}

impl QuadrotorWorld {
    /// Builds the arena and places the vehicle in the given state with its
    /// rotors already turning at `rotor_speeds_rad_s`. `dt_s` is the physics
    /// step (1 ms at the default 1 kHz).
    pub fn new(
        arena: &Arena,
        params: VehicleParams,
        initial: &BodyState,
        rotor_speeds_rad_s: Vector4<f64>,
        dt_s: f64,
    ) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = RapierVector::new(0.0, 0.0, -GRAVITY_M_S2);
        world.integration_parameters.dt = dt_s;
        // At 1 kHz a single solver pass per step integrates free flight
        // accurately and holds a body resting on the floor; rapier's default
        // of four substeps is meant for 60 Hz games and costs 2x here.
        world.integration_parameters.num_solver_iterations = 1;
        add_room(&mut world, arena);

        let rotation = initial.world_from_body.rotation;
        let angular_velocity_world = rotation * initial.angular_velocity_body;
        let translation = initial.world_from_body.translation.vector;
        let inertia = params.inertia();
        let h = params.collision_half_extents_m;
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(
                    to_rapier(&translation),
                    to_rapier_rotation(&rotation),
                ))
                .linvel(to_rapier(&initial.velocity_world))
                .angvel(to_rapier(&angular_velocity_world))
                .additional_mass_properties(MassProperties::new(
                    RapierVector::ZERO,
                    params.mass_kg,
                    to_rapier(&inertia),
                ))
                .can_sleep(false),
        );
        world.insert_collider(
            ColliderBuilder::cuboid(h[0], h[1], h[2])
                .density(0.0)
                .friction(0.8),
            Some(body),
        );
        Self {
            world,
            previous_position: translation - initial.velocity_world * dt_s,
            turn_in: initial.angular_velocity_body * dt_s,
            body,
            motors: Motors {
                speeds_rad_s: rotor_speeds_rad_s,
            },
            params,
            dt_s,
        }
    }

    /// The physics step, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The vehicle parameters.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// Current rotor speeds, rad/s.
    pub fn rotor_speeds_rad_s(&self) -> Vector4<f64> {
        self.motors.speeds_rad_s
    }

    /// The body's current state.
    pub fn state(&self) -> BodyState {
        let rb = &self.world.bodies[self.body];
        let rotation = from_rapier_rotation(rb.rotation());
        BodyState {
            world_from_body: SE3::from_parts(from_rapier(&rb.translation()).into(), rotation),
            velocity_world: from_rapier(&rb.linvel()),
            angular_velocity_body: rotation.inverse() * from_rapier(&rb.angvel()),
        }
    }

    /// Advances one physics step: the motors move towards the commanded
    /// speeds (rad/s), the rotors' thrust, yaw torque and drag act on the
    /// body, and rapier integrates it with gravity and contacts. Returns the
    /// kinematics of the step for the sensors.
    pub fn step(&mut self, rotor_command_rad_s: &Vector4<f64>) -> StepKinematics {
        let before = self.state();
        self.motors
            .step(&self.params, rotor_command_rad_s, self.dt_s);
        let speeds = self.motors.speeds_rad_s;
        let (thrust, torque_body) = self.params.wrench_from_rotor_speeds(&speeds);
        let rotation = before.world_from_body.rotation;
        let velocity_body = rotation.inverse() * before.velocity_world;
        let force_body =
            Vector3::new(0.0, 0.0, thrust) + self.params.rotor_drag_body(&velocity_body, &speeds);

        let rb = &mut self.world.bodies[self.body];
        rb.reset_forces(true);
        rb.reset_torques(true);
        rb.add_force(to_rapier(&(rotation * force_body)), true);
        rb.add_torque(to_rapier(&(rotation * torque_body)), true);
        self.world.step();

        let (current, next) = (before.world_from_body, self.state().world_from_body);
        let dt = self.dt_s;
        let (p_prev, p, p_next) = (
            self.previous_position,
            current.translation.vector,
            next.translation.vector,
        );
        let turn_in = self.turn_in;
        let turn_out = so3::log(&(current.rotation.inverse() * next.rotation));
        self.previous_position = p;
        self.turn_in = turn_out;
        StepKinematics {
            world_from_body: current,
            velocity_world: (p_next - p_prev) / (2.0 * dt),
            acceleration_world: (p_next - 2.0 * p + p_prev) / (dt * dt),
            angular_velocity_body: (turn_in + turn_out) / (2.0 * dt),
            angular_acceleration_body: (turn_out - turn_in) / (dt * dt),
        }
    }
}

/// Floor, ceiling and walls as slabs 1 m thick outside the room, and the
/// obstacles, all on one fixed body.
fn add_room(world: &mut PhysicsWorld, arena: &Arena) {
    let [lx, ly, lz] = arena.spec.size_m;
    let (hx, hy) = (lx / 2.0, ly / 2.0);
    let thickness = 0.5;
    let room = world.insert_body(RigidBodyBuilder::fixed());
    let slabs = [
        ([hx + 1.0, hy + 1.0, thickness], [0.0, 0.0, -thickness]),
        ([hx + 1.0, hy + 1.0, thickness], [0.0, 0.0, lz + thickness]),
        ([thickness, hy + 1.0, lz], [hx + thickness, 0.0, lz / 2.0]),
        ([thickness, hy + 1.0, lz], [-hx - thickness, 0.0, lz / 2.0]),
        ([hx + 1.0, thickness, lz], [0.0, hy + thickness, lz / 2.0]),
        ([hx + 1.0, thickness, lz], [0.0, -hy - thickness, lz / 2.0]),
    ];
    for (half, center) in slabs {
        world.insert_collider(
            ColliderBuilder::cuboid(half[0], half[1], half[2])
                .translation(RapierVector::new(center[0], center[1], center[2]))
                .friction(0.8),
            Some(room),
        );
    }
    for obstacle in &arena.obstacles {
        let h = obstacle.half_extents;
        world.insert_collider(
            ColliderBuilder::cuboid(h.x, h.y, h.z).translation(to_rapier(&obstacle.center)),
            Some(room),
        );
    }
}

fn to_rapier(v: &Vector3<f64>) -> RapierVector {
    RapierVector::new(v.x, v.y, v.z)
}

fn from_rapier(v: &RapierVector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

fn to_rapier_rotation(q: &UnitQuaternion<f64>) -> Rotation {
    Rotation::from_xyzw(q.i, q.j, q.k, q.w)
}

fn from_rapier_rotation(q: &Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::new_normalize(Quaternion::new(q.w, q.x, q.y, q.z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::arena::ArenaSpec;

    fn world_with_rotors_at(speed_rad_s: f64) -> QuadrotorWorld {
        let arena = Arena::new(ArenaSpec::default()).unwrap();
        let initial = BodyState {
            world_from_body: SE3::translation(0.0, 0.0, 1.5),
            velocity_world: Vector3::zeros(),
            angular_velocity_body: Vector3::zeros(),
        };
        QuadrotorWorld::new(
            &arena,
            VehicleParams::default(),
            &initial,
            Vector4::repeat(speed_rad_s),
            1e-3,
        )
    }

    fn hover_world() -> QuadrotorWorld {
        world_with_rotors_at(VehicleParams::default().hover_rotor_speed_rad_s(GRAVITY_M_S2))
    }

    #[test]
    fn hover_thrust_holds_the_vehicle_still() {
        let mut world = hover_world();
        let hover = world.rotor_speeds_rad_s();
        for _ in 0..1000 {
            let k = world.step(&hover);
            assert!(
                k.acceleration_world.norm() < 1e-9,
                "{}",
                k.acceleration_world
            );
        }
        assert!(
            (world.state().world_from_body.translation.vector - Vector3::new(0.0, 0.0, 1.5)).norm()
                < 1e-9
        );
    }

    #[test]
    fn rotors_off_the_vehicle_falls_at_g_then_rests_on_the_floor() {
        let mut world = world_with_rotors_at(0.0);
        // The first step's kinematics lean on an extrapolated previous pose;
        // from the second on they are central differences of real poses.
        world.step(&Vector4::zeros());
        let k = world.step(&Vector4::zeros());
        assert!(
            (k.acceleration_world - Vector3::new(0.0, 0.0, -GRAVITY_M_S2)).norm() < 1e-9,
            "{}",
            k.acceleration_world
        );
        for _ in 0..3000 {
            world.step(&Vector4::zeros());
        }
        let state = world.state();
        let z = state.world_from_body.translation.z;
        let half_height = world.params().collision_half_extents_m[2];
        assert!((z - half_height).abs() < 0.01, "resting height {z}");
        assert!(state.velocity_world.norm() < 1e-3);
    }

    #[test]
    fn a_yaw_torque_spins_the_body_about_z() {
        let mut world = hover_world();
        let params = world.params().clone();
        let command = params
            .rotor_speeds_for_wrench(params.mass_kg * GRAVITY_M_S2, &Vector3::new(0.0, 0.0, 0.01));
        for _ in 0..200 {
            world.step(&command);
        }
        let w = world.state().angular_velocity_body;
        assert!(w.z > 0.05 && w.x.abs() < 1e-6 && w.y.abs() < 1e-6, "{w}");
    }
}
