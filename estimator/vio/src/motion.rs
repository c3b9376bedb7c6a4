//! Camera motion between two stereo frames from matched landmarks: a
//! RANSAC over minimal sets of three 3D-3D matches (Kabsch / Umeyama
//! without scale), scored by reprojection in the current image, the best
//! refined by Gauss-Newton on the inliers' reprojection errors (3D-2D: a
//! stereo depth is far noisier than its image position). An inlier must
//! also keep its depth: its two triangulations, the previous one moved by
//! the motion, must agree within their covariances. A camera that barely
//! moves sees a landmark in the same place whatever its depth, so the
//! reprojection alone passes a stereo match gone wrong (a patch straddling
//! the edge of something nearer, matched to the nearer surface in the right
//! image), whose too-small depth the filter would then trust. It rejects
//! the tracks that do not move with the scene before the filter sees them,
//! and gives the visual motion the initialisation aligns the IMU to.

use nalgebra::{Matrix2x3, Matrix3, Matrix3x6, Matrix6, Point3, Vector2, Vector3, Vector6};

use muse_core::lie::{SE3, SO3, se3, so3};

/// One landmark matched across two frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Triangulated in the previous left camera, m.
    pub previous: Vector3<f64>,
    /// Triangulated in the current left camera, m (used by the minimal solver).
    pub current: Vector3<f64>,
    /// Covariance of `previous`, m^2.
    pub previous_covariance: Matrix3<f64>,
    /// Covariance of `current`, m^2.
    pub current_covariance: Matrix3<f64>,
    /// Observed in the current left image, normalised coordinates.
    pub observed: Vector2<f64>,
}

/// A motion hypothesis and who agrees with it.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionEstimate {
    /// `current_from_previous` of the left camera.
    pub current_from_previous: SE3,
    /// For each match, whether it is an inlier.
    pub inliers: Vec<bool>,
    /// Inliers over matches.
    pub inlier_ratio: f64,
}

/// The rigid transform that best maps `from` onto `to` (least squares,
/// Umeyama 1991 without scale); `None` for degenerate sets.
pub fn rigid_alignment(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Option<SE3> {
    if from.len() < 3 || from.len() != to.len() {
        return None;
    }
    let n = from.len() as f64;
    let (mean_from, mean_to) = (
        from.iter().sum::<Vector3<f64>>() / n,
        to.iter().sum::<Vector3<f64>>() / n,
    );
    let mut cross = Matrix3::zeros();
    for (a, b) in from.iter().zip(to) {
        cross += (b - mean_to) * (a - mean_from).transpose();
    }
    let svd = cross.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    if svd.singular_values[1] < 1e-9 * svd.singular_values[0].max(1e-300) {
        return None;
    }
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let rotation = u * d * v_t;
    let rotation = SO3::from_matrix_eps(&rotation, 1e-12, 20, SO3::identity());
    let translation = mean_to - rotation * mean_from;
    Some(SE3::from_parts(translation.into(), rotation))
}

/// Reprojection error (normalised units) of a match under a hypothesis.
fn reprojection_error(current_from_previous: &SE3, m: &Match) -> f64 {
    let p = current_from_previous * Point3::from(m.previous);
    if p.z <= 1e-6 {
        return f64::INFINITY;
    }
    (Vector2::new(p.x / p.z, p.y / p.z) - m.observed).norm()
}

/// The squared Mahalanobis distance (3 DoF) between a match's current
/// triangulation and its previous one moved by a hypothesis, under the sum
/// of their covariances; infinite when that sum is singular.
fn depth_disagreement(current_from_previous: &SE3, m: &Match) -> f64 {
    let rotation = current_from_previous
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let moved = (current_from_previous * Point3::from(m.previous)).coords;
    let difference = m.current - moved;
    let covariance = m.current_covariance + rotation * m.previous_covariance * rotation.transpose();
    covariance
        .cholesky()
        .map_or(f64::INFINITY, |c| difference.dot(&c.solve(&difference)))
}

/// A small deterministic generator for the minimal sets (SplitMix64), so
/// that the VIO gives the same answer every run.
struct Draws(u64);

impl Draws {
    fn next(&mut self, below: usize) -> usize {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) % below as u64) as usize
    }
}

