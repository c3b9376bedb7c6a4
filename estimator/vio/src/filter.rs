//! The error-state extended Kalman filter of the VIO, with one stochastic
//! clone (Roumeliotis and Burdick 2002): the IMU propagates the state; the
//! stereo landmarks triangulated at the previous frame, seen again at the
//! current one, update the current pose against the cloned previous pose.
//!
//! Nominal state: `world_from_imu` (position p, rotation R), velocity v
//! (world), gyro bias b_g and accelerometer bias b_a (IMU frame), and the
//! clone: the IMU pose at the previous camera frame.
//!
//! Error state, 21-dimensional, in this order: `dp` (0..3, world, m), `dv`
//! (3..6, world, m/s), `dtheta` (6..9, world, rad), `db_g` (9..12), `db_a`
//! (12..15), the clone's `dp_c` (15..18) and `dtheta_c` (18..21). Rotation
//! errors are global (left) perturbations, `R = exp(dtheta) R_hat`,
//! positions additive, `p = p_hat + dp`: the convention that makes the
//! pose covariance convert directly into the MUSE paper's error
//! (see [`pose_covariance_left`]).
//!
//! Visual updates stack the reprojection residuals of every landmark
//! (normalised image coordinates, each whitened by its own covariance,
//! which includes the landmark's triangulation uncertainty) and compress
//! them by QR to at most 21 rows before the Kalman update (Mourikis and
//! Roumeliotis 2007, Sec. III-E), so a frame costs the same with 20 or 200
//! landmarks.

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, SMatrix, SVector, Vector2, Vector3};

use muse_core::data::{ImuNoise, ImuSample};
use muse_core::inertial::{NavState, propagate};
use muse_core::lie::{SE3, so3};

/// Dimension of the error state.
pub const ERROR_DIM: usize = 21;

/// Square matrix over the error state.
pub type Covariance = SMatrix<f64, ERROR_DIM, ERROR_DIM>;

const P: usize = 0;
const V: usize = 3;
const THETA: usize = 6;
const BG: usize = 9;
const BA: usize = 12;
const CLONE_P: usize = 15;
const CLONE_THETA: usize = 18;

/// Initial uncertainty of the filter (standard deviations).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialSigmas {
    /// Roll and pitch, rad (yaw and position define the world frame: 0).
    pub tilt_rad: f64,
    /// Velocity, m/s.
    pub velocity_m_s: f64,
    /// Gyro bias, rad/s.
    pub gyro_bias_rad_s: f64,
    /// Accelerometer bias, m/s^2.
    pub accel_bias_m_s2: f64,
}

/// The estimate and its uncertainty.
#[derive(Debug, Clone)]
pub struct Filter {
    /// IMU pose, velocity (and, through `nav`, nothing else).
    pub nav: NavState,
    /// Gyro bias, rad/s, IMU frame.
    pub gyro_bias: Vector3<f64>,
    /// Accelerometer bias, m/s^2, IMU frame.
    pub accel_bias: Vector3<f64>,
    /// The IMU pose at the previous camera frame.
    pub clone: SE3,
    /// Covariance of the error state.
    pub covariance: Covariance,
    noise: ImuNoise,
}

/// One landmark seen at the cloned frame and again now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkObservation {
    /// The landmark in the left camera frame of the cloned frame, m.
    pub point_in_previous_camera: Vector3<f64>,
    /// Covariance of that point, m^2.
    pub point_covariance: Matrix3<f64>,
    /// Where the left camera sees it now, normalised image coordinates.
    pub normalised_now: Vector2<f64>,
}

