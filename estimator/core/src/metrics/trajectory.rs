//! Trajectory accuracy as evo computes it (M. Grupp, evo,
//! github.com/MichaelGrupp/evo): time association, Umeyama alignment, the
//! absolute pose error (APE, `evo_ape`) and the relative pose error (RPE,
//! `evo_rpe`), with evo's statistics.
//!
//! Poses are `world_from_body` ([`PoseStamped`]), positions in metres. The
//! reference (ground truth) and the estimate each live in their own world
//! frame; an [`Alignment`] maps the estimate's world onto the reference's
//! before errors are taken, as evo's `-a` / `-as` / `--align_origin` do.
//!
//! A run of `evo_ape tum ref.txt est.txt -a` is, here:
//!
//! ```
//! use muse_core::data::PoseStamped;
//! use muse_core::lie::SE3;
//! use muse_core::metrics::trajectory::{
//!     Alignment, DEFAULT_MAX_TIME_DIFF_NS, PoseRelation, ape, associate_trajectories,
//! };
//! use nalgebra::{Translation3, UnitQuaternion, Vector3};
//!
//! // A square of side 1 m, and an estimate of it turned by 90 degrees about
//! // z, shifted and off by 1 cm in x: the rigid alignment removes the turn
//! // and the shift, and leaves half the 1 cm at every pose.
//! let corners = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
//! let pose = |t: usize, x: f64, y: f64| PoseStamped {
//!     timestamp_ns: t as i64 * 100_000_000,
//!     world_from_body: SE3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::identity()),
//! };
//! let reference: Vec<_> = corners.iter().enumerate().map(|(t, c)| pose(t, c[0], c[1])).collect();
//! let turn = SE3::from_parts(
//!     Translation3::new(5.0, -2.0, 1.0),
//!     UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
//! );
//! let estimate: Vec<_> = reference
//!     .iter()
//!     .map(|p| {
//!         let off = pose(0, if p.world_from_body.translation.x > 0.5 { 0.01 } else { 0.0 }, 0.0);
//!         PoseStamped { world_from_body: turn * off.world_from_body * p.world_from_body, ..*p }
//!     })
//!     .collect();
//!
//! let pairs = associate_trajectories(&reference, &estimate, DEFAULT_MAX_TIME_DIFF_NS)?;
//! let stats = ape(&pairs.reference, &pairs.estimate, Alignment::Se3, PoseRelation::TranslationPart)?;
//! assert_eq!(stats.count, 4);
//! assert!((stats.rmse - 0.005).abs() < 1e-9, "ATE {} m", stats.rmse);
//! # Ok::<(), muse_core::metrics::trajectory::TrajectoryError>(())
//! ```
//!
//! The definitions follow evo 1.38's `evo/core/sync.py`, `geometry.py`,
//! `trajectory.py`, `filters.py` and `metrics.py`; each item names the
//! function it follows and where evo's behaviour is surprising. Results agree
//! with evo to rounding: evo sums with numpy (pairwise summation) and keeps
//! time in `f64` seconds, this module sums in order and keeps time in exact
//! `i64` nanoseconds.

use std::fmt;

use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};

use crate::data::PoseStamped;
use crate::lie::{SE3, SO3, so3};

/// evo's default `--t_max_diff`, 10 ms, in nanoseconds.
pub const DEFAULT_MAX_TIME_DIFF_NS: i64 = 10_000_000;

/// evo's default relative tolerance of an RPE delta in all-pairs mode
/// (`rel_delta_tol` of `evo.core.metrics.RPE`): a pair `(i, j)` whose path
/// length differs from `delta` by more than `0.1 * delta` is dropped.
pub const RPE_REL_DELTA_TOL: f64 = 0.1;

/// Why a trajectory could not be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// A trajectory's timestamps do not strictly increase.
    #[error(
        "{trajectory} timestamps must strictly increase: pose {index} at {timestamp_ns} ns follows {previous_ns} ns"
    )]
    TimeNotIncreasing {
        /// `"reference"` or `"estimate"`.
        trajectory: &'static str,
        /// Index of the offending pose.
        index: usize,
        /// Its timestamp, nanoseconds.
        timestamp_ns: i64,
        /// The previous pose's timestamp, nanoseconds.
        previous_ns: i64,
    },
    /// Association found no pair of poses close enough in time.
    #[error("no pose of one trajectory is within {max_diff_ns} ns of a pose of the other")]
    NoMatches {
        /// The largest time difference allowed, nanoseconds.
        max_diff_ns: i64,
    },
    /// The reference and the estimate do not pair one to one.
    #[error(
        "the reference has {reference} poses and the estimate {estimate}; associate them first so that pose i of one pairs with pose i of the other"
    )]
    LengthMismatch {
        /// Poses in the reference.
        reference: usize,
        /// Poses in the estimate.
        estimate: usize,
    },
    /// Umeyama's method was given point sets of different sizes.
    #[error(
        "Umeyama alignment needs as many target points as source points, got {source_points} and {target_points}"
    )]
    PointCountMismatch {
        /// Source points.
        source_points: usize,
        /// Target points.
        target_points: usize,
    },
    /// Nothing to evaluate or align.
    #[error("no poses to evaluate")]
    Empty,
    /// The points span less than a plane (fewer than two singular values of
    /// their cross-covariance above `f64::EPSILON`), so the rotation is not
    /// determined; evo refuses the same ("Degenerate covariance rank").
    #[error(
        "Umeyama alignment is degenerate: the cross-covariance has singular values {singular_values:?}, fewer than two above {eps:e} (the points are collinear or coincide)",
        eps = f64::EPSILON
    )]
    DegenerateAlignment {
        /// Singular values of the cross-covariance, largest first.
        singular_values: [f64; 3],
    },
    /// An RPE delta that evo refuses: negative or non-finite metres, or zero
    /// frames.
    #[error("RPE delta {delta} is invalid: expected a finite distance >= 0 m or at least 1 frame")]
    InvalidDelta {
        /// The delta given.
        delta: RpeDelta,
    },
    /// No pose pair is `delta` apart (evo: "produced an empty index list").
    #[error(
        "RPE delta {delta} produced no pose pairs; try a smaller delta (or all pairs, for a delta in metres)"
    )]
    NoPairs {
        /// The delta given.
        delta: RpeDelta,
    },
}

