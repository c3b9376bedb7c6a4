//! Filter consistency: the normalised estimation error squared (NEES) of
//! 6-DoF pose estimates with covariance (Bar-Shalom, Li and Kirubarajan,
//! *Estimation with Applications to Tracking and Navigation*, 2001, section
//! 5.4.2), and the chi-square distribution it is judged against.
//!
//! # Error convention (the MUSE paper's, used across this project)
//!
//! The pose error is `T_err = T_gt * T_est^-1` and its tangent
//! `xi = lie::se3::log(T_err) = [rho; phi]` (rho in m, phi in rad,
//! translation first): a left perturbation in the world frame,
//! `T_gt = exp(xi) * T_est`. A covariance `Sigma` (6x6, the same order and
//! units: m^2, m rad, rad^2) states the estimator's belief about `xi`, and
//! `NEES = xi^T Sigma^-1 xi`. For a consistent estimator with
//! `xi ~ N(0, Sigma)` the NEES is chi-square with 6 degrees of freedom: mean
//! 6, 95 % of samples in `[1.237, 14.449]`; the mean of `N` independent
//! samples times `N` is chi-square with `6 N` degrees of freedom, which
//! [`mean_nees_band`] turns into the band the mean should fall in.
//!
//! A VIO's world frame is not the ground truth's: move the reference into
//! the estimate's world first ([`reference_in_estimate_world`]), so that the
//! estimate and its covariance stay as the estimator stated them.

use nalgebra::{Cholesky, Matrix6, Translation3, Vector3, Vector6};

use super::trajectory::{self, ErrorStats, TrajectoryError};
use crate::data::PoseStamped;
use crate::lie::{SE3, SO3, se3};

/// Degrees of freedom of a pose error, `[rho; phi]`.
pub const POSE_DOF: usize = 6;

/// Relative asymmetry `|Sigma_ij - Sigma_ji| / max |Sigma|` above which a
/// covariance is refused: far above the rounding of `F P F^T + Q`, far below
/// anything meaningful.
const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// What is wrong with one covariance matrix.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CovarianceProblem {
    /// An entry is NaN or infinite.
    #[error("has a non-finite entry at ({row}, {column})")]
    NotFinite {
        /// 0-based row.
        row: usize,
        /// 0-based column.
        column: usize,
    },
    /// The matrix is not symmetric to 1e-9 of its largest
    /// entry.
    #[error(
        "is not symmetric: entries ({row}, {column}) and ({column}, {row}) differ by {difference:e}"
    )]
    NotSymmetric {
        /// 0-based row of the worst pair.
        row: usize,
        /// 0-based column of the worst pair.
        column: usize,
        /// Their absolute difference.
        difference: f64,
    },
    /// The Cholesky factorisation fails: an eigenvalue is zero or negative.
    #[error("is not positive definite (its Cholesky factorisation fails)")]
    NotPositiveDefinite,
}

/// Why a NEES could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NeesError {
    /// One pose's covariance cannot be inverted.
    #[error("the covariance at {timestamp_ns} ns {problem}")]
    BadCovariance {
        /// The estimate pose's timestamp, nanoseconds.
        timestamp_ns: i64,
        /// What is wrong with it.
        problem: CovarianceProblem,
    },
    /// The inputs do not pair one to one.
    #[error(
        "got {reference} reference poses, {estimate} estimate poses and {covariances} covariances; associate them first so that entry i of each belongs together"
    )]
    LengthMismatch {
        /// Reference poses.
        reference: usize,
        /// Estimate poses.
        estimate: usize,
        /// Covariances.
        covariances: usize,
    },
    /// Nothing to evaluate.
    #[error("no poses to evaluate")]
    Empty,
    /// Aligning the reference to the estimate failed.
    #[error("cannot align the reference to the estimate: {0}")]
    Alignment(#[from] TrajectoryError),
}

