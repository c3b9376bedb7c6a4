//! Visual-inertial initialisation from the first second of a flight,
//! static or moving, with no ground truth: the stereo motion of the window
//! (metric, since stereo fixes the scale) is aligned to the IMU's double
//! integral to find gravity and the initial velocity, as VINS-Mono's
//! visual-inertial alignment does (Qin et al. 2018, Sec. V-B) without the
//! scale unknown.
//!
//! In the IMU frame of the window's first frame (`imu0`), the IMU origin at
//! frame `j` is `p_j = v_0 t_j + g t_j^2 / 2 + alpha_j`, where `alpha_j` is
//! the double integral of the gyro-rotated specific force. The visual
//! positions `p_j` give a linear least-squares problem in `v_0` and `g`;
//! `|g|` is then fixed to 9.81 m/s^2 and `v_0` solved again. The world frame
//! is gravity-aligned (z up) with its origin and heading at `imu0`.

use nalgebra::{DMatrix, DVector, Vector3};

use muse_core::data::ImuSample;
use muse_core::inertial::{GRAVITY_M_S2, NavState, gravity_world, propagate};
use muse_core::lie::{SE3, SO3};

/// The initial state found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// `world_from_imu0`: rotation only, the origin is at `imu0`.
    pub world_from_imu0: SO3,
    /// IMU velocity at the first frame, world frame, m/s.
    pub velocity_world: Vector3<f64>,
    /// Gravity magnitude the free solve found, m/s^2 (9.81 when right).
    pub gravity_found_m_s2: f64,
    /// RMS of the position residuals of the fixed-gravity solve, m.
    pub residual_m: f64,
    /// Whether the visual motion was used (`false`: the static fallback).
    pub visual: bool,
}

impl Alignment {
    /// The IMU's initial state in the world frame.
    pub fn initial_state(&self) -> NavState {
        NavState {
            world_from_imu: SE3::from_parts(Vector3::zeros().into(), self.world_from_imu0),
            velocity_world: self.velocity_world,
        }
    }
}

