//! Windows of `T` frames cut from a flight: the error MUSE learns and the
//! per-frame inputs of its three token streams.
//!
//! Both trajectories share the window's first pose (paper section III-A):
//! each is expressed in its own body frame at the window start, the
//! window's frame `s`, so that both start at the identity,
//! `T_gt'_i = T_gt_s^-1 T_gt_i` and `T_hat'_i = T_hat_s^-1 T_hat_i`, and the
//! error is `xi_i = log(T_gt'_i T_hat'_i^-1) = [rho; phi]` (m, rad), a left
//! perturbation in the window's frame, so that `T_gt'_i = exp(xi_i)
//! T_hat'_i` and a prediction corrects the VIO as `T_hat_s exp(mu_i)
//! T_hat'_i` in its world, with no ground truth needed at run time. `xi_s =
//! 0` by construction.
//!
//! The window's frame, not the world, because a VIO's systematic errors
//! live in its body frame: a rig's wrong camera-IMU calibration, or a scale
//! error, gives the same `xi` for the same motion whatever the heading and
//! place of the window start, which the network never sees. In the world
//! frame the same error turns with the heading and grows with the distance
//! from the world origin (the lever arm of a rotation error). The two are
//! related by the adjoint of the VIO's start pose, `xi_world = Ad(T_hat_s)
//! xi`, so likelihoods and NEES are the same in both.

use nalgebra::{Matrix6, Vector6};
use serde::{Deserialize, Serialize};

use crate::network::encoders::inertial::INERTIAL_FEATURE_DIM;
use crate::network::encoders::keypoint::KEYPOINT_FEATURE_DIM;
use crate::records::flight::{
    FlightRecord, FrameRecord, IMAGE_STATISTICS_DIM, IMU_CHANNELS, IMU_SAMPLES_PER_FRAME,
};
use muse_core::lie::{SE3, se3, so3};

/// Frames per window (the paper's `T = 100`; 5 s at 20 Hz).
pub const WINDOW_FRAMES: usize = 100;

/// Length of a frame's raw IMU token input: the frame's samples, flattened.
pub const IMU_FEATURE_DIM: usize = IMU_SAMPLES_PER_FRAME * IMU_CHANNELS;

/// What feeds the image tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImageInput {
    /// The frozen SuperPoint-style encoder's features
    /// ([`FrameRecord::image_features`]).
    Keypoint,
    /// The hand-built image and track statistics
    /// ([`FrameRecord::image_statistics`]).
    Statistics,
}

/// What feeds the IMU tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImuInput {
    /// The frozen ResNet1D's features of the last second
    /// ([`FrameRecord::imu_features`]).
    Resnet,
    /// The frame's own samples, flattened ([`FrameRecord::imu`]).
    Samples,
}

/// The per-frame inputs of the image and IMU streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamInputs {
    /// Image tokens.
    pub image: ImageInput,
    /// IMU tokens.
    pub imu: ImuInput,
}

impl StreamInputs {
    /// The pretrained encoders on both streams (the paper's design).
    pub const PRETRAINED: Self = Self {
        image: ImageInput::Keypoint,
        imu: ImuInput::Resnet,
    };

    /// Values per frame of the image input.
    pub fn image_dim(&self) -> usize {
        match self.image {
            ImageInput::Keypoint => KEYPOINT_FEATURE_DIM,
            ImageInput::Statistics => IMAGE_STATISTICS_DIM,
        }
    }

    /// Values per frame of the IMU input.
    pub fn imu_dim(&self) -> usize {
        match self.imu {
            ImuInput::Resnet => INERTIAL_FEATURE_DIM,
            ImuInput::Samples => IMU_FEATURE_DIM,
        }
    }

    /// `frame`'s image input, appended to `out`.
    pub fn push_image(&self, frame: &FrameRecord, out: &mut Vec<f32>) {
        match self.image {
            ImageInput::Keypoint => out.extend_from_slice(&frame.image_features),
            ImageInput::Statistics => out.extend_from_slice(&frame.image_statistics),
        }
    }