/// The pose error `xi = log(T_gt * T_est^-1)` in `[rho; phi]` (rho in m, phi
/// in rad): the left, world-frame perturbation with
/// `world_from_body_true = exp(xi) * world_from_body_estimate`.
pub fn pose_error(world_from_body_true: &SE3, world_from_body_estimate: &SE3) -> Vector6<f64> {
    se3::log(&(world_from_body_true * world_from_body_estimate.inverse()))
}

/// The NEES `xi^T Sigma^-1 xi` of one error `xi` (`[rho; phi]`, m and rad)
/// under its covariance `Sigma` (same order; m^2, m rad, rad^2), by a
/// Cholesky solve `|L^-1 xi|^2`, so the result is never negative.
pub fn nees(error: &Vector6<f64>, covariance: &Matrix6<f64>) -> Result<f64, CovarianceProblem> {
    let cholesky = factorise(covariance)?;
    let whitened = cholesky
        .l_dirty()
        .solve_lower_triangular(error)
        .ok_or(CovarianceProblem::NotPositiveDefinite)?;
    Ok(whitened.norm_squared())
}

/// The Cholesky factorisation of a covariance, refused with the reason when
/// an entry is not finite, it is not symmetric to [`SYMMETRY_TOLERANCE`], or
/// it is not positive definite.
pub(crate) fn factorise(
    covariance: &Matrix6<f64>,
) -> Result<Cholesky<f64, nalgebra::U6>, CovarianceProblem> {
    let mut largest = 0.0f64;
    for ((row, column), value) in covariance
        .iter()
        .enumerate()
        .map(|(i, v)| ((i % 6, i / 6), v))
    {
        if !value.is_finite() {
            return Err(CovarianceProblem::NotFinite { row, column });
        }
        largest = largest.max(value.abs());
    }
    let mut worst = (0, 0, 0.0f64);
    for row in 0..6 {
        for column in row + 1..6 {
            let difference = (covariance[(row, column)] - covariance[(column, row)]).abs();
            if difference > worst.2 {
                worst = (row, column, difference);
            }
        }
    }
    let (row, column, difference) = worst;
    if difference > SYMMETRY_TOLERANCE * largest {
        return Err(CovarianceProblem::NotSymmetric {
            row,
            column,
            difference,
        });
    }
    Cholesky::new(*covariance).ok_or(CovarianceProblem::NotPositiveDefinite)
}

/// A two-sided confidence interval for a (mean) NEES.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeesBand {
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
}

impl NeesBand {
    /// Whether `value` lies in `[lower, upper]`.
    pub fn contains(&self, value: f64) -> bool {
        self.lower <= value && value <= self.upper
    }
}