impl Filter {
    /// A filter at `nav` with zero biases and the given uncertainty; the
    /// clone starts at the same pose.
    pub fn new(nav: NavState, noise: ImuNoise, sigmas: &InitialSigmas) -> Self {
        let mut covariance = Covariance::zeros();
        let set = |c: &mut Covariance, at: usize, sigma: f64| {
            for i in 0..3 {
                c[(at + i, at + i)] = sigma * sigma;
            }
        };
        set(&mut covariance, V, sigmas.velocity_m_s);
        set(&mut covariance, BG, sigmas.gyro_bias_rad_s);
        set(&mut covariance, BA, sigmas.accel_bias_m_s2);
        // Tilt about the world's horizontal axes only: yaw defines the frame.
        covariance[(THETA, THETA)] = sigmas.tilt_rad.powi(2);
        covariance[(THETA + 1, THETA + 1)] = sigmas.tilt_rad.powi(2);
        let mut filter = Self {
            clone: nav.world_from_imu,
            nav,
            gyro_bias: Vector3::zeros(),
            accel_bias: Vector3::zeros(),
            covariance,
            noise,
        };
        filter.clone_current_pose();
        filter
    }

    fn corrected(&self, sample: &ImuSample) -> ImuSample {
        ImuSample {
            timestamp_ns: sample.timestamp_ns,
            gyro: sample.gyro - self.gyro_bias,
            accel: sample.accel - self.accel_bias,
        }
    }

    /// Propagates from `from` (the time the state is valid) to `to` with
    /// the two raw IMU samples, and grows the covariance by the Kalibr
    /// noise model over the interval.
    pub fn propagate(&mut self, from: &ImuSample, to: &ImuSample) {
        let dt = (to.timestamp_ns - from.timestamp_ns) as f64 * 1e-9;
        if dt <= 0.0 {
            return;
        }
        let (a, b) = (self.corrected(from), self.corrected(to));
        let rotation = self
            .nav
            .world_from_imu
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let specific_force_world = rotation * (0.5 * (a.accel + b.accel));
        let f_hat = so3::hat(&specific_force_world);

        let mut f = Covariance::identity();
        let eye = Matrix3::identity();
        f.fixed_view_mut::<3, 3>(P, V).copy_from(&(eye * dt));
        f.fixed_view_mut::<3, 3>(P, THETA)
            .copy_from(&(-0.5 * dt * dt * f_hat));
        f.fixed_view_mut::<3, 3>(P, BA)
            .copy_from(&(-0.5 * dt * dt * rotation));
        f.fixed_view_mut::<3, 3>(V, THETA).copy_from(&(-dt * f_hat));
        f.fixed_view_mut::<3, 3>(V, BA).copy_from(&(-dt * rotation));
        f.fixed_view_mut::<3, 3>(THETA, BG)
            .copy_from(&(-dt * rotation));

        let mut q = Covariance::zeros();
        let sa2 = self.noise.accel_noise_density.powi(2);
        let sg2 = self.noise.gyro_noise_density.powi(2);
        let (wa2, wg2) = (
            self.noise.accel_random_walk.powi(2),
            self.noise.gyro_random_walk.powi(2),
        );
        for i in 0..3 {
            q[(P + i, P + i)] = sa2 * dt.powi(3) / 3.0;
            q[(P + i, V + i)] = sa2 * dt * dt / 2.0;
            q[(V + i, P + i)] = sa2 * dt * dt / 2.0;
            q[(V + i, V + i)] = sa2 * dt;
            q[(THETA + i, THETA + i)] = sg2 * dt;
            q[(BG + i, BG + i)] = wg2 * dt;
            q[(BA + i, BA + i)] = wa2 * dt;
        }
        self.covariance = f * self.covariance * f.transpose() + q;
        self.nav = propagate(&self.nav, &a, &b);
    }

    /// Grows the covariance for motion the IMU did not measure over `dt`
    /// seconds (a dropout bridged by interpolated samples): an unknown
    /// acceleration of `accel_sigma` (m/s^2) and angular rate of
    /// `rate_sigma` (rad/s), constant across the interval.
    pub fn add_unmeasured_motion(&mut self, dt: f64, accel_sigma: f64, rate_sigma: f64) {
        let (sv, sp, st) = (
            accel_sigma * dt,
            0.5 * accel_sigma * dt * dt,
            rate_sigma * dt,
        );
        for i in 0..3 {
            self.covariance[(P + i, P + i)] += sp * sp;
            self.covariance[(P + i, V + i)] += sp * sv;
            self.covariance[(V + i, P + i)] += sp * sv;
            self.covariance[(V + i, V + i)] += sv * sv;
            self.covariance[(THETA + i, THETA + i)] += st * st;
        }
    }