    /// `frame`'s IMU input, appended to `out`.
    pub fn push_imu(&self, frame: &FrameRecord, out: &mut Vec<f32>) {
        match self.imu {
            ImuInput::Resnet => out.extend_from_slice(&frame.imu_features),
            ImuInput::Samples => out.extend(frame.imu.iter().flatten()),
        }
    }
}

/// Length of a frame's odometry token input: the VIO's motion since the
/// window start in the window's frame (the translation of `T_hat'_i`, m;
/// the rotation vector of `R_s^T R_i`, rad), then the VIO's covariance of
/// that motion, in the window's frame, as half log variances (6) and
/// correlations (15, upper triangle row by row).
pub const ODOMETRY_FEATURE_DIM: usize = 27;

/// Length of the raw VIO motion fed to the skip connection: the first six
/// odometry features.
pub const SKIP_FEATURE_DIM: usize = 6;

/// Smallest variance used when taking logs and correlations, m^2 or rad^2
/// (the anchor frame's relative covariance is exactly zero).
const VARIANCE_FLOOR: f64 = 1e-12;

/// One window's inputs and targets, frame by frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Index of the window's first frame in its flight.
    pub start: usize,
    /// Frame times, ns.
    pub timestamps_ns: Vec<i64>,
    /// The VIO's world pose at the window start, `T_hat_s`: where the
    /// window's frame sits in the VIO's world.
    pub world_from_anchor_vio: SE3,
    /// The VIO's poses in the window's frame, `T_hat'_i = T_hat_s^-1 T_hat_i`.
    pub anchor_from_body_vio: Vec<SE3>,
    /// The true poses in the window's frame, `T_gt'_i = T_gt_s^-1 T_gt_i`.
    pub anchor_from_body_true: Vec<SE3>,
    /// The errors `xi_i = log(T_gt'_i T_hat'_i^-1)`, `[rho; phi]`, m and rad.
    pub errors: Vec<Vector6<f64>>,
    /// The VIO's covariance growth since the window start, `Sigma_i -
    /// Sigma_s` in the window's frame, with negative eigenvalues (updates
    /// can shrink the covariance) raised to a floor of 1e-10: the
    /// VIO's own covariance of `xi_i` if the error at the start and its
    /// growth over the window were independent. An odometry input, and one
    /// filter baseline.
    pub vio_covariance: Vec<Matrix6<f64>>,
    /// The VIO's covariance as it reports it, `Sigma_i` (of the error since
    /// its own start), in the window's frame: the filter baseline as the
    /// paper uses MSCKF's.
    pub vio_covariance_absolute: Vec<Matrix6<f64>>,
    /// Image token inputs, `[frames][StreamInputs::image_dim]`, row-major.
    pub image: Vec<f32>,
    /// IMU token inputs, `[frames][StreamInputs::imu_dim]`.
    pub imu: Vec<f32>,
    /// Odometry token inputs, `[frames][ODOMETRY_FEATURE_DIM]`.
    pub odometry: Vec<f32>,
    /// Whether a fault is active at each frame.
    pub fault_active: Vec<bool>,
}

impl Window {
    /// Frames in the window.
    pub fn len(&self) -> usize {
        self.timestamps_ns.len()
    }

    /// Whether the window has no frames.
    pub fn is_empty(&self) -> bool {
        self.timestamps_ns.is_empty()
    }

    /// Whether any frame of the window has an active fault.
    pub fn has_fault(&self) -> bool {
        self.fault_active.iter().any(|&active| active)
    }
}

/// Start indices of the windows of `len` frames in a flight of `frames`
/// frames, every `stride` frames; no partial window.
pub fn window_starts(frames: usize, len: usize, stride: usize) -> Vec<usize> {
    if frames < len || stride == 0 {
        return Vec::new();
    }
    (0..=frames - len).step_by(stride).collect()
}