/// The two-sided `confidence` band of the mean of `samples` independent NEES
/// values of `dof` degrees of freedom each, for a consistent estimator:
/// `[Q(a), Q(1 - a)] / samples` with `a = (1 - confidence) / 2` and `Q` the
/// chi-square quantile with `dof * samples` degrees of freedom (exact, by
/// [`chi_square_quantile`]). One sample of a pose error at 95 % gives
/// `[1.2373, 14.4494]`. `None` when `samples` or `dof` is 0 or `confidence`
/// is not in `(0, 1)`.
pub fn mean_nees_band(samples: usize, dof: usize, confidence: f64) -> Option<NeesBand> {
    if samples == 0 || dof == 0 || !(confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    let total_dof = (dof * samples) as f64;
    let tail = (1.0 - confidence) / 2.0;
    let n = samples as f64;
    Some(NeesBand {
        lower: chi_square_quantile(tail, total_dof)? / n,
        upper: chi_square_quantile(1.0 - tail, total_dof)? / n,
    })
}

/// The NEES of a run of pose estimates.
#[derive(Debug, Clone, PartialEq)]
pub struct NeesReport {
    /// Mean NEES (6 for a consistent estimator).
    pub mean: f64,
    /// Median NEES (5.348 for a consistent estimator, the chi-square(6)
    /// median).
    pub median: f64,
    /// Number of poses.
    pub count: usize,
    /// Fraction of poses whose NEES lies in the per-sample two-sided 95 %
    /// band of chi-square(6), `[1.2373, 14.4494]` (0.95 for a consistent
    /// estimator; less above means over-confidence, less below
    /// under-confidence).
    pub fraction_inside_95: f64,
    /// Where [`NeesReport::mean`] should lie, at 95 %, if the estimator is
    /// consistent and the errors independent ([`mean_nees_band`]; successive
    /// VIO errors are correlated, which widens the true band).
    pub mean_band_95: NeesBand,
    /// The NEES of each pose, in input order.
    pub per_pose: Vec<f64>,
}

/// The NEES of each estimate pose against its reference, entry `i` of each
/// slice belonging together (associate them first, e.g. with
/// [`super::trajectory::associate_trajectories`]); `covariances[i]` is the
/// covariance of the error of `estimate[i]` in the convention of the module
/// doc. Both trajectories must share a world frame (see
/// [`reference_in_estimate_world`]). A covariance that cannot be inverted is
/// an error naming the estimate's timestamp.
pub fn nees_report(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
    covariances: &[Matrix6<f64>],
) -> Result<NeesReport, NeesError> {
    if reference.len() != estimate.len() || estimate.len() != covariances.len() {
        return Err(NeesError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
            covariances: covariances.len(),
        });
    }
    let per_pose = reference
        .iter()
        .zip(estimate)
        .zip(covariances)
        .map(|((reference, estimate), covariance)| {
            let error = pose_error(&reference.world_from_body, &estimate.world_from_body);
            nees(&error, covariance).map_err(|problem| NeesError::BadCovariance {
                timestamp_ns: estimate.timestamp_ns,
                problem,
            })
        })
        .collect::<Result<Vec<f64>, NeesError>>()?;
    let stats = ErrorStats::from_errors(&per_pose).ok_or(NeesError::Empty)?;
    let band_95 = |samples| {
        mean_nees_band(samples, POSE_DOF, 0.95)
            .expect("at least one sample of 6 DoF at 95 % has a band")
    };
    let single = band_95(1);
    let inside = per_pose
        .iter()
        .filter(|&&value| single.contains(value))
        .count();
    Ok(NeesReport {
        mean: stats.mean,
        median: stats.median,
        count: stats.count,
        fraction_inside_95: inside as f64 / stats.count as f64,
        mean_band_95: band_95(stats.count),
        per_pose,
    })
}

/// The reference moved into the estimate's world frame, `T_gt' = S * T_gt`,
/// with `S = estimate_world_from_reference_world` a rotation about the
/// vertical and a translation: the least-squares alignment of the reference
/// positions onto the estimate positions with four degrees of freedom (the
/// position-yaw alignment of VIO evaluations). Both worlds are
/// gravity-aligned with z up, and a VIO observes its roll and pitch through
/// gravity, so a tilt between the trajectories is an error of the estimate
/// and stays in it; only the unobservable heading and origin are aligned.
/// Entry `i` of each slice belongs together. Moving the reference rather
/// than the estimate leaves the estimate and its world-frame covariance
/// untouched.
pub fn reference_in_estimate_world(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
) -> Result<Vec<PoseStamped>, NeesError> {
    check_paired(reference, estimate)?;
    let position = |pose: &PoseStamped| pose.world_from_body.translation.vector;
    let centroid = |poses: &[PoseStamped]| {
        poses.iter().map(position).sum::<Vector3<f64>>() / poses.len() as f64
    };
    let (reference_centroid, estimate_centroid) = (centroid(reference), centroid(estimate));
    // The yaw maximising sum b_i . (R_z a_i) over the centred horizontal
    // positions: atan2 of the summed cross and dot products.
    let (mut cross, mut dot) = (0.0, 0.0);
    for (r, e) in reference.iter().zip(estimate) {
        let a = position(r) - reference_centroid;
        let b = position(e) - estimate_centroid;
        cross += a.x * b.y - a.y * b.x;
        dot += a.x * b.x + a.y * b.y;
    }
    Ok(moved_about_vertical(
        reference,
        cross.atan2(dot),
        &reference_centroid,
        &estimate_centroid,
    ))
}

