//! The evaluation of one estimated trajectory against its reference, as
//! `muse score` prints it and the scenario suites check it: accuracy
//! (ATE, RPE, as evo computes them) and, with covariances, consistency
//! (NEES).

use nalgebra::Matrix6;

use super::nees::{NeesError, NeesReport, nees_report, reference_at_estimate_origin};
use super::trajectory::{
    Alignment, AssociatedTrajectories, ErrorStats, PoseRelation, RpeDelta, TrajectoryError, ape,
    associate_trajectories, rpe,
};
use crate::data::PoseStamped;

/// What to evaluate and how.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationOptions {
    /// Largest time difference of an associated pair, ns.
    pub max_diff_ns: i64,
    /// Path lengths of the RPE, metres.
    pub rpe_deltas_m: Vec<f64>,
    /// Estimates earlier than this after the first estimate are left out
    /// of the NEES, seconds: a filter's first poses are its own origin,
    /// with no position or heading uncertainty to judge.
    pub nees_skip_s: f64,
}

impl Default for EvaluationOptions {
    fn default() -> Self {
        Self {
            max_diff_ns: 10_000_000,
            rpe_deltas_m: vec![1.0, 2.0, 5.0, 10.0],
            nees_skip_s: 1.0,
        }
    }
}

/// The RPE over one path length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RpeEntry {
    /// Path length between the two poses of a pair, metres.
    pub delta_m: f64,
    /// Translation error of the pairs, metres.
    pub translation: ErrorStats,
    /// Rotation error of the pairs, degrees.
    pub rotation_deg: ErrorStats,
}

/// The evaluation of a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Associated pose pairs.
    pub pairs: usize,
    /// Length of the reference path over the associated poses, metres.
    pub distance_m: f64,
    /// Duration covered by the associated poses, seconds.
    pub duration_s: f64,
    /// Position error after the rigid (Umeyama) alignment, metres: its
    /// `rmse` is the usual ATE.
    pub ate_se3: ErrorStats,
    /// Position error after aligning the first poses (`--align_origin`),
    /// metres: the drift from the start.
    pub ate_origin: ErrorStats,
    /// Rotation error after the rigid alignment, degrees.
    pub rotation_se3_deg: ErrorStats,
    /// RPE at each path length the trajectory is long enough for.
    pub rpe: Vec<RpeEntry>,
    /// Consistency of the covariances, when given: the reference is put on
    /// the estimate's first pose in position and heading
    /// ([`reference_at_estimate_origin`]).
    pub nees: Option<NeesReport>,
}

/// Errors of an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvaluationError {
    /// Association or alignment failed.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// The covariances could not be judged.
    #[error(transparent)]
    Nees(#[from] NeesError),
    /// An estimate pose has no covariance of the same timestamp.
    #[error("the estimate pose at {timestamp_ns} ns has no covariance with that timestamp")]
    MissingCovariance {
        /// The pose's time, ns.
        timestamp_ns: i64,
    },
    /// Too few estimates remain for the NEES after the skipped start.
    #[error("no estimate is left for the NEES after skipping the first {skip_s} s")]
    NothingAfterSkip {
        /// The skipped start, seconds.
        skip_s: f64,
    },
}

/// Evaluates `estimate` against `reference`. `covariances`, when given,
/// holds one `(timestamp_ns, covariance)` per estimate pose, matched by
/// timestamp (the covariance of `xi`, `T_true = exp(xi) T_est`, world
/// frame, as [`super::nees`] defines it).
pub fn evaluate(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    covariances: Option<&[(i64, Matrix6<f64>)]>,
    options: &EvaluationOptions,
) -> Result<Evaluation, EvaluationError> {
    let AssociatedTrajectories {
        reference: matched_reference,
        estimate: matched_estimate,
    } = associate_trajectories(reference, estimate, options.max_diff_ns)?;
    let position = |pose: &PoseStamped| pose.world_from_body.translation.vector;
    let distance_m = matched_reference
        .windows(2)
        .map(|pair| (position(&pair[1]) - position(&pair[0])).norm())
        .sum();
    let duration_s = (matched_reference[matched_reference.len() - 1].timestamp_ns
        - matched_reference[0].timestamp_ns) as f64
        * 1e-9;
    let ate = |alignment, relation| ape(&matched_reference, &matched_estimate, alignment, relation);
    let rpe = options
        .rpe_deltas_m
        .iter()
        .filter(|&&delta_m| delta_m < distance_m)
        .map(|&delta_m| {
            let of = |relation| {
                let delta = RpeDelta::Metres(delta_m);
                rpe(
                    &matched_reference,
                    &matched_estimate,
                    Alignment::None,
                    delta,
                    relation,
                    true,
                )
            };
            Ok(RpeEntry {
                delta_m,
                translation: of(PoseRelation::TranslationPart)?,
                rotation_deg: of(PoseRelation::RotationAngleDeg)?,
            })
        })
        .collect::<Result<Vec<_>, TrajectoryError>>()?;
    let nees = covariances
        .map(|covariances| nees_of(&matched_reference, &matched_estimate, covariances, options))
        .transpose()?;
    Ok(Evaluation {
        pairs: matched_reference.len(),
        distance_m,
        duration_s,
        ate_se3: ate(Alignment::Se3, PoseRelation::TranslationPart)?,
        ate_origin: ate(Alignment::Origin, PoseRelation::TranslationPart)?,
        rotation_se3_deg: ate(Alignment::Se3, PoseRelation::RotationAngleDeg)?,
        rpe,
        nees,
    })
}

/// The NEES of the associated estimates after the skipped start.
fn nees_of(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    covariances: &[(i64, Matrix6<f64>)],
    options: &EvaluationOptions,
) -> Result<NeesReport, EvaluationError> {
    let anchored = reference_at_estimate_origin(reference, estimate)?;
    let skip_until_ns = estimate[0].timestamp_ns + (options.nees_skip_s * 1e9).round() as i64;
    let mut kept_reference = Vec::new();
    let mut kept_estimate = Vec::new();
    let mut kept_covariance = Vec::new();
    for (reference, estimate) in anchored.iter().zip(estimate) {
        if estimate.timestamp_ns < skip_until_ns {
            continue;
        }
        let index = covariances.partition_point(|(t, _)| *t < estimate.timestamp_ns);
        match covariances.get(index) {
            Some((t, covariance)) if *t == estimate.timestamp_ns => {
                kept_reference.push(*reference);
                kept_estimate.push(*estimate);
                kept_covariance.push(*covariance);
            }
            _ => {
                return Err(EvaluationError::MissingCovariance {
                    timestamp_ns: estimate.timestamp_ns,
                });
            }
        }
    }
    if kept_estimate.is_empty() {
        return Err(EvaluationError::NothingAfterSkip {
            skip_s: options.nees_skip_s,
        });
    }
    Ok(nees_report(
        &kept_reference,
        &kept_estimate,
        &kept_covariance,
    )?)
}