/// The window of `len` frames starting at frame `start` of `flight`, with
/// the image and IMU inputs `inputs` chooses.
///
/// # Panics
/// When `start + len` exceeds the flight (a caller's indexing error).
pub fn cut_window(flight: &FlightRecord, start: usize, len: usize, inputs: StreamInputs) -> Window {
    let frames = &flight.frames[start..start + len];
    let anchor = &frames[0];
    let anchor_from_world_true = anchor.world_from_body_true.inverse();
    let mut window = Window {
        start,
        timestamps_ns: Vec::with_capacity(len),
        world_from_anchor_vio: anchor.world_from_body_vio,
        anchor_from_body_vio: Vec::with_capacity(len),
        anchor_from_body_true: Vec::with_capacity(len),
        errors: Vec::with_capacity(len),
        vio_covariance: Vec::with_capacity(len),
        vio_covariance_absolute: Vec::with_capacity(len),
        image: Vec::with_capacity(len * inputs.image_dim()),
        imu: Vec::with_capacity(len * inputs.imu_dim()),
        odometry: Vec::with_capacity(len * ODOMETRY_FEATURE_DIM),
        fault_active: Vec::with_capacity(len),
    };
    let anchor_frame = AnchorFrame::of(anchor);
    for frame in frames {
        let anchor_from_body_true = anchor_from_world_true * frame.world_from_body_true;
        let vio = anchor_frame.vio(frame);
        window.timestamps_ns.push(frame.timestamp_ns);
        window.errors.push(se3::log(
            &(anchor_from_body_true * vio.anchor_from_body.inverse()),
        ));
        window.anchor_from_body_true.push(anchor_from_body_true);
        inputs.push_image(frame, &mut window.image);
        inputs.push_imu(frame, &mut window.imu);
        window.odometry.extend(vio.odometry_features());
        window.anchor_from_body_vio.push(vio.anchor_from_body);
        window.vio_covariance.push(vio.covariance_growth);
        window.vio_covariance_absolute.push(vio.covariance);
        window.fault_active.push(frame.fault_active);
    }
    window
}

/// The frame of a window: the VIO's body frame at the window's first frame.
#[derive(Debug, Clone)]
pub(crate) struct AnchorFrame {
    /// `T_hat_s^-1`.
    anchor_from_world: SE3,
    /// `Ad(T_hat_s^-1)`: a left perturbation in the VIO's world to one in
    /// the window's frame.
    adjoint: Matrix6<f64>,
    /// The VIO's covariance at the window start, `Sigma_s`, in this frame.
    anchor_covariance: Matrix6<f64>,
}

/// A frame's VIO output in its window's frame.
#[derive(Debug, Clone)]
pub(crate) struct AnchoredVio {
    /// `T_hat'_i = T_hat_s^-1 T_hat_i`.
    pub anchor_from_body: SE3,
    /// The covariance growth `Sigma_i - Sigma_s` (floored, see
    /// [`Window::vio_covariance`]) in the window's frame.
    pub covariance_growth: Matrix6<f64>,
    /// The reported covariance `Sigma_i` in the window's frame.
    pub covariance: Matrix6<f64>,
}

impl AnchorFrame {
    /// The frame of a window that starts at `anchor`.
    pub(crate) fn of(anchor: &FrameRecord) -> Self {
        let anchor_from_world = anchor.world_from_body_vio.inverse();
        let adjoint = se3::adjoint(&anchor_from_world);
        Self {
            anchor_from_world,
            adjoint,
            anchor_covariance: moved_covariance(&adjoint, &anchor.vio_covariance),
        }
    }