/// The reference moved into the estimate's world frame by the rotation
/// about the vertical and the translation that put the first reference pose
/// on the first estimate pose in position and heading (roll and pitch are
/// observable through gravity, and stay as they are). A filter that defines
/// its world by its first pose states its covariance relative to that
/// pose, so this is the alignment its NEES is consistent under; entry `i`
/// of each slice belongs together.
pub fn reference_at_estimate_origin(
    reference: &[PoseStamped],
    estimate: &[PoseStamped],
) -> Result<Vec<PoseStamped>, NeesError> {
    check_paired(reference, estimate)?;
    let (reference_pose, estimate_pose) =
        (&reference[0].world_from_body, &estimate[0].world_from_body);
    // The heading difference: the yaw of the body x axis in both worlds, or
    // of its y axis when x points nearly straight up in the reference.
    let x_up = (reference_pose.rotation * Vector3::x()).xy().norm() <= 0.1;
    let axis = if x_up { Vector3::y() } else { Vector3::x() };
    let heading = |pose: &SE3| {
        let direction = pose.rotation * axis;
        direction.y.atan2(direction.x)
    };
    Ok(moved_about_vertical(
        reference,
        heading(estimate_pose) - heading(reference_pose),
        &reference_pose.translation.vector,
        &estimate_pose.translation.vector,
    ))
}

/// Refuses slices of different lengths, as the trajectory metrics do, or
/// empty ones ([`NeesError::Empty`]).
fn check_paired(reference: &[PoseStamped], estimate: &[PoseStamped]) -> Result<(), NeesError> {
    trajectory::check_paired(reference, estimate).map_err(|error| match error {
        TrajectoryError::Empty => NeesError::Empty,
        error => error.into(),
    })
}

/// `reference` moved by the rotation of `yaw_rad` about the vertical that
/// takes `reference_point` to `estimate_point`.
fn moved_about_vertical(
    reference: &[PoseStamped],
    yaw_rad: f64,
    reference_point: &Vector3<f64>,
    estimate_point: &Vector3<f64>,
) -> Vec<PoseStamped> {
    let yaw = SO3::from_axis_angle(&Vector3::z_axis(), yaw_rad);
    let estimate_from_reference = SE3::from_parts(
        Translation3::from(estimate_point - yaw * reference_point),
        yaw,
    );
    reference
        .iter()
        .map(|pose| PoseStamped {
            timestamp_ns: pose.timestamp_ns,
            world_from_body: estimate_from_reference * pose.world_from_body,
        })
        .collect()
}

/// The chi-square cumulative distribution `P(X <= x)` for `dof > 0` degrees
/// of freedom (not necessarily an integer): the regularised lower
/// incomplete gamma function `P(dof / 2, x / 2)`. 0 for `x <= 0`; NaN for a
/// non-positive or non-finite `dof` or a NaN `x`.
pub fn chi_square_cdf(x: f64, dof: f64) -> f64 {
    if !(dof > 0.0 && dof.is_finite()) || x.is_nan() {
        return f64::NAN;
    }
    if x <= 0.0 {
        return 0.0;
    }
    regularised_lower_gamma(dof / 2.0, x / 2.0)
}