/// RANSAC over triples of matches; `threshold` on the reprojection error
/// (normalised units), `seed` fixes the draws. The best hypothesis is
/// refitted on its inliers; the final inliers also pass `depth_gate` on
/// `depth_disagreement` (chi-square, 3 DoF; infinite to skip it).
/// `None` with fewer than 6 matches or no hypothesis with at least 5
/// inliers.
pub fn estimate_motion(
    matches: &[Match],
    iterations: usize,
    threshold: f64,
    depth_gate: f64,
    seed: u64,
) -> Option<MotionEstimate> {
    if matches.len() < 6 {
        return None;
    }
    let mut draws = Draws(seed);
    let mut best: Option<(usize, SE3)> = None;
    for _ in 0..iterations {
        let (a, b, c) = (
            draws.next(matches.len()),
            draws.next(matches.len()),
            draws.next(matches.len()),
        );
        if a == b || b == c || a == c {
            continue;
        }
        let from = [
            matches[a].previous,
            matches[b].previous,
            matches[c].previous,
        ];
        let to = [matches[a].current, matches[b].current, matches[c].current];
        let Some(hypothesis) = rigid_alignment(&from, &to) else {
            continue;
        };
        let count = matches
            .iter()
            .filter(|m| reprojection_error(&hypothesis, m) < threshold)
            .count();
        if best.as_ref().is_none_or(|(n, _)| count > *n) {
            best = Some((count, hypothesis));
        }
    }
    let (count, hypothesis) = best?;
    if count < 5 {
        return None;
    }
    let inliers: Vec<bool> = matches
        .iter()
        .map(|m| reprojection_error(&hypothesis, m) < threshold)
        .collect();
    let (from, to): (Vec<_>, Vec<_>) = matches
        .iter()
        .zip(&inliers)
        .filter(|(_, inlier)| **inlier)
        .map(|(m, _)| (m.previous, m.current))
        .unzip();
    let aligned = rigid_alignment(&from, &to).unwrap_or(hypothesis);
    let inlier_matches: Vec<Match> = matches
        .iter()
        .zip(&inliers)
        .filter(|(_, i)| **i)
        .map(|(m, _)| *m)
        .collect();
    let refined = refine_reprojection(aligned, &inlier_matches);
    let inliers: Vec<bool> = matches
        .iter()
        .map(|m| {
            reprojection_error(&refined, m) < threshold
                && depth_disagreement(&refined, m) <= depth_gate
        })
        .collect();
    let inlier_count = inliers.iter().filter(|i| **i).count();
    Some(MotionEstimate {
        current_from_previous: refined,
        inlier_ratio: inlier_count as f64 / matches.len() as f64,
        inliers,
    })
}

/// Gauss-Newton iterations of [`refine_reprojection`]: it converges from
/// the 3D-3D start in two or three.
const REFINE_ITERATIONS: usize = 5;

/// `current_from_previous` moved to minimise the squared reprojection
/// errors of the matches' previous points in the current image (left
/// perturbations `exp(xi) T`); the start is kept if a step fails.
fn refine_reprojection(start: SE3, matches: &[Match]) -> SE3 {
    let mut pose = start;
    for _ in 0..REFINE_ITERATIONS {
        let mut normal = Matrix6::<f64>::zeros();
        let mut gradient = Vector6::<f64>::zeros();
        for m in matches {
            let p = (pose * Point3::from(m.previous)).coords;
            if p.z <= 1e-6 {
                continue;
            }
            let inv_z = 1.0 / p.z;
            let projection = Matrix2x3::new(
                inv_z,
                0.0,
                -p.x * inv_z * inv_z,
                0.0,
                inv_z,
                -p.y * inv_z * inv_z,
            );
            let mut point_jacobian = Matrix3x6::<f64>::zeros();
            point_jacobian
                .fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&Matrix3::identity());
            point_jacobian
                .fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(-so3::hat(&p)));
            let jacobian = projection * point_jacobian;
            let residual = Vector2::new(p.x * inv_z, p.y * inv_z) - m.observed;
            normal += jacobian.transpose() * jacobian;
            gradient += jacobian.transpose() * residual;
        }
        let Some(step) = normal.cholesky().map(|c| -c.solve(&gradient)) else {
            return pose;
        };
        pose = se3::exp(&step) * pose;
        if step.norm() < 1e-10 {
            break;
        }
    }
    pose
}