/// Index pairs `(reference_index, estimate_index)` of poses matched by time,
/// as evo's `associate_trajectories` (`evo/core/sync.py`, with its
/// `matching_time_indices`) matches them.
///
/// The rule, exactly as evo applies it:
/// - The trajectory with fewer poses drives: for each of its poses in order,
///   the pose of the other trajectory nearest in time is found. With equal
///   counts the estimate drives (evo swaps only when the second trajectory is
///   strictly longer).
/// - Ties go to the earlier pose (evo's search over sorted stamps prefers the
///   lower neighbour on equal differences, as its `argmin` fallback does).
/// - The match is kept when `|t_a - t_b| <= max_diff_ns` (inclusive);
///   otherwise the driving pose is dropped. A negative `max_diff_ns` keeps
///   nothing.
/// - A pose of the longer trajectory may be matched by two poses of the
///   shorter one, and evo keeps both pairs (surprising, but evo's): no
///   one-to-one constraint is enforced.
///
/// Pairs come in time order, both indices non-decreasing. Times are compared
/// in exact nanoseconds where evo compares `f64` seconds, so a difference
/// within about a microsecond of `max_diff_ns` can be decided differently
/// on absolute (Unix) timestamps. Both trajectories must have strictly
/// increasing timestamps, as the readers of [`crate::formats`] guarantee.
pub fn associate(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    max_diff_ns: i64,
) -> Result<Vec<(usize, usize)>, TrajectoryError> {
    check_increasing(reference, "reference")?;
    check_increasing(estimate, "estimate")?;
    let estimate_drives = estimate.len() <= reference.len();
    let (driving, other) = if estimate_drives {
        (estimate, reference)
    } else {
        (reference, estimate)
    };
    let Ok(max_diff) = u64::try_from(max_diff_ns) else {
        return Ok(Vec::new());
    };
    let pairs = driving
        .iter()
        .enumerate()
        .filter_map(|(index, pose)| {
            let (nearest, diff) = nearest_in_time(other, pose.timestamp_ns)?;
            (diff <= max_diff).then_some(if estimate_drives {
                (nearest, index)
            } else {
                (index, nearest)
            })
        })
        .collect();
    Ok(pairs)
}

/// The index of the pose of `poses` (sorted by time) nearest to
/// `timestamp_ns`, the earlier one on a tie, and the time difference.
fn nearest_in_time(poses: &[PoseStamped], timestamp_ns: i64) -> Option<(usize, u64)> {
    let after = poses.partition_point(|p| p.timestamp_ns < timestamp_ns);
    let diff = |index: usize| poses[index].timestamp_ns.abs_diff(timestamp_ns);
    match (after.checked_sub(1), after < poses.len()) {
        (Some(before), true) if diff(before) <= diff(after) => Some((before, diff(before))),
        (_, true) => Some((after, diff(after))),
        (Some(before), false) => Some((before, diff(before))),
        (None, false) => None,
    }
}

fn check_increasing(
    poses: &[PoseStamped],
    trajectory: &'static str,
) -> Result<(), TrajectoryError> {
    for (index, pair) in poses.windows(2).enumerate() {
        if pair[1].timestamp_ns <= pair[0].timestamp_ns {
            return Err(TrajectoryError::TimeNotIncreasing {
                trajectory,
                index: index + 1,
                timestamp_ns: pair[1].timestamp_ns,
                previous_ns: pair[0].timestamp_ns,
            });
        }
    }
    Ok(())
}

/// A reference and an estimate reduced to their associated poses: pose `i`
/// of one pairs with pose `i` of the other.
#[derive(Debug, Clone, PartialEq)]
pub struct AssociatedTrajectories {
    /// The matched reference poses, in time order.
    pub reference: Vec<PoseStamped>,
    /// The matched estimate poses, in time order.
    pub estimate: Vec<PoseStamped>,
}

/// Both trajectories reduced to the pairs of [`associate`], as evo's
/// `associate_trajectories` returns them; no pair at all is an error, as in
/// evo.
pub fn associate_trajectories(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    max_diff_ns: i64,
) -> Result<AssociatedTrajectories, TrajectoryError> {
    let pairs = associate(reference, estimate, max_diff_ns)?;
    if pairs.is_empty() {
        return Err(TrajectoryError::NoMatches { max_diff_ns });
    }
    Ok(AssociatedTrajectories {
        reference: pairs.iter().map(|&(r, _)| reference[r]).collect(),
        estimate: pairs.iter().map(|&(_, e)| estimate[e]).collect(),
    })
}

/// A similarity transform `point -> scale * rotation * point + translation`
/// between two world frames (`target_from_source`), as Umeyama's method and
/// evo's alignments produce it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Rotation `target_from_source`.
    pub rotation: SO3,
    /// Translation, metres of the target frame.
    pub translation: Vector3<f64>,
    /// Scale factor, target metres per source metre (1 for a rigid
    /// transform).
    pub scale: f64,
}

impl Similarity {
    /// The identity: no rotation, no translation, scale 1.
    pub fn identity() -> Self {
        Self::from_se3(&SE3::identity())
    }

    /// The rigid transform `target_from_source` as a similarity of scale 1.
    pub fn from_se3(target_from_source: &SE3) -> Self {
        Self {
            rotation: target_from_source.rotation,
            translation: target_from_source.translation.vector,
            scale: 1.0,
        }
    }

    /// A point of the source frame in the target frame: `s R p + t`, metres.
    pub fn transform_point(&self, point: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * (point * self.scale) + self.translation
    }

    /// A pose `source_from_body` as `target_from_body`: the position is
    /// transformed as a point and the rotation composed on the left, as
    /// evo's `scale(s)` followed by `transform(se3(R, t))` does.
    pub fn transform_pose(&self, source_from_body: &SE3) -> SE3 {
        SE3::from_parts(
            Translation3::from(self.transform_point(&source_from_body.translation.vector)),
            self.rotation * source_from_body.rotation,
        )
    }
}

/// The least-squares similarity `target ~ s R source + t` between paired
/// points (metres), by Umeyama's method (S. Umeyama, "Least-squares
/// estimation of transformation parameters between two point patterns",
/// IEEE PAMI 1991, eqs. 34-43), as evo's `geometry.umeyama_alignment`.
///
/// With the means `mu_x`, `mu_y`, the source variance
/// `sigma_x^2 = (1/n) sum |x_i - mu_x|^2` and the cross-covariance
/// `Sigma_xy = (1/n) sum (y_i - mu_y)(x_i - mu_x)^T = U D V^T`:
/// `R = U S V^T` with `S = diag(1, 1, -1)` when `det(U) det(V) < 0` (the
/// reflection fix) and the identity otherwise; `s = trace(D S) / sigma_x^2`
/// when `with_scale`, else 1; `t = mu_y - s R mu_x`.
///
/// Refuses sets of different sizes, empty sets, and sets whose
/// cross-covariance has fewer than two singular values above `f64::EPSILON`
/// (collinear or coincident points), as evo does; evo's threshold is
/// absolute, so points spread over much less than 1e-8 m are refused too.
pub fn umeyama(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Similarity, TrajectoryError> {
    check_one_to_one(source, target, |source_points, target_points| {
        TrajectoryError::PointCountMismatch {
            source_points,
            target_points,
        }
    })?;
    let n = source.len() as f64;
    let mean_x = source.iter().sum::<Vector3<f64>>() / n;
    let mean_y = target.iter().sum::<Vector3<f64>>() / n;
    let sigma_x = source
        .iter()
        .map(|x| (x - mean_x).norm_squared())
        .sum::<f64>()
        / n;
    let cov_xy = source
        .iter()
        .zip(target)
        .map(|(x, y)| (y - mean_y) * (x - mean_x).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    // nalgebra's `svd` sorts the singular values in descending order, as
    // LAPACK's does for numpy, so the reflection flips the smallest.
    let svd = cov_xy.svd(true, true);
    let d = svd.singular_values;
    let singular_values = [d[0], d[1], d[2]];
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(TrajectoryError::DegenerateAlignment { singular_values });
    };
    if d.iter().filter(|&&value| value > f64::EPSILON).count() < 2 {
        return Err(TrajectoryError::DegenerateAlignment { singular_values });
    }
    let reflection = if u.determinant() * v_t.determinant() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, reflection));
    let rotation_matrix = u * s * v_t;
    let scale = if with_scale {
        (d[0] + d[1] + reflection * d[2]) / sigma_x
    } else {
        1.0
    };
    let rotation = SO3::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation_matrix));
    let translation = mean_y - (rotation_matrix * mean_x) * scale;
    Ok(Similarity {
        rotation,
        translation,
        scale,
    })
}