    /// Makes the current IMU pose the clone (after a camera frame), with
    /// the clone's error rows and columns copied from the current pose's.
    pub fn clone_current_pose(&mut self) {
        self.clone = self.nav.world_from_imu;
        let mut j = SMatrix::<f64, ERROR_DIM, ERROR_DIM>::identity();
        for i in 0..6 {
            j.row_mut(CLONE_P + i).fill(0.0);
        }
        for i in 0..3 {
            j[(CLONE_P + i, P + i)] = 1.0;
            j[(CLONE_THETA + i, THETA + i)] = 1.0;
        }
        self.covariance = j * self.covariance * j.transpose();
    }

    /// The landmark's predicted normalised coordinates now and the
    /// Jacobians of the residual: with respect to the error state, and with
    /// respect to the landmark's position in the previous camera.
    fn predict(
        &self,
        camera_from_imu: &SE3,
        landmark: &LandmarkObservation,
    ) -> Option<(Vector2<f64>, SMatrix<f64, 2, ERROR_DIM>, Matrix2<f64>)> {
        let imu_from_camera = camera_from_imu.inverse();
        let (r_ci, r_ic) = (
            camera_from_imu.rotation.to_rotation_matrix().into_inner(),
            imu_from_camera.rotation.to_rotation_matrix().into_inner(),
        );
        let r_now = self
            .nav
            .world_from_imu
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let r_prev = self.clone.rotation.to_rotation_matrix().into_inner();
        let (p_now, p_prev) = (
            self.nav.world_from_imu.translation.vector,
            self.clone.translation.vector,
        );

        let in_previous_imu =
            imu_from_camera * nalgebra::Point3::from(landmark.point_in_previous_camera);
        let offset_prev = r_prev * in_previous_imu.coords;
        let in_world = offset_prev + p_prev;
        let in_imu_now = r_now.transpose() * (in_world - p_now);
        let in_camera = (camera_from_imu * nalgebra::Point3::from(in_imu_now)).coords;
        if in_camera.z < 0.05 {
            return None;
        }
        let z = in_camera.z;
        let projected = Vector2::new(in_camera.x / z, in_camera.y / z);
        let j_pi = nalgebra::Matrix2x3::new(
            1.0 / z,
            0.0,
            -in_camera.x / (z * z),
            0.0,
            1.0 / z,
            -in_camera.y / (z * z),
        );
        let a = r_ci * r_now.transpose();
        let mut h = SMatrix::<f64, 2, ERROR_DIM>::zeros();
        h.fixed_view_mut::<2, 3>(0, P).copy_from(&(j_pi * (-a)));
        h.fixed_view_mut::<2, 3>(0, THETA)
            .copy_from(&(j_pi * a * so3::hat(&(in_world - p_now))));
        h.fixed_view_mut::<2, 3>(0, CLONE_P).copy_from(&(j_pi * a));
        h.fixed_view_mut::<2, 3>(0, CLONE_THETA)
            .copy_from(&(j_pi * a * (-so3::hat(&offset_prev))));
        let now_from_previous_camera = a * r_prev * r_ic;
        let j_point = j_pi * now_from_previous_camera;
        let point_noise = j_point * landmark.point_covariance * j_point.transpose();
        Some((projected, h, point_noise))
    }