    /// `frame`'s VIO pose and covariances in this frame.
    pub(crate) fn vio(&self, frame: &FrameRecord) -> AnchoredVio {
        let covariance = moved_covariance(&self.adjoint, &frame.vio_covariance);
        AnchoredVio {
            anchor_from_body: self.anchor_from_world * frame.world_from_body_vio,
            covariance_growth: relative_covariance(&covariance, &self.anchor_covariance),
            covariance,
        }
    }
}

/// The covariance `Sigma` of a left error moved by `adjoint`: `Ad Sigma
/// Ad^T`, symmetrised.
fn moved_covariance(adjoint: &Matrix6<f64>, covariance: &Matrix6<f64>) -> Matrix6<f64> {
    let moved = adjoint * covariance * adjoint.transpose();
    (moved + moved.transpose()) * 0.5
}

/// `Sigma_i - Sigma_s`, symmetrised, eigenvalues raised to 1e-10.
fn relative_covariance(covariance: &Matrix6<f64>, anchor: &Matrix6<f64>) -> Matrix6<f64> {
    with_eigenvalues_floored(&(covariance - anchor), 1e-10)
}

/// `matrix` symmetrised, its eigenvalues raised to `floor`: the nearest
/// positive definite matrix of a covariance that lost definiteness.
pub(crate) fn with_eigenvalues_floored(matrix: &Matrix6<f64>, floor: f64) -> Matrix6<f64> {
    let mut eigen = ((matrix + matrix.transpose()) * 0.5).symmetric_eigen();
    eigen
        .eigenvalues
        .iter_mut()
        .for_each(|value| *value = value.max(floor));
    let recomposed = eigen.recompose();
    (recomposed + recomposed.transpose()) * 0.5
}

impl AnchoredVio {
    /// The frame's odometry token input (layout at [`ODOMETRY_FEATURE_DIM`]).
    pub(crate) fn odometry_features(&self) -> [f32; ODOMETRY_FEATURE_DIM] {
        odometry_features(&self.anchor_from_body, &self.covariance_growth)
    }
}