/// How the estimate's world frame is mapped onto the reference's before
/// errors are taken (evo's alignment options).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Alignment {
    /// No alignment (evo's default).
    None,
    /// The estimate's first pose is moved onto the reference's first pose,
    /// rotation included: `T = P_ref_0 * P_est_0^-1`, applied on the left
    /// (`--align_origin`, evo's `PosePath3D.align_origin`).
    Origin,
    /// Rigid Umeyama alignment of all positions, estimate onto reference
    /// (`-a`, evo's `PosePath3D.align` without scale).
    Se3,
    /// Umeyama alignment with scale (`-as`, `align(correct_scale=True)`):
    /// positions are scaled, then rigidly transformed.
    Sim3,
}

/// The transform `reference_world_from_estimate_world` that `alignment`
/// chooses for an associated pair of trajectories (pose `i` of one pairs
/// with pose `i` of the other). Umeyama alignments use every position, as
/// evo does by default (`--n_to_align -1`); orientations do not take part.
pub fn alignment_transform(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    alignment: Alignment,
) -> Result<Similarity, TrajectoryError> {
    check_paired(reference, estimate)?;
    match alignment {
        Alignment::None => Ok(Similarity::identity()),
        Alignment::Origin => Ok(Similarity::from_se3(
            &(reference[0].world_from_body * estimate[0].world_from_body.inverse()),
        )),
        Alignment::Se3 | Alignment::Sim3 => umeyama(
            &positions(estimate),
            &positions(reference),
            alignment == Alignment::Sim3,
        ),
    }
}

/// The estimate mapped into the reference's world frame by
/// [`alignment_transform`]; timestamps unchanged.
pub fn align(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    alignment: Alignment,
) -> Result<Vec<PoseStamped>, TrajectoryError> {
    let transform = alignment_transform(reference, estimate, alignment)?;
    Ok(estimate
        .iter()
        .map(|pose| PoseStamped {
            timestamp_ns: pose.timestamp_ns,
            world_from_body: transform.transform_pose(&pose.world_from_body),
        })
        .collect())
}

/// Refuses a reference and an estimate that do not pair pose for pose
/// ([`TrajectoryError::LengthMismatch`]) or are empty.
pub(crate) fn check_paired(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
) -> Result<(), TrajectoryError> {
    check_one_to_one(reference, estimate, |reference, estimate| {
        TrajectoryError::LengthMismatch {
            reference,
            estimate,
        }
    })
}

/// Refuses `a` and `b` unless they pair one to one, with `mismatch(a.len(),
/// b.len())`, or when they are empty, with [`TrajectoryError::Empty`].
fn check_one_to_one<A, B>(
    a: &[A],
    b: &[B],
    mismatch: impl FnOnce(usize, usize) -> TrajectoryError,
) -> Result<(), TrajectoryError> {
    if a.len() != b.len() {
        return Err(mismatch(a.len(), b.len()));
    }
    if a.is_empty() {
        return Err(TrajectoryError::Empty);
    }
    Ok(())
}

fn positions(poses: &[PoseStamped]) -> Vec<Vector3<f64>> {
    poses
        .iter()
        .map(|pose| pose.world_from_body.translation.vector)
        .collect()
}

/// Which part of a pose error becomes the scalar error (evo's
/// `PoseRelation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoseRelation {
    /// Metres. APE: the distance between the two positions,
    /// `|p_est - p_ref|` (evo's `translation_part`, its default), which is
    /// also the norm of the translation of `P_ref^-1 P_est`,
    /// `R_ref^T (p_est - p_ref)`. RPE: the norm of the translation of the
    /// relative error `E`.
    TranslationPart,
    /// Degrees, in `[0, 180]`. APE: the angle of `R_est^-1 R_ref` (the
    /// rotation of evo's `inv(P_est) * P_ref`); RPE: the angle of the
    /// rotation of `E` (evo's `angle_deg`).
    RotationAngleDeg,
}

/// Summary statistics of a set of errors, as evo's `PE.get_all_statistics`
/// computes them (numpy semantics), in the errors' unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Root mean square, `sqrt(sse / count)`.
    pub rmse: f64,
    /// Arithmetic mean.
    pub mean: f64,
    /// Median; the mean of the two middle values for an even count.
    pub median: f64,
    /// Population standard deviation (divisor `count`, numpy's default).
    pub std: f64,
    /// Smallest error.
    pub min: f64,
    /// Largest error.
    pub max: f64,
    /// Sum of squared errors, in the unit squared.
    pub sse: f64,
    /// Number of errors.
    pub count: usize,
}

impl ErrorStats {
    /// The statistics of `errors`; `None` when there are none.
    pub fn from_errors(errors: &[f64]) -> Option<Self> {
        if errors.is_empty() {
            return None;
        }
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let sse = errors.iter().map(|e| e * e).sum::<f64>();
        let variance = errors.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / n;
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let middle = sorted.len() / 2;
        let median = if sorted.len() % 2 == 1 {
            sorted[middle]
        } else {
            (sorted[middle - 1] + sorted[middle]) / 2.0
        };
        Some(Self {
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std: variance.sqrt(),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
            sse,
            count: errors.len(),
        })
    }
}

/// The absolute pose error of each associated pose (pose `i` of the
/// reference pairs with pose `i` of the estimate), after `alignment`, as
/// `evo_ape` computes it (`evo.core.metrics.APE`); unit as `relation` says.
pub fn ape_errors(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    alignment: Alignment,
    relation: PoseRelation,
) -> Result<Vec<f64>, TrajectoryError> {
    let aligned = align(reference, estimate, alignment)?;
    Ok(reference
        .iter()
        .zip(&aligned)
        .map(|(reference, estimate)| {
            let (reference, estimate) = (&reference.world_from_body, &estimate.world_from_body);
            match relation {
                PoseRelation::TranslationPart => {
                    (estimate.translation.vector - reference.translation.vector).norm()
                }
                PoseRelation::RotationAngleDeg => {
                    rotation_angle_deg(&(estimate.rotation.inverse() * reference.rotation))
                }
            }
        })
        .collect())
}

/// [`ape_errors`] summarised: `evo_ape` with `-a` ([`Alignment::Se3`]),
/// `-as` ([`Alignment::Sim3`]), `--align_origin` ([`Alignment::Origin`]) or
/// none, and `-r trans_part` / `-r angle_deg`. Its `rmse` is the usual ATE.
pub fn ape(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    alignment: Alignment,
    relation: PoseRelation,
) -> Result<ErrorStats, TrajectoryError> {
    let errors = ape_errors(reference, estimate, alignment, relation)?;
    ErrorStats::from_errors(&errors).ok_or(TrajectoryError::Empty)
}