#[cfg(test)]
mod tests {
    use super::*;
    use muse_core::lie::so3;

    fn scene(motion: &SE3, count: usize) -> Vec<Match> {
        (0..count)
            .map(|i| {
                let previous = Vector3::new(
                    (i % 7) as f64 * 0.4 - 1.2,
                    (i % 5) as f64 * 0.3 - 0.6,
                    2.0 + (i % 11) as f64 * 0.3,
                );
                let current = (motion * Point3::from(previous)).coords;
                Match {
                    previous,
                    current,
                    previous_covariance: Matrix3::identity() * 1e-4,
                    current_covariance: Matrix3::identity() * 1e-4,
                    observed: Vector2::new(current.x / current.z, current.y / current.z),
                }
            })
            .collect()
    }

    #[test]
    fn alignment_recovers_a_known_motion() {
        let motion = SE3::from_parts(
            Vector3::new(0.05, -0.02, 0.1).into(),
            so3::exp(&Vector3::new(0.02, -0.05, 0.01)),
        );
        let matches = scene(&motion, 30);
        let (from, to): (Vec<_>, Vec<_>) = matches.iter().map(|m| (m.previous, m.current)).unzip();
        let found = rigid_alignment(&from, &to).unwrap();
        let (dt, dr) = (
            (found.translation.vector - motion.translation.vector).norm(),
            found.rotation.angle_to(&motion.rotation),
        );
        assert!(dt < 1e-10 && dr < 1e-10, "{dt} {dr}");
    }

    #[test]
    fn ransac_finds_the_motion_despite_a_third_of_outliers() {
        let motion = SE3::from_parts(
            Vector3::new(0.1, 0.0, 0.05).into(),
            so3::exp(&Vector3::new(0.0, 0.1, 0.0)),
        );
        let mut matches = scene(&motion, 60);
        for (i, m) in matches.iter_mut().enumerate().filter(|(i, _)| i % 3 == 0) {
            m.observed += Vector2::new(0.05 + i as f64 * 1e-3, -0.03);
            m.current += Vector3::new(0.3, 0.1, -0.2);
        }
        let estimate = estimate_motion(&matches, 200, 2e-3, f64::INFINITY, 7).unwrap();
        assert!(
            (estimate.current_from_previous.translation.vector - motion.translation.vector).norm()
                < 1e-9
        );
        assert!((estimate.inlier_ratio - 40.0 / 60.0).abs() < 1e-12);
        assert!(
            estimate
                .inliers
                .iter()
                .enumerate()
                .all(|(i, inlier)| *inlier == (i % 3 != 0))
        );
        assert_eq!(
            estimate_motion(&matches, 200, 2e-3, f64::INFINITY, 7),
            Some(estimate),
            "deterministic"
        );
    }

    #[test]
    fn a_match_whose_depth_changed_is_an_outlier_though_it_reprojects() {
        // A camera at rest sees every landmark where it was, whatever its
        // depth: a third of the previous triangulations are moved along
        // their rays to 40 % of their depth (a wrong stereo match), which
        // only the depth check can tell.
        let mut matches = scene(&SE3::identity(), 30);
        for m in matches.iter_mut().step_by(3) {
            m.previous *= 0.4;
        }
        let depth_checked = estimate_motion(&matches, 100, 2e-3, 16.27, 3).unwrap();
        assert!(
            depth_checked
                .inliers
                .iter()
                .enumerate()
                .all(|(i, inlier)| *inlier == (i % 3 != 0)),
            "{:?}",
            depth_checked.inliers
        );
        let unchecked = estimate_motion(&matches, 100, 2e-3, f64::INFINITY, 3).unwrap();
        assert!(unchecked.inliers.iter().all(|inlier| *inlier));
    }

    #[test]
    fn too_few_or_degenerate_matches_give_none() {
        let matches = scene(&SE3::identity(), 4);
        assert!(estimate_motion(&matches, 50, 1e-3, f64::INFINITY, 1).is_none());
        let collinear: Vec<Vector3<f64>> =
            (0..5).map(|i| Vector3::new(i as f64, 0.0, 2.0)).collect();
        assert!(rigid_alignment(&collinear, &collinear).is_none());
    }
}
