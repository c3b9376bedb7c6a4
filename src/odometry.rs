//! `muse vio` and `muse score`: the toy VIO over a dataset folder, and
//! an estimated trajectory scored against its reference.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use muse_core::data::PoseStamped;
use muse_core::formats::atomic::AtomicFile;
use muse_core::formats::covariance::{PoseCovariance, read_covariance_csv, write_covariance_csv};
use muse_core::formats::trajectory_file::read_trajectory;
use muse_core::formats::tum::write_tum;
use muse_core::metrics::evaluation::{Evaluation, EvaluationOptions, evaluate};
use muse_vio::dataset::{load_euroc, run_vio};
use muse_vio::odometry::{VioEstimate, VioParams};

#[derive(Args)]
pub struct VioArgs {
    /// EuRoC ASL dataset folder (the one holding `mav0/`), as `muse
    /// generate` writes it or as EuRoC ships it.
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Output trajectory (TUM: `t tx ty tz qx qy qz qw`, seconds), the
    /// body's pose in the VIO's gravity-aligned world at every frame.
    #[arg(long, value_name = "FILE.tum")]
    out: PathBuf,
    /// Also write each pose's 6x6 covariance (CSV, see the README).
    #[arg(long, value_name = "FILE.csv")]
    cov: Option<PathBuf>,
    /// VIO settings (TOML; keys as `VioParams`, missing keys take their
    /// defaults, unknown keys are errors).
    #[arg(long, value_name = "FILE.toml")]
    params: Option<PathBuf>,
}

/// `muse score`'s flags: the two trajectories, the estimate's covariances,
/// and how poses are associated and compared.
#[derive(Args)]
pub struct ScoreArgs {
    /// Reference trajectory: TUM, EuRoC ground truth
    /// (`state_groundtruth_estimate0/data.csv`) or EuRoC-style pose CSV.
    #[arg(long, value_name = "FILE")]
    gt: PathBuf,
    /// Estimated trajectory, in any of the same formats.
    #[arg(long, value_name = "FILE")]
    est: PathBuf,
    /// Covariances of the estimate (as `muse vio --cov` writes them), for
    /// the NEES.
    #[arg(long, value_name = "FILE.csv")]
    cov: Option<PathBuf>,
    /// Largest time difference of an associated pair, ms.
    #[arg(long, value_name = "MS", default_value_t = 10.0)]
    max_diff_ms: f64,
    /// Path lengths of the RPE, metres, comma-separated.
    #[arg(long, value_name = "M,M,...", value_delimiter = ',', default_values_t = [1.0, 2.0, 5.0, 10.0])]
    rpe_m: Vec<f64>,
}

/// Reads the VIO settings, or the defaults.
pub(crate) fn load_params(path: Option<&Path>) -> Result<VioParams> {
    let Some(path) = path else {
        return Ok(VioParams::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("{}: invalid VIO settings", path.display()))
}

/// Writes a file through a hidden temporary sibling renamed into place
/// ([`AtomicFile`]), so that a failed or interrupted write leaves any
/// previous file whole.
pub(crate) fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let file = AtomicFile::new(path)?;
    write(file.path())?;
    Ok(file.commit()?)
}