/// Rotation taking gravity as measured in `imu0` onto the world's -z.
fn level(gravity_in_imu0: &Vector3<f64>) -> SO3 {
    SO3::rotation_between(gravity_in_imu0, &-Vector3::z()).unwrap_or_else(|| {
        // Gravity exactly along +z of the IMU: turn it over about x.
        SO3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// The static fallback: at rest the accelerometer reads minus gravity.
pub fn align_static(imu: &[ImuSample]) -> Option<Alignment> {
    if imu.is_empty() {
        return None;
    }
    let mean = imu.iter().map(|s| s.accel).sum::<Vector3<f64>>() / imu.len() as f64;
    Some(Alignment {
        world_from_imu0: level(&-mean),
        velocity_world: Vector3::zeros(),
        gravity_found_m_s2: mean.norm(),
        residual_m: 0.0,
        visual: false,
    })
}

/// Double integral of the specific force, gyro-rotated, in `imu0`
/// coordinates, at each of `times_ns` (which lie inside the samples' span).
fn preintegrate(imu: &[ImuSample], times_ns: &[i64]) -> Vec<Vector3<f64>> {
    // Integrate with zero initial state in a frame where "world" is imu0;
    // the propagation adds gravity along world -z, which is taken out.
    let mut state = NavState {
        world_from_imu: SE3::identity(),
        velocity_world: Vector3::zeros(),
    };
    let t0 = imu[0].timestamp_ns;
    let gravity_part = |t_ns: i64| 0.5 * gravity_world() * ((t_ns - t0) as f64 * 1e-9).powi(2);
    let mut out = Vec::with_capacity(times_ns.len());
    let mut next = 0;
    for pair in imu.windows(2) {
        while next < times_ns.len() && times_ns[next] <= pair[0].timestamp_ns {
            out.push(state.world_from_imu.translation.vector - gravity_part(times_ns[next]));
            next += 1;
        }
        state = propagate(&state, &pair[0], &pair[1]);
    }
    while next < times_ns.len() {
        out.push(state.world_from_imu.translation.vector - gravity_part(times_ns[next]));
        next += 1;
    }
    out
}

/// Aligns the visual trajectory `imu0_from_imu` (the IMU pose at each frame
/// of the window relative to the first, from stereo odometry, stamped) to
/// the IMU samples covering the window (the first at the first frame).
/// `None` when there are too few frames or the solution is implausible
/// (gravity off by more than 10 %).
pub fn align_visual_inertial(imu0_from_imu: &[(i64, SE3)], imu: &[ImuSample]) -> Option<Alignment> {
    // Only frames the samples cover: the double integral stops at the last.
    let last_sample_ns = imu.last()?.timestamp_ns;
    let covered = imu0_from_imu.partition_point(|(t, _)| *t <= last_sample_ns);
    let imu0_from_imu = &imu0_from_imu[..covered];
    if imu0_from_imu.len() < 5 || imu.len() < 2 {
        return None;
    }
    let t0 = imu0_from_imu[0].0;
    let times: Vec<i64> = imu0_from_imu.iter().map(|(t, _)| *t).collect();
    let alpha = preintegrate(imu, &times);
    let n = times.len();
    let mut a = DMatrix::<f64>::zeros(3 * n, 6);
    let mut b = DVector::<f64>::zeros(3 * n);
    for (j, ((t, pose), alpha_j)) in imu0_from_imu.iter().zip(&alpha).enumerate() {
        let dt = (t - t0) as f64 * 1e-9;
        for k in 0..3 {
            a[(3 * j + k, k)] = dt;
            a[(3 * j + k, 3 + k)] = 0.5 * dt * dt;
            b[3 * j + k] = pose.translation.vector[k] - alpha_j[k];
        }
    }
    let solution = a.clone().svd(true, true).solve(&b, 1e-12).ok()?;
    let gravity = Vector3::new(solution[3], solution[4], solution[5]);
    let found = gravity.norm();
    if !((0.9 * GRAVITY_M_S2)..(1.1 * GRAVITY_M_S2)).contains(&found) {
        return None;
    }
    let gravity = gravity * (GRAVITY_M_S2 / found);
    // Velocity alone, with gravity fixed.
    let mut sum_t2 = 0.0;
    let mut sum = Vector3::zeros();
    for ((t, pose), alpha_j) in imu0_from_imu.iter().zip(&alpha) {
        let dt = (t - t0) as f64 * 1e-9;
        sum_t2 += dt * dt;
        sum += dt * (pose.translation.vector - alpha_j - 0.5 * gravity * dt * dt);
    }
    let velocity = sum / sum_t2.max(1e-12);
    let residual = (imu0_from_imu
        .iter()
        .zip(&alpha)
        .map(|((t, pose), alpha_j)| {
            let dt = (t - t0) as f64 * 1e-9;
            (pose.translation.vector - alpha_j - velocity * dt - 0.5 * gravity * dt * dt)
                .norm_squared()
        })
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let world_from_imu0 = level(&gravity);
    Some(Alignment {
        world_from_imu0,
        velocity_world: world_from_imu0 * velocity,
        gravity_found_m_s2: found,
        residual_m: residual,
        visual: true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use muse_core::lie::so3;

    /// A tilted IMU accelerating along world x from 1 m/s: samples and the
    /// true IMU poses relative to the first.
    /// IMU samples, visual poses `imu0_from_imu`, the true `world_from_imu0`
    /// and the true initial velocity of a flight.
    type Flight = (Vec<ImuSample>, Vec<(i64, SE3)>, SO3, Vector3<f64>);

    fn accelerating_flight() -> Flight {
        let world_from_imu0 = so3::exp(&Vector3::new(0.1, -0.05, 0.7));
        let v0 = Vector3::new(1.0, 0.2, 0.0);
        let accel = Vector3::new(0.5, 0.0, 0.1);
        let imu: Vec<ImuSample> = (0..=200)
            .map(|k| ImuSample {
                timestamp_ns: k * 5_000_000,
                gyro: Vector3::zeros(),
                accel: world_from_imu0.inverse() * (accel - gravity_world()),
            })
            .collect();
        let poses = (0..=20)
            .map(|j| {
                let t = j as f64 * 0.05;
                let position_world = v0 * t + 0.5 * accel * t * t;
                let imu0_from_imu = SE3::from_parts(
                    (world_from_imu0.inverse() * position_world).into(),
                    SO3::identity(),
                );
                (j * 50_000_000, imu0_from_imu)
            })
            .collect();
        (imu, poses, world_from_imu0, v0)
    }

    #[test]
    fn a_moving_start_recovers_gravity_and_velocity() {
        let (imu, poses, world_from_imu0, v0) = accelerating_flight();
        let alignment = align_visual_inertial(&poses, &imu).unwrap();
        assert!(
            (alignment.gravity_found_m_s2 - GRAVITY_M_S2).abs() < 1e-6,
            "{}",
            alignment.gravity_found_m_s2
        );
        assert!(alignment.residual_m < 1e-9);
        // Heading is free; tilt and the velocity's length are not.
        let down_true = world_from_imu0.inverse() * -Vector3::z();
        let down_found = alignment.world_from_imu0.inverse() * -Vector3::z();
        assert!((down_true - down_found).norm() < 1e-9);
        assert!((alignment.velocity_world.norm() - v0.norm()).abs() < 1e-9);
        assert!((alignment.velocity_world.z - v0.z).abs() < 1e-9);
    }

    #[test]
    fn a_static_start_levels_on_the_accelerometer() {
        let tilt = so3::exp(&Vector3::new(0.2, 0.1, 0.0));
        let imu: Vec<ImuSample> = (0..=200)
            .map(|k| ImuSample {
                timestamp_ns: k * 5_000_000,
                gyro: Vector3::zeros(),
                accel: tilt.inverse() * Vector3::new(0.0, 0.0, GRAVITY_M_S2),
            })
            .collect();
        let alignment = align_static(&imu).unwrap();
        let up = alignment.world_from_imu0 * (tilt.inverse() * Vector3::z());
        assert!((up - Vector3::z()).norm() < 1e-12, "{up}");
        let poses: Vec<(i64, SE3)> = (0..=20)
            .map(|j| (j * 50_000_000, SE3::identity()))
            .collect();
        let visual = align_visual_inertial(&poses, &imu).unwrap();
        assert!(visual.velocity_world.norm() < 1e-9);
    }

    #[test]
    fn an_implausible_solution_is_refused() {
        let (imu, mut poses, _, _) = accelerating_flight();
        for (j, pose) in poses.iter_mut().enumerate() {
            pose.1.translation.vector *= 3.0 + j as f64;
        }
        assert!(align_visual_inertial(&poses, &imu).is_none());
    }
}