/// The spacing of the pose pairs of an RPE (`evo_rpe --delta D
/// --delta_unit m|f`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RpeDelta {
    /// Travelled path length between the two poses of a pair, metres
    /// (`--delta_unit m`, evo's `filter_pairs_by_path`).
    Metres(f64),
    /// Index distance between the two poses of a pair (`--delta_unit f`,
    /// evo's `filter_pairs_by_index`).
    Frames(usize),
}

impl fmt::Display for RpeDelta {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Metres(metres) => write!(f, "{metres} m"),
            Self::Frames(frames) => write!(f, "{frames} frames"),
        }
    }
}

/// The index pairs `(i, j)`, `i < j`, of an RPE over `poses`, as evo's
/// `id_pairs_from_delta` (`evo/core/filters.py`) picks them.
///
/// - [`RpeDelta::Frames`]`(d)`: consecutive pairs `(0, d), (d, 2d), ...`; with
///   `all_pairs`, `(i, i + d)` for every `i`.
/// - [`RpeDelta::Metres`]`(d)`: consecutive pairs start at pose 0 and walk
///   the path, summing the distances between successive positions, and mark
///   a pose each time the sum reaches `d` (then restart the sum from that
///   pose); the pairs join successive marks, so each spans at least `d`
///   metres, and the path after the last mark is left out. (Older evo
///   releases did not mark pose 0, so their first pair started at the first
///   mark; this follows evo 1.38.) With `all_pairs`, every pose `i` pairs with the later
///   pose whose path length from `i` is nearest to `d` (the earlier on a
///   tie), kept when within [`RPE_REL_DELTA_TOL`]` * d` of it.
///
/// No pair found is an error, as in evo.
pub fn rpe_pairs(
    poses: &[PoseStamped],
    delta: RpeDelta,
    all_pairs: bool,
) -> Result<Vec<(usize, usize)>, TrajectoryError> {
    let pairs = match delta {
        RpeDelta::Frames(0) => return Err(TrajectoryError::InvalidDelta { delta }),
        RpeDelta::Frames(step) if all_pairs => (0..poses.len().saturating_sub(step))
            .map(|i| (i, i + step))
            .collect(),
        RpeDelta::Frames(step) => {
            let marks: Vec<usize> = (0..poses.len()).step_by(step).collect();
            consecutive(&marks)
        }
        RpeDelta::Metres(metres) if !(metres.is_finite() && metres >= 0.0) => {
            return Err(TrajectoryError::InvalidDelta { delta });
        }
        RpeDelta::Metres(metres) if all_pairs => path_pairs_all(&positions(poses), metres),
        RpeDelta::Metres(metres) => path_pairs_consecutive(&positions(poses), metres),
    };
    if pairs.is_empty() {
        return Err(TrajectoryError::NoPairs { delta });
    }
    Ok(pairs)
}

fn consecutive(marks: &[usize]) -> Vec<(usize, usize)> {
    marks.windows(2).map(|pair| (pair[0], pair[1])).collect()
}

/// evo's `filter_pairs_by_path` without `all_pairs`.
fn path_pairs_consecutive(positions: &[Vector3<f64>], delta: f64) -> Vec<(usize, usize)> {
    if positions.is_empty() {
        return Vec::new();
    }
    let mut marks = vec![0];
    let mut path = 0.0;
    for (index, pair) in positions.windows(2).enumerate() {
        path += (pair[1] - pair[0]).norm();
        if path >= delta {
            marks.push(index + 1);
            path = 0.0;
        }
    }
    consecutive(&marks)
}

/// evo's `filter_pairs_by_path` with `all_pairs`: for each `i`, the `j > i`
/// whose accumulated distance from `i` is nearest to `delta` (numpy's first
/// `argmin`), kept within the tolerance. The accumulated distances are
/// non-decreasing, so the nearest is found by bisection rather than evo's
/// linear scan; the choice is the same, ties included.
fn path_pairs_all(positions: &[Vector3<f64>], delta: f64) -> Vec<(usize, usize)> {
    let mut accumulated = Vec::with_capacity(positions.len());
    let mut sum = 0.0;
    accumulated.push(sum);
    for pair in positions.windows(2) {
        sum += (pair[0] - pair[1]).norm();
        accumulated.push(sum);
    }
    let tolerance = delta * RPE_REL_DELTA_TOL;
    let mut pairs = Vec::new();
    for i in 0..accumulated.len().saturating_sub(1) {
        let later = &accumulated[i + 1..];
        let residual = |k: usize| (later[k] - accumulated[i] - delta).abs();
        let first_not_short = later.partition_point(|&d| d - accumulated[i] < delta);
        let best = match first_not_short.checked_sub(1) {
            Some(short)
                if first_not_short == later.len()
                    || residual(short) <= residual(first_not_short) =>
            {
                // The residuals do not increase up to `short`: take the
                // first of its ties.
                let smallest = residual(short);
                first_index_where(short, |k| residual(k) <= smallest)
            }
            _ => first_not_short,
        };
        if residual(best) <= tolerance {
            pairs.push((i, i + 1 + best));
        }
    }
    pairs
}

/// The first `k` in `0..len` with `holds(k)`, or `len`, for a predicate
/// that once true stays true.
fn first_index_where(len: usize, holds: impl Fn(usize) -> bool) -> usize {
    let (mut low, mut high) = (0, len);
    while low < high {
        let middle = low + (high - low) / 2;
        if holds(middle) {
            high = middle;
        } else {
            low = middle + 1;
        }
    }
    low
}

/// The relative pose error of each pose pair, as `evo_rpe` computes it
/// (`evo.core.metrics.RPE`, the TUM RGB-D benchmark's definition): for a
/// pair `(i, j)` of [`rpe_pairs`], `E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`, with
/// `Q` the reference and `P` the estimate after `alignment`; the unit as
/// `relation` says.
///
/// The pairs are chosen on the aligned estimate, as evo does by default
/// (`pairs_from_reference=False`), so that a delta in metres means metres
/// travelled by the estimate. The relative motions are invariant under a
/// rigid alignment, so only [`Alignment::Sim3`] changes the result.
pub fn rpe_errors(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    alignment: Alignment,
    delta: RpeDelta,
    relation: PoseRelation,
    all_pairs: bool,
) -> Result<Vec<f64>, TrajectoryError> {
    let aligned = align(reference, estimate, alignment)?;
    let pairs = rpe_pairs(&aligned, delta, all_pairs)?;
    Ok(pairs
        .into_iter()
        .map(|(i, j)| {
            let relative = |poses: &[PoseStamped]| {
                poses[i].world_from_body.inverse() * poses[j].world_from_body
            };
            let error = relative(reference).inverse() * relative(&aligned);
            match relation {
                PoseRelation::TranslationPart => error.translation.vector.norm(),
                PoseRelation::RotationAngleDeg => rotation_angle_deg(&error.rotation),
            }
        })
        .collect())
}

/// [`rpe_errors`] summarised: `evo_rpe --delta D --delta_unit m|f` with
/// `--all_pairs` when `all_pairs`, and the alignment options of [`ape`].
pub fn rpe(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    alignment: Alignment,
    delta: RpeDelta,
    relation: PoseRelation,
    all_pairs: bool,
) -> Result<ErrorStats, TrajectoryError> {
    let errors = rpe_errors(reference, estimate, alignment, delta, relation, all_pairs)?;
    ErrorStats::from_errors(&errors).ok_or(TrajectoryError::Empty)
}