/// The odometry token input of a frame whose VIO pose in the window's frame
/// is `anchor_from_body_vio`, with the VIO's covariance growth `covariance`
/// in that frame.
fn odometry_features(
    anchor_from_body_vio: &SE3,
    covariance: &Matrix6<f64>,
) -> [f32; ODOMETRY_FEATURE_DIM] {
    let displacement = anchor_from_body_vio.translation.vector;
    let rotation = so3::log(&anchor_from_body_vio.rotation);
    let mut features = [0.0f32; ODOMETRY_FEATURE_DIM];
    let mut slot = features.iter_mut();
    let mut push = |value: f64| {
        if let Some(entry) = slot.next() {
            *entry = value as f32;
        }
    };
    displacement
        .iter()
        .chain(rotation.iter())
        .for_each(|&value| push(value));
    let variance = |k: usize| covariance[(k, k)].max(VARIANCE_FLOOR);
    (0..6).for_each(|k| push(0.5 * variance(k).ln()));
    for row in 0..6 {
        for column in row + 1..6 {
            push(
                (covariance[(row, column)] / (variance(row) * variance(column)).sqrt())
                    .clamp(-1.0, 1.0),
            );
        }
    }
    features
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::flight::{IMAGE_STATISTICS_DIM, IMU_CHANNELS, IMU_SAMPLES_PER_FRAME};

    const INPUTS: StreamInputs = StreamInputs::PRETRAINED;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    fn pose(x: f64, y: f64, z: f64, yaw: f64) -> SE3 {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        )
    }

    /// A flight whose VIO sees the true motion in a world turned by 90 deg
    /// and shifted, plus a drift of `drift_per_frame` m along world x.
    fn flight(frames: usize, drift_per_frame: f64) -> FlightRecord {
        let vio_from_true = pose(5.0, -2.0, 1.0, std::f64::consts::FRAC_PI_2);
        let frames = (0..frames)
            .map(|i| {
                let t = i as f64 * 0.05;
                let truth = pose(t.cos(), t.sin(), 1.0 + 0.1 * t, 0.3 * t);
                let drift = Translation3::new(drift_per_frame * i as f64, 0.0, 0.0);
                FrameRecord {
                    timestamp_ns: i as i64 * 50_000_000,
                    world_from_body_vio: Isometry3::from_parts(drift, UnitQuaternion::identity())
                        * vio_from_true
                        * truth,
                    vio_covariance: Matrix6::identity() * (1e-4 * (1.0 + i as f64)),
                    world_from_body_true: truth,
                    image_statistics: [0.5; IMAGE_STATISTICS_DIM],
                    imu: [[0.1; IMU_CHANNELS]; IMU_SAMPLES_PER_FRAME],
                    image_features: [0.25; KEYPOINT_FEATURE_DIM],
                    imu_features: [i as f32; INERTIAL_FEATURE_DIM],
                    fault_active: i == 3,
                }
            })
            .collect();
        FlightRecord {
            name: "test".into(),
            frames,
        }
    }

    #[test]
    fn window_start_has_zero_error_whatever_the_worlds() {
        let window = cut_window(&flight(30, 0.0), 7, 10, INPUTS);
        assert_eq!(window.len(), 10);
        for error in &window.errors {
            assert!(error.norm() < 1e-12, "error {error} without drift");
        }
        for start in [
            window.anchor_from_body_true[0],
            window.anchor_from_body_vio[0],
        ] {
            assert!(
                se3::log(&start).norm() < 1e-12,
                "both start at the identity"
            );
        }
    }

    #[test]
    fn drift_shows_as_a_translation_error_in_the_window_frame_that_corrects_the_vio() {
        let drift = 0.01;
        let data = flight(30, drift);
        let window = cut_window(&data, 5, 10, INPUTS);
        assert_eq!(
            window.world_from_anchor_vio,
            data.frames[5].world_from_body_vio
        );
        let anchor_from_world = window.world_from_anchor_vio.rotation.inverse();
        for (k, error) in window.errors.iter().enumerate() {
            // The drift runs along the VIO world's x, seen from the window start.
            let rho = anchor_from_world * Vector3::new(-drift * k as f64, 0.0, 0.0);
            let expected = Vector6::new(rho.x, rho.y, rho.z, 0.0, 0.0, 0.0);
            assert!((error - expected).norm() < 1e-12, "frame {k}: {error}");
            let corrected = se3::exp(error) * window.anchor_from_body_vio[k];
            let truth = window.anchor_from_body_true[k];
            assert!((corrected.translation.vector - truth.translation.vector).norm() < 1e-12);
            assert!(corrected.rotation.angle_to(&truth.rotation) < 1e-12);
        }
    }

    #[test]
    fn a_body_frame_calibration_error_gives_the_same_errors_at_any_heading_and_place() {
        // A VIO whose every pose is off by the same body-frame transform (a
        // wrong camera-IMU calibration), flown twice: once as `flight` flies,
        // once in a world turned by 2 rad and moved by metres.
        let body_error = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.005),
            UnitQuaternion::from_euler_angles(0.02, -0.01, 0.03),
        );
        let moved = pose(3.0, -4.0, 0.5, 2.0);
        let with_error = |world: SE3| {
            let mut data = flight(30, 0.0);
            let adjoint = se3::adjoint(&world);
            for frame in &mut data.frames {
                frame.world_from_body_true = world * frame.world_from_body_true;
                frame.world_from_body_vio = frame.world_from_body_true * body_error;
                // The VIO reports its covariance in its own world.
                frame.vio_covariance = adjoint * frame.vio_covariance * adjoint.transpose();
            }
            cut_window(&data, 6, 12, INPUTS)
        };
        let (here, there) = (with_error(SE3::identity()), with_error(moved));
        assert!(here.errors.iter().skip(1).all(|e| e.norm() > 1e-3));
        for (k, (a, b)) in here.errors.iter().zip(&there.errors).enumerate() {
            assert!((a - b).norm() < 1e-9, "frame {k}: {a} against {b}");
        }
        assert!(
            here.odometry
                .iter()
                .zip(&there.odometry)
                .all(|(a, b)| (a - b).abs() < 1e-5),
            "the odometry inputs do not see the world either"
        );
    }

    #[test]
    fn odometry_features_hold_the_motion_and_the_covariance_growth() {
        let data = flight(30, 0.0);
        let window = cut_window(&data, 4, 10, INPUTS);
        let row =
            |k: usize| &window.odometry[k * ODOMETRY_FEATURE_DIM..(k + 1) * ODOMETRY_FEATURE_DIM];
        assert!(
            row(0)[..6].iter().all(|&v| v.abs() < 1e-6),
            "anchor motion is zero"
        );
        let start = data.frames[4].world_from_body_vio;
        let motion = start.inverse() * data.frames[7].world_from_body_vio;
        let expected: Vec<f64> = motion
            .translation
            .vector
            .iter()
            .chain(so3::log(&motion.rotation).iter())
            .copied()
            .collect();
        for (feature, expected) in row(3)[..6].iter().zip(&expected) {
            assert!((f64::from(*feature) - expected).abs() < 1e-6);
        }
        // Sigma_i - Sigma_s = 3e-4 I at k = 3 in the world, moved into the
        // window's frame by the adjoint of the start's inverse.
        let adjoint = se3::adjoint(&start.inverse());
        let growth = adjoint * Matrix6::identity() * 3e-4 * adjoint.transpose();
        assert!((window.vio_covariance[3] - growth).norm() < 1e-12);
        for k in 0..6 {
            let half_log = 0.5 * growth[(k, k)].ln();
            assert!((f64::from(row(3)[6 + k]) - half_log).abs() < 1e-5);
        }
        let first_correlation = growth[(0, 1)] / (growth[(0, 0)] * growth[(1, 1)]).sqrt();
        assert!((f64::from(row(3)[12]) - first_correlation).abs() < 1e-5);
        let reported = adjoint * data.frames[7].vio_covariance * adjoint.transpose();
        assert!((window.vio_covariance_absolute[3] - reported).norm() < 1e-12);
        assert!(window.vio_covariance[0].symmetric_eigenvalues().min() > 0.0);
        assert_eq!(window.fault_active.iter().filter(|&&f| f).count(), 0);
        assert!(cut_window(&data, 0, 10, INPUTS).has_fault());
    }

    #[test]
    fn windows_carry_the_chosen_image_and_imu_inputs() {
        let data = flight(30, 0.0);
        let pretrained = cut_window(&data, 2, 10, INPUTS);
        assert_eq!(pretrained.image.len(), 10 * KEYPOINT_FEATURE_DIM);
        assert_eq!(pretrained.imu.len(), 10 * INERTIAL_FEATURE_DIM);
        assert_eq!(
            pretrained.imu[INERTIAL_FEATURE_DIM], 3.0,
            "frame 3's features"
        );
        let raw = StreamInputs {
            image: ImageInput::Statistics,
            imu: ImuInput::Samples,
        };
        let window = cut_window(&data, 2, 10, raw);
        assert_eq!(window.image.len(), 10 * IMAGE_STATISTICS_DIM);
        assert_eq!(window.imu.len(), 10 * IMU_FEATURE_DIM);
        assert!(window.image.iter().all(|&v| v == 0.5));
        assert_eq!(window.errors, pretrained.errors);
        assert_eq!(window.odometry, pretrained.odometry);
    }

    #[test]
    fn window_starts_cover_the_flight_without_partial_windows() {
        assert_eq!(window_starts(250, 100, 50), vec![0, 50, 100, 150]);
        assert_eq!(window_starts(100, 100, 50), vec![0]);
        assert!(window_starts(99, 100, 50).is_empty());
        assert!(window_starts(300, 100, 0).is_empty());
    }
}