/// The chi-square quantile: the `x` with [`chi_square_cdf`]`(x, dof) = p`,
/// found by bisection to the last bit; `None` unless `p` is in `(0, 1)` and
/// `dof` positive and finite.
pub fn chi_square_quantile(p: f64, dof: f64) -> Option<f64> {
    if !(p > 0.0 && p < 1.0 && dof > 0.0 && dof.is_finite()) {
        return None;
    }
    let mut low = 0.0;
    let mut high = dof.max(1.0);
    while chi_square_cdf(high, dof) < p {
        low = high;
        high *= 2.0;
        if !high.is_finite() {
            return None;
        }
    }
    loop {
        let middle = 0.5 * (low + high);
        if middle <= low || middle >= high {
            return Some(middle);
        }
        if chi_square_cdf(middle, dof) < p {
            low = middle;
        } else {
            high = middle;
        }
    }
}

/// Iteration cap of the series and continued fraction: both converge in
/// `O(sqrt(a))` steps, so this allows shape parameters up to about 1e10.
const MAX_GAMMA_ITERATIONS: usize = 1_000_000;

/// The regularised lower incomplete gamma function `P(a, x)`, `a > 0`,
/// `x > 0`: by its power series for `x < a + 1` and by the continued
/// fraction of `Q = 1 - P` otherwise (modified Lentz), as in Press et al.,
/// *Numerical Recipes* (3rd ed., 2007), section 6.2.
fn regularised_lower_gamma(a: f64, x: f64) -> f64 {
    // x^a e^-x / Gamma(a), in logarithms so that large a does not overflow.
    let prefactor = (a * x.ln() - x - ln_gamma(a)).exp();
    if x < a + 1.0 {
        // P = prefactor * sum_n x^n / (a (a + 1) ... (a + n)).
        let mut term = 1.0 / a;
        let mut sum = term;
        for n in 1..MAX_GAMMA_ITERATIONS {
            term *= x / (a + n as f64);
            sum += term;
            if term.abs() < sum.abs() * f64::EPSILON {
                break;
            }
        }
        (sum * prefactor).min(1.0)
    } else {
        // Q = prefactor / (x + 1 - a - 1 (1 - a) / (x + 3 - a - ...)).
        let tiny = f64::MIN_POSITIVE / f64::EPSILON;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut fraction = d;
        for n in 1..MAX_GAMMA_ITERATIONS {
            let an = -(n as f64) * (n as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let step = d * c;
            fraction *= step;
            if (step - 1.0).abs() < f64::EPSILON {
                break;
            }
        }
        (1.0 - prefactor * fraction).max(0.0)
    }
}

/// Lanczos coefficients for `g = 7`, `n = 9` (relative error below 1e-15
/// for positive arguments).
const LANCZOS: [f64; 9] = [
    0.999_999_999_999_809_9,
    676.520_368_121_885_1,
    -1_259.139_216_722_402_8,
    771.323_428_777_653_1,
    -176.615_029_162_140_6,
    12.507_343_278_686_905,
    -0.138_571_095_265_720_12,
    9.984_369_578_019_572e-6,
    1.505_632_735_149_311_6e-7,
];

/// `ln Gamma(a)` for `a > 0`, by the Lanczos approximation (`g = 7`), with
/// `Gamma(a) = Gamma(a + 1) / a` below 0.5.
fn ln_gamma(a: f64) -> f64 {
    if a < 0.5 {
        return ln_gamma(a + 1.0) - a.ln();
    }
    let z = a - 1.0;
    let series = LANCZOS[1..]
        .iter()
        .enumerate()
        .fold(LANCZOS[0], |sum, (i, c)| sum + c / (z + (i + 1) as f64));
    let t = z + 7.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (z + 0.5) * t.ln() - t + series.ln()
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, Vector3};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::lie::{SO3, so3};
    use crate::metrics::trajectory::Similarity;

    /// chi-square(6) in closed form: `1 - e^(-x/2) (1 + x/2 + x^2/8)`.
    fn chi_square_6_cdf(x: f64) -> f64 {
        let h = x / 2.0;
        1.0 - (-h).exp() * (1.0 + h + h * h / 2.0)
    }

    #[test]
    fn chi_square_cdf_matches_closed_forms() {
        let mut checked = 0;
        for k in 1..400 {
            let x = k as f64 * 0.1;
            let got = chi_square_cdf(x, 6.0);
            assert!((got - chi_square_6_cdf(x)).abs() < 2e-15, "x {x}: {got}");
            // chi-square(2) is the exponential with mean 2.
            assert!((chi_square_cdf(x, 2.0) - (1.0 - (-x / 2.0).exp())).abs() < 2e-15);
            checked += 1;
        }
        assert!(checked > 300, "the property needs samples");
        assert_eq!(chi_square_cdf(0.0, 6.0), 0.0);
        assert_eq!(chi_square_cdf(-1.0, 6.0), 0.0);
        assert!(chi_square_cdf(1.0, 0.0).is_nan());
    }

    #[test]
    fn chi_square_quantiles_are_the_known_values() {
        // (p, dof, quantile) from the standard tables, to the digits that
        // the closed form confirms below for 6 DoF.
        let cases = [
            (0.025, 6.0, 1.237_344_245_791_203_8),
            (0.975, 6.0, 14.449_375_335_447_92),
            (0.5, 6.0, 5.348_120_627_447_123),
            (0.95, 6.0, 12.591_587_243_743_977),
            (0.95, 1.0, 3.841_458_820_694_124),
            (0.99, 3.0, 11.344_866_730_144_373),
        ];
        for (p, dof, quantile) in cases {
            let got = chi_square_quantile(p, dof).expect("valid arguments");
            assert!(
                (got - quantile).abs() < 1e-9 * quantile,
                "p {p} dof {dof}: {got}"
            );
            assert!((chi_square_cdf(got, dof) - p).abs() < 1e-14);
            if dof == 6.0 {
                assert!((chi_square_6_cdf(quantile) - p).abs() < 1e-13, "{quantile}");
            }
        }
        assert_eq!(chi_square_quantile(0.0, 6.0), None);
        assert_eq!(chi_square_quantile(1.0, 6.0), None);
        assert_eq!(chi_square_quantile(0.5, -1.0), None);
    }

    #[test]
    fn mean_band_narrows_as_wilson_hilferty_predicts() {
        let single = mean_nees_band(1, POSE_DOF, 0.95).expect("valid");
        assert!((single.lower - 1.237_344_245_791_203_8).abs() < 1e-9);
        assert!((single.upper - 14.449_375_335_447_92).abs() < 1e-9);
        // For k = 6 N DoF, Wilson and Hilferty (1931): chi2_q / k ~
        // (1 - 2/(9k) + z_q sqrt(2/(9k)))^3 with z_0.975 = 1.959963984540054,
        // a second implementation that is very accurate for large k.
        let z = 1.959_963_984_540_054;
        for samples in [100, 1_000, 100_000] {
            let band = mean_nees_band(samples, POSE_DOF, 0.95).expect("valid");
            let k = (POSE_DOF * samples) as f64;
            let c = 2.0 / (9.0 * k);
            let wilson_hilferty = |z: f64| 6.0 * (1.0 - c + z * c.sqrt()).powi(3);
            // The approximation error falls faster than 1/k (2e-5 at k = 600).
            let tolerance = 0.02 / k;
            let (upper, lower) = (wilson_hilferty(z), wilson_hilferty(-z));
            assert!(
                (band.upper - upper).abs() < tolerance,
                "{samples}: {band:?}"
            );
            assert!(
                (band.lower - lower).abs() < tolerance,
                "{samples}: {band:?}"
            );
            assert!(band.contains(6.0) && band.lower < 6.0 && band.upper > 6.0);
        }
        assert_eq!(mean_nees_band(0, 6, 0.95), None);
        assert_eq!(mean_nees_band(5, 6, 1.0), None);
    }

    /// A standard normal draw (Box-Muller), so the test needs no
    /// distribution crate.
    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        let u: f64 = rng.random::<f64>().max(1e-300);
        let v: f64 = rng.random();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// A covariance with centimetre and milliradian scales and correlations.
    fn test_covariance(rng: &mut ChaCha8Rng) -> Matrix6<f64> {
        let scales = Vector6::new(0.05, 0.02, 0.1, 0.002, 0.004, 0.01);
        let mixing = Matrix6::from_fn(|r, c| {
            if r == c {
                1.0
            } else {
                rng.random_range(-0.3..0.3)
            }
        });
        let factor = Matrix6::from_diagonal(&scales) * mixing;
        factor * factor.transpose()
    }

    /// Ground truth along a random path; each estimate is the truth moved
    /// by `exp(-xi)` on the left with `xi ~ N(0, Sigma)`, so that
    /// `log(T_gt T_est^-1) = xi`.
    fn consistent_run(
        count: usize,
        seed: u64,
    ) -> (Vec<PoseStamped>, Vec<PoseStamped>, Matrix6<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let covariance = test_covariance(&mut rng);
        let factor = covariance.cholesky().expect("positive definite").l();
        let mut reference = Vec::with_capacity(count);
        let mut estimate = Vec::with_capacity(count);
        for k in 0..count {
            let truth = SE3::from_parts(
                Translation3::from(Vector3::from_fn(|_, _| rng.random_range(-5.0..5.0))),
                so3::exp(&Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0))),
            );
            let xi = factor * Vector6::from_fn(|_, _| gaussian(&mut rng));
            let timestamp_ns = k as i64 * 50_000_000;
            reference.push(PoseStamped {
                timestamp_ns,
                world_from_body: truth,
            });
            estimate.push(PoseStamped {
                timestamp_ns,
                world_from_body: se3::exp(&xi).inverse() * truth,
            });
        }
        (reference, estimate, covariance)
    }

    #[test]
    fn gaussian_errors_with_their_own_covariance_give_mean_nees_six() {
        // Seed 21, N = 20000: the mean of N chi-square(6) draws has standard
        // deviation sqrt(12 / N) = 0.0245; the tolerances are about 6 of
        // those (and 6 binomial deviations, 0.0015, for the fraction).
        let count = 20_000;
        let (reference, estimate, covariance) = consistent_run(count, 21);
        let covariances = vec![covariance; count];
        let report = nees_report(&reference, &estimate, &covariances).expect("evaluates");
        assert_eq!(report.count, count);
        assert_eq!(report.per_pose.len(), count);
        assert!((report.mean - 6.0).abs() < 0.15, "{}", report.mean);
        assert!((report.median - 5.348).abs() < 0.2, "{}", report.median);
        assert!(
            (report.fraction_inside_95 - 0.95).abs() < 0.01,
            "{}",
            report.fraction_inside_95
        );
        assert!(report.mean_band_95.lower > 5.9 && report.mean_band_95.upper < 6.1);
        // Four times the covariance: every NEES is a quarter, mean 1.5.
        let inflated = vec![covariance * 4.0; count];
        let report = nees_report(&reference, &estimate, &inflated).expect("evaluates");
        assert!((report.mean - 1.5).abs() < 0.04, "{}", report.mean);
        assert!(
            report.fraction_inside_95 < 0.7,
            "under-confident samples fall below the band"
        );
    }

    #[test]
    fn nees_of_a_known_error_is_its_closed_form() {
        // Diagonal covariance: NEES = sum (xi_i / sigma_i)^2.
        let sigmas = Vector6::new(0.1, 0.2, 0.3, 0.01, 0.02, 0.03);
        let xi = Vector6::new(0.1, -0.4, 0.0, 0.02, 0.0, -0.03);
        let covariance = Matrix6::from_diagonal(&sigmas.component_mul(&sigmas));
        let got = nees(&xi, &covariance).expect("positive definite");
        assert!(
            (got - (1.0 + 4.0 + 0.0 + 4.0 + 0.0 + 1.0)).abs() < 1e-12,
            "{got}"
        );
        // The error convention: T_gt = exp(xi) T_est.
        let truth = SE3::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            SO3::from_euler_angles(0.1, 0.2, 0.3),
        );
        let estimate = se3::exp(&xi).inverse() * truth;
        assert!((pose_error(&truth, &estimate) - xi).norm() < 1e-12);
    }

    #[test]
    fn a_covariance_that_cannot_be_inverted_names_its_timestamp() {
        let (reference, estimate, covariance) = consistent_run(3, 22);
        let mut covariances = vec![covariance; 3];
        covariances[1][(2, 2)] = -1e-3;
        let err = nees_report(&reference, &estimate, &covariances).expect_err("not PD");
        assert_eq!(
            err,
            NeesError::BadCovariance {
                timestamp_ns: 50_000_000,
                problem: CovarianceProblem::NotPositiveDefinite
            }
        );
        assert!(
            err.to_string()
                .contains("at 50000000 ns is not positive definite"),
            "{err}"
        );
        covariances[1] = covariance;
        covariances[2][(0, 5)] += 1e-3;
        let err = nees_report(&reference, &estimate, &covariances).expect_err("asymmetric");
        assert!(matches!(
            err,
            NeesError::BadCovariance {
                timestamp_ns: 100_000_000,
                problem: CovarianceProblem::NotSymmetric {
                    row: 0,
                    column: 5,
                    ..
                }
            }
        ));
        covariances[2] = covariance;
        covariances[0][(4, 4)] = f64::NAN;
        let err = nees_report(&reference, &estimate, &covariances).expect_err("NaN");
        assert!(
            err.to_string()
                .contains("at 0 ns has a non-finite entry at (4, 4)"),
            "{err}"
        );
        let err = nees_report(&reference, &estimate[1..], &covariances).expect_err("unpaired");
        assert!(matches!(err, NeesError::LengthMismatch { .. }));
        assert_eq!(nees_report(&[], &[], &[]), Err(NeesError::Empty));
    }

    #[test]
    fn the_reference_is_moved_into_the_estimate_world_before_nees() {
        let count = 2_000;
        let (reference, estimate, covariance) = consistent_run(count, 23);
        let covariances = vec![covariance; count];
        let moved_by = |rotation: SO3| -> Vec<PoseStamped> {
            // The ground truth delivered in its own world frame.
            let truth_world = Similarity {
                rotation,
                translation: Vector3::new(10.0, -4.0, 2.0),
                scale: 1.0,
            };
            reference
                .iter()
                .map(|p| PoseStamped {
                    timestamp_ns: p.timestamp_ns,
                    world_from_body: truth_world.transform_pose(&p.world_from_body),
                })
                .collect()
        };
        let heading_only = moved_by(SO3::from_euler_angles(0.0, 0.0, 1.1));
        let misaligned = nees_report(&heading_only, &estimate, &covariances).expect("evaluates");
        assert!(misaligned.mean > 1e3, "{}", misaligned.mean);
        let moved = reference_in_estimate_world(&heading_only, &estimate).expect("aligns");
        let aligned = nees_report(&moved, &estimate, &covariances).expect("evaluates");
        // The alignment absorbs a little of the noise, so the mean is at
        // most the consistent value plus the sampling spread (0.33 at N = 2000).
        assert!((aligned.mean - 6.0).abs() < 0.4, "{}", aligned.mean);

        // A tilt between the worlds is the estimate's error: it stays.
        let tilted = moved_by(SO3::from_euler_angles(0.05, 0.0, 1.1));
        let moved = reference_in_estimate_world(&tilted, &estimate).expect("aligns");
        let tilted_nees = nees_report(&moved, &estimate, &covariances).expect("evaluates");
        assert!(
            tilted_nees.mean > 10.0 * aligned.mean,
            "{}",
            tilted_nees.mean
        );
        assert_eq!(reference_in_estimate_world(&[], &[]), Err(NeesError::Empty));
    }
}