/// The rotation angle of `rotation`, degrees in `[0, 180]`.
fn rotation_angle_deg(rotation: &SO3) -> f64 {
    so3::log(rotation).norm().to_degrees()
}

#[cfg(test)]
mod tests {
    use nalgebra::{Quaternion, UnitQuaternion};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn pose(timestamp_ns: i64, position: Vector3<f64>, rotation: SO3) -> PoseStamped {
        PoseStamped {
            timestamp_ns,
            world_from_body: SE3::from_parts(Translation3::from(position), rotation),
        }
    }

    fn rotation_z_deg(angle_deg: f64) -> SO3 {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle_deg.to_radians())
    }

    fn random_rotation(rng: &mut ChaCha8Rng) -> SO3 {
        loop {
            let q = Quaternion::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            if q.norm() > 0.1 {
                return SO3::new_normalize(q);
            }
        }
    }

    /// A wandering 3D flight: 20 Hz, steps of up to 10 cm, turning body.
    fn random_flight(count: usize, seed: u64) -> Vec<PoseStamped> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut position = Vector3::zeros();
        let mut rotation = random_rotation(&mut rng);
        (0..count)
            .map(|index| {
                position += Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1));
                rotation *= so3::exp(&Vector3::from_fn(|_, _| rng.random_range(-0.05..0.05)));
                pose(index as i64 * 50_000_000, position, rotation)
            })
            .collect()
    }

    fn transformed(poses: &[PoseStamped], transform: &Similarity) -> Vec<PoseStamped> {
        poses
            .iter()
            .map(|p| PoseStamped {
                timestamp_ns: p.timestamp_ns,
                world_from_body: transform.transform_pose(&p.world_from_body),
            })
            .collect()
    }

    fn assert_close(got: f64, want: f64, tolerance: f64, what: &str) {
        assert!(
            (got - want).abs() <= tolerance,
            "{what}: got {got}, want {want} (tolerance {tolerance})"
        );
    }

    const ALIGNMENTS: [Alignment; 4] = [
        Alignment::None,
        Alignment::Origin,
        Alignment::Se3,
        Alignment::Sim3,
    ];
    const RELATIONS: [PoseRelation; 2] = [
        PoseRelation::TranslationPart,
        PoseRelation::RotationAngleDeg,
    ];

    #[test]
    fn identical_trajectories_give_zero_for_every_metric() {
        let flight = random_flight(300, 1);
        let mut cases = 0;
        for alignment in ALIGNMENTS {
            for relation in RELATIONS {
                let stats = ape(&flight, &flight, alignment, relation).expect("evaluates");
                assert_eq!(stats.count, flight.len());
                for value in [
                    stats.rmse,
                    stats.mean,
                    stats.median,
                    stats.std,
                    stats.max,
                    stats.sse,
                ] {
                    assert!(
                        value.abs() < 1e-9,
                        "APE {alignment:?} {relation:?}: {stats:?}"
                    );
                }
                for delta in [RpeDelta::Metres(1.0), RpeDelta::Frames(7)] {
                    for all_pairs in [false, true] {
                        let stats = rpe(&flight, &flight, alignment, delta, relation, all_pairs)
                            .expect("evaluates");
                        assert!(stats.count > 0);
                        assert!(
                            stats.max.abs() < 1e-9,
                            "RPE {alignment:?} {delta}: {stats:?}"
                        );
                        cases += 1;
                    }
                }
            }
        }
        assert_eq!(cases, 32, "every combination ran");
    }

    #[test]
    fn a_one_metre_offset_is_removed_by_se3_and_origin_alignment_only() {
        let reference = random_flight(200, 2);
        let offset = Similarity {
            translation: Vector3::new(1.0, 0.0, 0.0),
            ..Similarity::identity()
        };
        let estimate = transformed(&reference, &offset);
        let unaligned = ape(
            &reference,
            &estimate,
            Alignment::None,
            PoseRelation::TranslationPart,
        )
        .expect("evaluates");
        for value in [
            unaligned.rmse,
            unaligned.mean,
            unaligned.median,
            unaligned.min,
            unaligned.max,
        ] {
            assert_close(value, 1.0, 1e-12, "unaligned ATE");
        }
        assert!(unaligned.std < 1e-12);
        assert_close(unaligned.sse, 200.0, 1e-9, "sse");
        for alignment in [Alignment::Se3, Alignment::Origin, Alignment::Sim3] {
            let aligned = ape(
                &reference,
                &estimate,
                alignment,
                PoseRelation::TranslationPart,
            )
            .expect("evaluates");
            assert!(aligned.max < 1e-9, "{alignment:?}: {aligned:?}");
        }
        let transform = alignment_transform(&reference, &estimate, Alignment::Se3).expect("aligns");
        assert!((transform.translation + offset.translation).norm() < 1e-9);
        assert!(transform.rotation.angle() < 1e-9);
    }

    #[test]
    fn a_constant_ten_degree_body_rotation_reads_ten_degrees() {
        let reference = random_flight(100, 3);
        let estimate: Vec<PoseStamped> = reference
            .iter()
            .map(|p| PoseStamped {
                world_from_body: p.world_from_body
                    * SE3::from_parts(Translation3::identity(), rotation_z_deg(10.0)),
                ..*p
            })
            .collect();
        let stats = ape(
            &reference,
            &estimate,
            Alignment::None,
            PoseRelation::RotationAngleDeg,
        )
        .expect("evaluates");
        assert_close(stats.min, 10.0, 1e-9, "min");
        assert_close(stats.max, 10.0, 1e-9, "max");
        assert_close(stats.rmse, 10.0, 1e-9, "rmse");
        let translation = ape(
            &reference,
            &estimate,
            Alignment::None,
            PoseRelation::TranslationPart,
        )
        .expect("evaluates");
        assert!(translation.max < 1e-12);
    }

    #[test]
    fn a_rotation_of_the_whole_estimate_about_the_origin_is_undone_by_se3_alignment() {
        let reference = random_flight(200, 4);
        let rotated = Similarity {
            rotation: UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 10f64.to_radians()),
            ..Similarity::identity()
        };
        let estimate = transformed(&reference, &rotated);
        let unaligned = ape(
            &reference,
            &estimate,
            Alignment::None,
            PoseRelation::RotationAngleDeg,
        )
        .expect("evaluates");
        assert_close(unaligned.mean, 10.0, 1e-9, "unaligned rotation error");
        for relation in RELATIONS {
            let aligned = ape(&reference, &estimate, Alignment::Se3, relation).expect("evaluates");
            assert!(aligned.max < 1e-9, "{relation:?}: {aligned:?}");
        }
        let transform = alignment_transform(&reference, &estimate, Alignment::Se3).expect("aligns");
        assert!(transform.rotation.angle_to(&rotated.rotation.inverse()) < 1e-12);
    }

    #[test]
    fn sim3_alignment_recovers_a_scale_of_two() {
        let reference = random_flight(200, 5);
        // The estimate is the reference at half size, turned and moved.
        let shrink = Similarity {
            rotation: rotation_z_deg(-35.0),
            translation: Vector3::new(3.0, -2.0, 1.0),
            scale: 0.5,
        };
        let estimate = transformed(&reference, &shrink);
        let transform =
            alignment_transform(&reference, &estimate, Alignment::Sim3).expect("aligns");
        assert_close(transform.scale, 2.0, 1e-9, "scale");
        let sim3 = ape(
            &reference,
            &estimate,
            Alignment::Sim3,
            PoseRelation::TranslationPart,
        )
        .expect("evaluates");
        assert!(sim3.max < 1e-9, "{sim3:?}");
        let se3 = ape(
            &reference,
            &estimate,
            Alignment::Se3,
            PoseRelation::TranslationPart,
        )
        .expect("evaluates");
        assert!(
            se3.rmse > 0.1,
            "a rigid alignment cannot undo a scale: {se3:?}"
        );
        // Rotation errors after a similarity alignment vanish too.
        let angles = ape(
            &reference,
            &estimate,
            Alignment::Sim3,
            PoseRelation::RotationAngleDeg,
        )
        .expect("evaluates");
        assert!(angles.max < 1e-9);
    }

    #[test]
    fn umeyama_recovers_random_similarities_from_noise_free_points() {
        let mut cases = 0;
        for seed in 0..300 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let count = rng.random_range(3..40);
            let source: Vec<Vector3<f64>> = (0..count)
                .map(|_| Vector3::from_fn(|_, _| rng.random_range(-10.0..10.0)))
                .collect();
            let truth = Similarity {
                rotation: random_rotation(&mut rng),
                translation: Vector3::from_fn(|_, _| rng.random_range(-100.0..100.0)),
                scale: 10f64.powf(rng.random_range(-1.0..1.0)),
            };
            let target: Vec<Vector3<f64>> =
                source.iter().map(|p| truth.transform_point(p)).collect();
            let found = umeyama(&source, &target, true).expect("random points span space");
            assert!(
                found.rotation.angle_to(&truth.rotation) < 1e-9,
                "seed {seed}"
            );
            assert_close(found.scale, truth.scale, 1e-9 * truth.scale, "scale");
            assert!(
                (found.translation - truth.translation).norm() < 1e-8,
                "seed {seed}"
            );
            let rigid_target: Vec<Vector3<f64>> = source
                .iter()
                .map(|p| {
                    Similarity {
                        scale: 1.0,
                        ..truth
                    }
                    .transform_point(p)
                })
                .collect();
            let rigid = umeyama(&source, &rigid_target, false).expect("aligns");
            assert!(
                rigid.rotation.angle_to(&truth.rotation) < 1e-9,
                "seed {seed}"
            );
            assert_eq!(rigid.scale, 1.0);
            cases += 1;
        }
        assert!(cases >= 300, "the property needs cases");
    }

    #[test]
    fn umeyama_returns_a_rotation_for_mirrored_points_and_refuses_degenerate_ones() {
        // A mirror image cannot be reached by a rotation; the reflection fix
        // (S = diag(1, 1, -1)) still gives a proper rotation.
        let source = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 2.0, 0.0),
            Vector3::new(0.0, 0.0, 3.0),
        ];
        let mirrored: Vec<Vector3<f64>> = source
            .iter()
            .map(|p| Vector3::new(p.x, p.y, -p.z))
            .collect();
        let found = umeyama(&source, &mirrored, false).expect("aligns");
        let matrix = found.rotation.to_rotation_matrix().into_inner();
        assert_close(matrix.determinant(), 1.0, 1e-12, "det R");
        // Planar points (rank 2) are enough, collinear ones are not.
        assert!(umeyama(&source[..3], &source[..3], true).is_ok());
        let line = [Vector3::zeros(), Vector3::x(), Vector3::x() * 2.0];
        assert!(matches!(
            umeyama(&line, &line, false),
            Err(TrajectoryError::DegenerateAlignment { .. })
        ));
        assert_eq!(umeyama(&[], &[], false), Err(TrajectoryError::Empty));
        assert_eq!(
            umeyama(&source, &source[..2], false),
            Err(TrajectoryError::PointCountMismatch {
                source_points: 4,
                target_points: 2
            })
        );
    }

    /// Hand-worked against evo's formulas (metrics.APE, PE.get_statistic):
    /// positions ref (0,0,0) (1,0,0) (1,1,0), est (0,0,0.1) (1.2,0,0)
    /// (1,1,-0.2), no alignment: errors |p_est - p_ref| = 0.1, 0.2, 0.2;
    /// sse = 0.01 + 0.04 + 0.04 = 0.09; rmse = sqrt(0.09 / 3) = sqrt(0.03)
    /// = 0.17320508075688773; mean = 0.5 / 3 = 0.16666666666666666; median
    /// 0.2; std = sqrt(((0.1 - 1/6)^2 + 2 (0.2 - 1/6)^2) / 3) = sqrt(1/450)
    /// = 0.04714045207910317; min 0.1; max 0.2.
    #[test]
    fn ape_statistics_match_evo_worked_by_hand() {
        let identity = SO3::identity();
        let reference = [
            pose(0, Vector3::new(0.0, 0.0, 0.0), identity),
            pose(1, Vector3::new(1.0, 0.0, 0.0), identity),
            pose(2, Vector3::new(1.0, 1.0, 0.0), identity),
        ];
        let estimate = [
            pose(0, Vector3::new(0.0, 0.0, 0.1), identity),
            pose(1, Vector3::new(1.2, 0.0, 0.0), identity),
            pose(2, Vector3::new(1.0, 1.0, -0.2), identity),
        ];
        let stats = ape(
            &reference,
            &estimate,
            Alignment::None,
            PoseRelation::TranslationPart,
        )
        .expect("evaluates");
        assert_eq!(stats.count, 3);
        assert_close(stats.sse, 0.09, 1e-15, "sse");
        assert_close(stats.rmse, 0.17320508075688773, 1e-15, "rmse");
        assert_close(stats.mean, 0.16666666666666666, 1e-15, "mean");
        assert_close(stats.median, 0.2, 1e-15, "median");
        assert_close(stats.std, 0.04714045207910317, 1e-15, "std");
        assert_close(stats.min, 0.1, 1e-15, "min");
        assert_close(stats.max, 0.2, 1e-15, "max");
        // numpy's median of an even count averages the middle two.
        let even = ErrorStats::from_errors(&[4.0, 1.0, 3.0, 2.0]).expect("non-empty");
        assert_eq!(even.median, 2.5);
        assert_eq!(ErrorStats::from_errors(&[]), None);
    }

    /// A straight reference, 0.25 m per pose along x; the estimate travels
    /// the same 0.25 m per pose but turns 0.25 degrees about z after every
    /// step, a drift of 1 degree per metre. Over the 4-pose pairs of a
    /// 0.99 m delta, `E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)` has rotation
    /// 4 x 0.25 = 1 degree and translation `0.25 sum_k (cos k d, sin k d) -
    /// (1, 0)`, k = 0..3, d = 0.25 degrees.
    #[test]
    fn rpe_of_a_constant_heading_drift_per_metre_is_the_known_value() {
        let step = 0.25;
        let turn = 0.25f64.to_radians();
        let identity = SO3::identity();
        let reference: Vec<PoseStamped> = (0..41)
            .map(|k| pose(k * 1_000, Vector3::new(step * k as f64, 0.0, 0.0), identity))
            .collect();
        let mut estimate = vec![reference[0]];
        let increment = SE3::from_parts(
            Translation3::new(step, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn),
        );
        for k in 1..41 {
            let previous = estimate[k - 1].world_from_body;
            estimate.push(PoseStamped {
                timestamp_ns: reference[k].timestamp_ns,
                world_from_body: previous * increment,
            });
        }
        let (sum_cos, sum_sin) = (0..4).fold((0.0, 0.0), |(c, s), k| {
            let angle = turn * k as f64;
            (c + angle.cos(), s + angle.sin())
        });
        let translation_error = ((step * sum_cos - 1.0).powi(2) + (step * sum_sin).powi(2)).sqrt();
        assert_eq!(
            rpe_pairs(&estimate, RpeDelta::Metres(0.99), false).expect("pairs")[..2],
            [(0, 4), (4, 8)]
        );
        for (delta, all_pairs, pairs) in [
            (RpeDelta::Metres(0.99), false, 10),
            (RpeDelta::Metres(0.99), true, 37),
            (RpeDelta::Frames(4), false, 10),
            (RpeDelta::Frames(4), true, 37),
        ] {
            let angle = rpe(
                &reference,
                &estimate,
                Alignment::None,
                delta,
                PoseRelation::RotationAngleDeg,
                all_pairs,
            )
            .expect("evaluates");
            assert_eq!(angle.count, pairs, "{delta} all pairs {all_pairs}");
            assert_close(angle.min, 1.0, 1e-9, "rotation drift min");
            assert_close(angle.max, 1.0, 1e-9, "rotation drift max");
            let translation = rpe(
                &reference,
                &estimate,
                Alignment::None,
                delta,
                PoseRelation::TranslationPart,
                all_pairs,
            )
            .expect("evaluates");
            assert_close(
                translation.min,
                translation_error,
                1e-12,
                "translation drift",
            );
            assert_close(
                translation.max,
                translation_error,
                1e-12,
                "translation drift",
            );
        }
        assert!(translation_error > 1e-3, "the known value is not trivial");
    }

    #[test]
    fn rpe_refuses_bad_deltas_and_deltas_without_pairs() {
        let flight = random_flight(10, 6);
        for delta in [
            RpeDelta::Frames(0),
            RpeDelta::Metres(-1.0),
            RpeDelta::Metres(f64::NAN),
        ] {
            let err = rpe_pairs(&flight, delta, false).expect_err("refused");
            assert!(matches!(err, TrajectoryError::InvalidDelta { .. }), "{err}");
        }
        let err = rpe_pairs(&flight, RpeDelta::Metres(1e6), false).expect_err("too long");
        assert!(matches!(err, TrajectoryError::NoPairs { .. }));
        assert!(err.to_string().contains("1000000 m"), "{err}");
        assert!(rpe_pairs(&flight, RpeDelta::Frames(10), true).is_err());
        assert_eq!(
            rpe_pairs(&flight, RpeDelta::Frames(3), false).expect("pairs"),
            [(0, 3), (3, 6), (6, 9)]
        );
        // A delta of 0 m pairs every pose with the next, as in evo.
        assert_eq!(
            rpe_pairs(&flight, RpeDelta::Metres(0.0), false)
                .expect("pairs")
                .len(),
            9
        );
        let err = ape(
            &flight,
            &flight[1..],
            Alignment::None,
            PoseRelation::TranslationPart,
        )
        .expect_err("unpaired");
        assert_eq!(
            err,
            TrajectoryError::LengthMismatch {
                reference: 10,
                estimate: 9
            }
        );
    }

    fn at(timestamp_ns: i64) -> PoseStamped {
        pose(timestamp_ns, Vector3::zeros(), SO3::identity())
    }

    fn stamps(times_ns: &[i64]) -> Vec<PoseStamped> {
        times_ns.iter().map(|&t| at(t)).collect()
    }

    #[test]
    fn association_matches_jittered_stamps_and_drops_poses_across_a_gap() {
        const MS: i64 = 1_000_000;
        // Reference at 200 Hz over 2 s, with no poses between 1.0 s and 1.2 s.
        let reference: Vec<PoseStamped> = (0..=400)
            .map(|k| k * 5 * MS)
            .filter(|&t| !(1_000 * MS < t && t < 1_200 * MS))
            .map(at)
            .collect();
        // Estimate at 20 Hz, each stamp jittered by up to 2 ms.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let estimate: Vec<PoseStamped> = (0..40)
            .map(|k| at(k * 50 * MS + rng.random_range(-2 * MS..=2 * MS)))
            .collect();
        let pairs = associate(&reference, &estimate, DEFAULT_MAX_TIME_DIFF_NS).expect("associates");
        // Poses at 1.05, 1.10 and 1.15 s are 50 ms or more from any reference pose.
        assert_eq!(pairs.len(), 40 - 3);
        let matched: Vec<usize> = pairs.iter().map(|&(_, e)| e).collect();
        assert!(!matched.contains(&21) && !matched.contains(&22) && !matched.contains(&23));
        for &(r, e) in &pairs {
            let diff = reference[r].timestamp_ns.abs_diff(estimate[e].timestamp_ns);
            assert!(
                diff <= 5 * MS as u64 / 2,
                "nearest of a 5 ms grid: {diff} ns"
            );
        }
        let synced = associate_trajectories(&reference, &estimate, DEFAULT_MAX_TIME_DIFF_NS)
            .expect("associates");
        assert_eq!(synced.reference.len(), 37);
        assert_eq!(synced.estimate.len(), 37);
    }

    #[test]
    fn association_follows_evo_on_ties_bounds_and_which_side_drives() {
        const MS: i64 = 1_000_000;
        let reference = stamps(&[0, 5 * MS, 10 * MS]);
        // Halfway between two reference poses: the earlier wins.
        assert_eq!(
            associate(&reference, &stamps(&[2_500_000]), MS * 10),
            Ok(vec![(0, 0)])
        );
        // The bound is inclusive.
        let reference = stamps(&[0]);
        assert_eq!(
            associate(&reference, &stamps(&[10 * MS]), 10 * MS),
            Ok(vec![(0, 0)])
        );
        assert_eq!(
            associate(&reference, &stamps(&[10 * MS + 1]), 10 * MS),
            Ok(vec![])
        );
        assert_eq!(associate(&reference, &stamps(&[0]), -1), Ok(vec![]));
        // The shorter trajectory drives, and poses of the longer one may be
        // matched twice.
        let reference = stamps(&[0, 100 * MS, 200 * MS]);
        assert_eq!(
            associate(&reference, &stamps(&[-4 * MS, 4 * MS]), 10 * MS),
            Ok(vec![(0, 0), (0, 1)])
        );
        let reference = stamps(&[0, 100 * MS]);
        let longer = stamps(&[0, MS, 2 * MS]);
        assert_eq!(associate(&reference, &longer, 10 * MS), Ok(vec![(0, 0)]));
        let err = associate(&stamps(&[0, 0]), &longer, 10 * MS).expect_err("duplicate stamp");
        assert!(
            err.to_string()
                .contains("reference timestamps must strictly increase"),
            "{err}"
        );
        assert_eq!(
            associate_trajectories(&stamps(&[0]), &stamps(&[MS * 20]), 10 * MS),
            Err(TrajectoryError::NoMatches {
                max_diff_ns: 10 * MS
            })
        );
    }

    /// The estimate the evo numbers of [`EVO_RESULTS`] were computed on,
    /// built from the reference: every seventh pose dropped, stamps moved by
    /// +3 or -2 ms, positions perturbed by up to 2 cm, then scaled by 1.3,
    /// turned 0.5 rad about z and moved; each body rotated by up to 0.02 rad
    /// about x. (The same formulas in Python, with `math.sin`, wrote the TUM
    /// file evo read.)
    fn perturbed_estimate(reference: &[PoseStamped]) -> Vec<PoseStamped> {
        let world = Similarity {
            rotation: SO3::new_unchecked(Quaternion::new(0.25f64.cos(), 0.0, 0.0, 0.25f64.sin())),
            translation: Vector3::new(2.0, -1.0, 0.5),
            scale: 1.3,
        };
        reference
            .iter()
            .enumerate()
            .filter(|(i, _)| i % 7 != 3)
            .map(|(i, p)| {
                let x = i as f64;
                let noise = Vector3::new(
                    0.02 * (0.37 * x).sin(),
                    0.02 * (0.11 * x).cos(),
                    0.02 * (0.23 * x + 1.0).sin(),
                );
                let half = 0.01 * (0.05 * x).sin();
                let body = SO3::new_unchecked(Quaternion::new(half.cos(), half.sin(), 0.0, 0.0));
                PoseStamped {
                    timestamp_ns: p.timestamp_ns + if i % 2 == 0 { 3_000_000 } else { -2_000_000 },
                    world_from_body: world.transform_pose(&SE3::from_parts(
                        Translation3::from(p.world_from_body.translation.vector + noise),
                        p.world_from_body.rotation * body,
                    )),
                }
            })
            .collect()
    }

    /// Numbers from evo 1.38.1 (`evo.main_ape.ape`, `evo.main_rpe.rpe` after
    /// `sync.associate_trajectories(max_diff=0.01)`, as the command line runs
    /// them) on EuRoC V1_01_easy and the estimate of [`perturbed_estimate`]
    /// written as a TUM file: (case, alignment, relation, RPE delta and all
    /// pairs or APE, count, rmse, mean, median, std, min, max).
    #[allow(clippy::type_complexity)]
    #[rustfmt::skip]
    const EVO_RESULTS: [(&str, Alignment, PoseRelation, Option<(RpeDelta, bool)>, usize, [f64; 6]); 10] = [
        ("ape -r trans_part", Alignment::None, PoseRelation::TranslationPart, None, 2481,
            [2.4814353454941096, 2.319464013575506, 2.4436960712196316, 0.8818208795416879, 0.9153028572319182, 4.1165412390869776]),
        ("ape -a", Alignment::Se3, PoseRelation::TranslationPart, None, 2481,
            [0.5571853457977417, 0.5125731085238946, 0.5240613705450972, 0.2184589617980932, 0.07065189407288146, 1.079644477573164]),
        ("ape -as", Alignment::Sim3, PoseRelation::TranslationPart, None, 2481,
            [0.024502032155754153, 0.023884591627071322, 0.024448727738460508, 0.005465881682733785, 0.002677460945177265, 0.03466428623760224]),
        ("ape -a -r angle_deg", Alignment::Se3, PoseRelation::RotationAngleDeg, None, 2481,
            [0.8097231204668025, 0.7285367033622956, 0.8080637407488649, 0.3533918556963281, 0.0018255283927848583, 1.1467186197377186]),
        ("ape --align_origin", Alignment::Origin, PoseRelation::TranslationPart, None, 2481,
            [0.8266201285163755, 0.717291400480375, 0.75811071403606, 0.41084532815322555, 4.965068306494546e-16, 1.6156645145221225]),
        ("rpe --delta 1 --delta_unit m", Alignment::None, PoseRelation::TranslationPart, Some((RpeDelta::Metres(1.0), false)), 77,
            [0.20556378868526365, 0.19893117133422406, 0.21068349139592002, 0.05179633471813754, 0.03683080054397285, 0.2750386217658848]),
        ("rpe -as -r angle_deg --delta 1 --delta_unit m", Alignment::Sim3, PoseRelation::RotationAngleDeg, Some((RpeDelta::Metres(1.0), false)), 60,
            [1.2704506647704843, 1.1352961248956066, 1.2781150222880944, 0.5702171519805285, 0.05309666106935844, 2.2759558337770294]),
        ("rpe --delta 10 --delta_unit f --all_pairs", Alignment::None, PoseRelation::TranslationPart, Some((RpeDelta::Frames(10), true)), 2471,
            [0.09357889271369335, 0.08640249739031673, 0.08308402178591973, 0.03593908187805077, 0.0037873243763516095, 0.2124448616999016]),
        ("rpe -as --delta 2 --delta_unit m --all_pairs", Alignment::Sim3, PoseRelation::TranslationPart, Some((RpeDelta::Metres(2.0), true)), 2326,
            [0.03927978215082385, 0.03615174185659422, 0.03644136667050173, 0.015360756705004933, 0.002880567632998903, 0.0838871626307235]),
        ("rpe --delta 10 --delta_unit f", Alignment::None, PoseRelation::TranslationPart, Some((RpeDelta::Frames(10), false)), 248,
            [0.09332176181231679, 0.08581696605189587, 0.08112202068128409, 0.03666605467462431, 0.014563078925254238, 0.20113263631650663]),
    ];

    #[test]
    fn metrics_match_evo_on_a_real_flight() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/trajectories/euroc_mav_V1_01_easy.txt"
        );
        let reference = crate::formats::tum::read_tum(path).expect("the V1_01 file reads");
        let estimate = perturbed_estimate(&reference);
        let synced = associate_trajectories(&reference, &estimate, DEFAULT_MAX_TIME_DIFF_NS)
            .expect("associates");
        assert_eq!(synced.reference.len(), 2481);
        for (case, alignment, relation, rpe_case, count, expected) in EVO_RESULTS {
            let stats = match rpe_case {
                None => ape(&synced.reference, &synced.estimate, alignment, relation),
                Some((delta, all_pairs)) => rpe(
                    &synced.reference,
                    &synced.estimate,
                    alignment,
                    delta,
                    relation,
                    all_pairs,
                ),
            }
            .unwrap_or_else(|e| panic!("{case}: {e}"));
            assert_eq!(stats.count, count, "{case}");
            let got = [
                stats.rmse,
                stats.mean,
                stats.median,
                stats.std,
                stats.min,
                stats.max,
            ];
            for (name, (got, want)) in ["rmse", "mean", "median", "std", "min", "max"]
                .iter()
                .zip(got.iter().zip(expected))
            {
                assert_close(
                    *got,
                    want,
                    1e-9 * want.abs().max(1e-3),
                    &format!("{case} {name}"),
                );
            }
            assert_close(
                stats.sse,
                stats.rmse * stats.rmse * count as f64,
                1e-9 * stats.sse,
                "sse",
            );
        }
    }
}