    /// The visual update: each landmark triangulated at the cloned frame and
    /// seen now in the left camera (normalised coordinates with isotropic
    /// noise `sigma_normalised`). Landmarks failing the chi-square gate at
    /// `gate` (2 DoF) are left out. Returns how many landmarks were used: 0
    /// when fewer than three passed, and no update was made.
    pub fn update(
        &mut self,
        camera_from_imu: &SE3,
        landmarks: &[LandmarkObservation],
        sigma_normalised: f64,
        gate: f64,
    ) -> usize {
        let mut rows: Vec<(Vector2<f64>, SMatrix<f64, 2, ERROR_DIM>)> =
            Vec::with_capacity(landmarks.len());
        let pixel_noise = Matrix2::identity() * sigma_normalised.powi(2);
        for landmark in landmarks {
            let Some((predicted, h, point_noise)) = self.predict(camera_from_imu, landmark) else {
                continue;
            };
            let residual = landmark.normalised_now - predicted;
            let noise = pixel_noise + point_noise;
            let innovation = h * self.covariance * h.transpose() + noise;
            let Some(innovation_chol) = innovation.cholesky() else {
                continue;
            };
            if residual.dot(&innovation_chol.solve(&residual)) > gate {
                continue;
            }
            // Whiten by the landmark's own noise: L^-1 r and L^-1 H.
            let Some(noise_chol) = noise.cholesky() else {
                continue;
            };
            let l = noise_chol.l();
            let (Some(r), Some(hw)) = (
                l.solve_lower_triangular(&residual),
                l.solve_lower_triangular(&h),
            ) else {
                continue;
            };
            rows.push((r, hw));
        }
        if rows.len() < 3 {
            return 0;
        }
        let m = 2 * rows.len();
        let mut h = DMatrix::<f64>::zeros(m, ERROR_DIM);
        let mut r = DVector::<f64>::zeros(m);
        for (i, (ri, hi)) in rows.iter().enumerate() {
            h.view_mut((2 * i, 0), (2, ERROR_DIM)).copy_from(hi);
            r.rows_mut(2 * i, 2).copy_from(ri);
        }
        // Compress: H = Q R, so the stacked measurement carries the same
        // information as R dx = Q^T r with unit noise.
        let (h_small, r_small) = if m > ERROR_DIM {
            let qr = h.qr();
            let mut qt_r = r.clone();
            qr.q_tr_mul(&mut qt_r);
            (qr.r(), qt_r.rows(0, ERROR_DIM).into_owned())
        } else {
            (h, r)
        };
        let k_rows = h_small.nrows();
        let p = DMatrix::from_iterator(ERROR_DIM, ERROR_DIM, self.covariance.iter().copied());
        let s = &h_small * &p * h_small.transpose() + DMatrix::<f64>::identity(k_rows, k_rows);
        let Some(s_chol) = s.cholesky() else {
            return 0;
        };
        let pht = &p * h_small.transpose();
        let gain = s_chol.solve(&pht.transpose()).transpose();
        let correction = &gain * &r_small;
        let i_kh = DMatrix::<f64>::identity(ERROR_DIM, ERROR_DIM) - &gain * &h_small;
        let updated = &i_kh * &p * i_kh.transpose() + &gain * gain.transpose();
        self.covariance = Covariance::from_iterator(updated.iter().copied());
        self.covariance = 0.5 * (self.covariance + self.covariance.transpose());
        let dx = SVector::<f64, ERROR_DIM>::from_iterator(correction.iter().copied());
        self.inject(&dx);
        rows.len()
    }

    /// Adds an error-state correction to the nominal state.
    fn inject(&mut self, dx: &SVector<f64, ERROR_DIM>) {
        let dp = dx.fixed_rows::<3>(P).into_owned();
        let dtheta = dx.fixed_rows::<3>(THETA).into_owned();
        let pose = &mut self.nav.world_from_imu;
        pose.translation.vector += dp;
        pose.rotation = so3::exp(&dtheta) * pose.rotation;
        self.nav.velocity_world += dx.fixed_rows::<3>(V);
        self.gyro_bias += dx.fixed_rows::<3>(BG);
        self.accel_bias += dx.fixed_rows::<3>(BA);
        self.clone.translation.vector += dx.fixed_rows::<3>(CLONE_P);
        self.clone.rotation =
            so3::exp(&dx.fixed_rows::<3>(CLONE_THETA).into_owned()) * self.clone.rotation;
    }

    /// Whether the state and covariance are finite: a check against a
    /// diverged filter.
    pub fn is_finite(&self) -> bool {
        self.covariance.iter().all(|v| v.is_finite())
            && self
                .nav
                .world_from_imu
                .translation
                .vector
                .iter()
                .all(|v| v.is_finite())
            && self.nav.velocity_world.iter().all(|v| v.is_finite())
            && self
                .nav
                .world_from_imu
                .rotation
                .coords
                .iter()
                .all(|v| v.is_finite())
    }
}