pub fn run_vio_command(args: &VioArgs) -> Result<()> {
    let params = load_params(args.params.as_deref())?;
    let input = load_euroc(&args.dataset)
        .with_context(|| format!("reading the dataset {}", args.dataset.display()))?;
    let bar = ProgressBar::new(input.frames.len() as u64).with_style(
        ProgressStyle::with_template("vio [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}")
            .context("progress bar template")?
            .progress_chars("=> "),
    );
    let started = Instant::now();
    let estimates = run_vio(&input, &params, &mut |done, _| {
        bar.set_position(done as u64)
    })
    .with_context(|| format!("running the VIO on {}", args.dataset.display()))?;
    let wall_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    if estimates.is_empty() {
        bail!(
            "{}: the VIO never initialised ({} frames): too short, or no texture",
            args.dataset.display(),
            input.frames.len()
        );
    }
    let poses: Vec<PoseStamped> = estimates.iter().map(VioEstimate::pose).collect();
    write_atomically(&args.out, |path| Ok(write_tum(path, &poses)?))?;
    if let Some(cov) = &args.cov {
        let covariances: Vec<PoseCovariance> = estimates
            .iter()
            .map(|e| PoseCovariance {
                timestamp_ns: e.timestamp_ns,
                covariance: e.covariance,
            })
            .collect();
        write_atomically(cov, |path| Ok(write_covariance_csv(path, &covariances)?))?;
    }
    println!(
        "wrote {}{}: {} poses from {} stereo frames in {:.1} s ({:.0} frames/s)",
        args.out.display(),
        args.cov
            .as_ref()
            .map(|c| format!(" and {}", c.display()))
            .unwrap_or_default(),
        poses.len(),
        input.frames.len(),
        wall_s,
        input.frames.len() as f64 / wall_s.max(1e-9)
    );
    Ok(())
}

/// `muse score`: reads both trajectories (and the covariances), scores the
/// estimate against the reference, and prints ATE, RPE and NEES.
pub fn run_score_command(args: &ScoreArgs) -> Result<()> {
    let reference = read_trajectory(&args.gt)?;
    let estimate = read_trajectory(&args.est)?;
    let covariances: Option<Vec<(i64, _)>> = match &args.cov {
        Some(path) => Some(
            read_covariance_csv(path)?
                .into_iter()
                .map(|c| (c.timestamp_ns, c.covariance))
                .collect(),
        ),
        None => None,
    };
    if !(args.max_diff_ms.is_finite() && args.max_diff_ms >= 0.0) {
        bail!("--max-diff-ms {} must be a number >= 0", args.max_diff_ms);
    }
    if let Some(bad) = args.rpe_m.iter().find(|d| !(d.is_finite() && **d > 0.0)) {
        bail!("--rpe-m: {bad} is not a path length > 0");
    }
    let options = EvaluationOptions {
        max_diff_ns: (args.max_diff_ms * 1e6).round() as i64,
        rpe_deltas_m: args.rpe_m.clone(),
        ..EvaluationOptions::default()
    };
    let evaluation = evaluate(&reference, &estimate, covariances.as_deref(), &options)
        .with_context(|| {
            format!(
                "scoring {} against {}",
                args.est.display(),
                args.gt.display()
            )
        })?;
    print_evaluation(&evaluation);
    Ok(())
}

fn print_evaluation(e: &Evaluation) {
    println!(
        "{} associated poses over {:.1} s and {:.2} m",
        e.pairs, e.duration_s, e.distance_m
    );
    println!(
        "ATE (SE3 aligned):    rmse {:.4} m ({:.2} % of distance), mean {:.4}, median {:.4}, max {:.4}",
        e.ate_se3.rmse,
        100.0 * e.ate_se3.rmse / e.distance_m.max(1e-12),
        e.ate_se3.mean,
        e.ate_se3.median,
        e.ate_se3.max
    );
    println!(
        "ATE (origin aligned): rmse {:.4} m, max {:.4} m",
        e.ate_origin.rmse, e.ate_origin.max
    );
    println!(
        "rotation (SE3 aligned): rmse {:.3} deg, max {:.3} deg",
        e.rotation_se3_deg.rmse, e.rotation_se3_deg.max
    );
    for entry in &e.rpe {
        println!(
            "RPE over {:>5.1} m: translation rmse {:.4} m ({:.2} %), rotation rmse {:.3} deg ({} pairs)",
            entry.delta_m,
            entry.translation.rmse,
            100.0 * entry.translation.rmse / entry.delta_m,
            entry.rotation_deg.rmse,
            entry.translation.count
        );
    }
    if let Some(nees) = &e.nees {
        println!(
            "NEES (6 DoF, consistent = 6): mean {:.2}, median {:.2}, {:.1} % of poses in the 95 % band, over {} poses",
            nees.mean,
            nees.median,
            100.0 * nees.fraction_inside_95,
            nees.count
        );
    }
}