/// The covariance of the pose error in the MUSE paper's convention from
/// the filter's: `T_err = T_true * T_hat^-1 = exp(xi)`, `xi = [rho; phi]`.
///
/// With the filter's global rotation error `R = exp(dtheta) R_hat` and
/// additive position error `p = p_hat + dp`, to first order
/// `phi = dtheta` and `rho = p - exp(dtheta) p_hat = dp + p_hat^ dtheta`,
/// so `Sigma_xi = G Sigma_(dp, dtheta) G^T` with `G = [[I, p_hat^], [0, I]]`.
/// The same `xi` holds for any frame rigidly attached to the IMU (the body):
/// right-multiplying both poses by a constant leaves `T_err` unchanged.
pub fn pose_covariance_left(
    covariance: &Covariance,
    position: &Vector3<f64>,
) -> nalgebra::Matrix6<f64> {
    let mut pose = nalgebra::Matrix6::zeros();
    for (i, bi) in [P, THETA].into_iter().enumerate() {
        for (j, bj) in [P, THETA].into_iter().enumerate() {
            pose.fixed_view_mut::<3, 3>(3 * i, 3 * j)
                .copy_from(&covariance.fixed_view::<3, 3>(bi, bj));
        }
    }
    let mut g = nalgebra::Matrix6::identity();
    g.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&so3::hat(position));
    g * pose * g.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use muse_core::inertial::GRAVITY_M_S2;
    use muse_core::lie::SO3;

    fn level(position: Vector3<f64>) -> NavState {
        NavState {
            world_from_imu: SE3::from_parts(position.into(), SO3::identity()),
            velocity_world: Vector3::zeros(),
        }
    }

    fn sigmas() -> InitialSigmas {
        InitialSigmas {
            tilt_rad: 0.01,
            velocity_m_s: 0.1,
            gyro_bias_rad_s: 0.01,
            accel_bias_m_s2: 0.1,
        }
    }

    fn at_rest(t: i64) -> ImuSample {
        ImuSample {
            timestamp_ns: t,
            gyro: Vector3::zeros(),
            accel: Vector3::new(0.0, 0.0, GRAVITY_M_S2),
        }
    }

    #[test]
    fn propagation_at_rest_keeps_the_state_and_grows_position_uncertainty() {
        let mut filter = Filter::new(level(Vector3::zeros()), ImuNoise::default(), &sigmas());
        let before = filter.covariance[(P, P)];
        for k in 0..200 {
            filter.propagate(&at_rest(k * 5_000_000), &at_rest((k + 1) * 5_000_000));
        }
        assert!(filter.nav.world_from_imu.translation.vector.norm() < 1e-12);
        assert!(
            filter.covariance[(P, P)] > before + 1e-4,
            "velocity uncertainty integrates into position"
        );
        assert!(filter.covariance.iter().all(|v| v.is_finite()));
        let symmetric = (filter.covariance - filter.covariance.transpose()).amax();
        assert!(symmetric < 1e-15);
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let mut filter = Filter::new(
            level(Vector3::new(0.3, -0.2, 1.0)),
            ImuNoise::default(),
            &sigmas(),
        );
        filter.nav.world_from_imu = SE3::from_parts(
            Vector3::new(0.4, -0.1, 1.1).into(),
            so3::exp(&Vector3::new(0.05, -0.02, 0.3)),
        );
        filter.clone = SE3::from_parts(
            Vector3::new(0.3, -0.2, 1.0).into(),
            so3::exp(&Vector3::new(0.02, 0.01, 0.25)),
        );
        let camera_from_imu = SE3::from_parts(
            Vector3::new(0.0, 0.05, -0.08).into(),
            so3::exp(&Vector3::new(1.2, -1.2, 1.2)),
        );
        let landmark = LandmarkObservation {
            point_in_previous_camera: Vector3::new(0.3, -0.2, 2.5),
            point_covariance: Matrix3::identity() * 1e-4,
            normalised_now: Vector2::zeros(),
        };
        let (base, h, _) = filter.predict(&camera_from_imu, &landmark).unwrap();
        let eps = 1e-7;
        let mut worst = 0.0f64;
        for k in [
            P,
            P + 1,
            P + 2,
            THETA,
            THETA + 1,
            THETA + 2,
            CLONE_P,
            CLONE_P + 2,
            CLONE_THETA,
            CLONE_THETA + 1,
            CLONE_THETA + 2,
        ] {
            let mut dx = SVector::<f64, ERROR_DIM>::zeros();
            dx[k] = eps;
            let mut moved = filter.clone();
            moved.inject(&dx);
            let (shifted, _, _) = moved.predict(&camera_from_imu, &landmark).unwrap();
            // The residual is observed minus predicted: its Jacobian is -d(predicted).
            let numeric = -(shifted - base) / eps;
            let analytic = -h.column(k);
            worst = worst.max((numeric - analytic).amax());
        }
        assert!(worst < 1e-5, "{worst}");
    }

    #[test]
    fn a_visual_update_pulls_a_displaced_pose_back() {
        // The truth: the IMU moved 0.2 m along x since the clone. The filter
        // thinks it moved 0.25 m; landmarks seen from the truth correct it.
        let truth_prev = SE3::translation(0.0, 0.0, 1.0);
        let truth_now = SE3::translation(0.2, 0.0, 1.0);
        let camera_from_imu = SE3::from_parts(
            nalgebra::Translation3::identity(),
            SO3::from_euler_angles(
                -std::f64::consts::FRAC_PI_2,
                0.0,
                -std::f64::consts::FRAC_PI_2,
            )
            .inverse(),
        );
        let mut filter = Filter::new(
            NavState {
                world_from_imu: truth_prev,
                velocity_world: Vector3::zeros(),
            },
            ImuNoise::default(),
            &sigmas(),
        );
        filter
            .covariance
            .fixed_view_mut::<3, 3>(P, P)
            .copy_from(&(Matrix3::identity() * 0.01));
        filter.nav.world_from_imu = SE3::translation(0.25, 0.0, 1.0);
        let mut landmarks = Vec::new();
        for i in 0..40 {
            let point_world = nalgebra::Point3::new(
                3.0 + (i % 5) as f64 * 0.3,
                -1.0 + (i / 5) as f64 * 0.25,
                0.5 + (i % 7) as f64 * 0.2,
            );
            let prev_cam = (truth_prev * camera_from_imu.inverse()).inverse() * point_world;
            let now_cam = (truth_now * camera_from_imu.inverse()).inverse() * point_world;
            landmarks.push(LandmarkObservation {
                point_in_previous_camera: prev_cam.coords,
                point_covariance: Matrix3::identity() * 1e-6,
                normalised_now: Vector2::new(now_cam.x / now_cam.z, now_cam.y / now_cam.z),
            });
        }
        let used = filter.update(&camera_from_imu, &landmarks, 1e-3, 1e6);
        assert_eq!(used, 40);
        let error =
            (filter.nav.world_from_imu.translation.vector - truth_now.translation.vector).norm();
        assert!(error < 0.01, "position error after update {error}");
    }

    #[test]
    fn the_muse_covariance_adds_the_lever_of_the_position() {
        let mut c = Covariance::zeros();
        c[(THETA + 2, THETA + 2)] = 1e-4;
        let sigma = pose_covariance_left(&c, &Vector3::new(2.0, 0.0, 0.0));
        // A yaw error with the position known exactly: in the left error a
        // rotation about the world origin moves the pose, so the known
        // position 2 m out along x reads as rho_y = -2 phi_z.
        assert!((sigma[(1, 1)] - 4e-4).abs() < 1e-15, "{sigma}");
        assert!((sigma[(5, 5)] - 1e-4).abs() < 1e-15);
        assert!((sigma[(1, 5)] + 2e-4).abs() < 1e-15);
    }
}
