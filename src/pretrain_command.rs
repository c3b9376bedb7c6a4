//! `muse pretrain keypoint|inertial`: pretrains one of MUSE's frozen
//! encoders on generated run folders and writes its weights and a JSON
//! report into an encoder directory (`models/encoders/` ships the ones the
//! binary embeds).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use muse_estimator::compute::seeded;
use muse_estimator::network::encoders::inertial::{
    InertialEncoder, VelocitySample, mean_velocity_error,
};
use muse_estimator::network::encoders::keypoint::{
    KeypointEncoder, KeypointLabeller, KeypointLabels, Thumbnail, prior_cross_entropy,
};
use muse_estimator::network::encoders::pretrain::{
    PretrainOptions, PretrainProgress, PretrainReport, fit,
};
use muse_estimator::network::encoders::samples::{RunSamples, keypoint_samples, velocity_samples};
use muse_estimator::network::encoders::{INERTIAL_WEIGHTS, KEYPOINT_WEIGHTS, save_weights};
use muse_estimator::training::train::split_by_name;
use muse_vio::frontend::FrontendParams;

use crate::odometry::write_atomically;

/// Which encoder to pretrain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Encoder {
    /// The SuperPoint-style image encoder (keypoint detection).
    Keypoint,
    /// The RoNIN-style IMU ResNet1D (velocity regression).
    Inertial,
}

#[derive(Args)]
pub struct PretrainArgs {
    /// The encoder.
    #[arg(value_enum)]
    encoder: Encoder,
    /// Run folders as `muse generate` writes them; every 5th by name is
    /// held out for validation.
    #[arg(long, value_name = "DIR", num_args = 1.., required = true)]
    runs: Vec<PathBuf>,
    /// Encoder directory: `keypoint.safetensors` / `inertial.safetensors`
    /// and the report `keypoint.json` / `inertial.json` are written there.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Passes over the training samples.
    #[arg(long, default_value_t = 8)]
    epochs: usize,
    /// Seeds the weights and the batch order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Keypoint task: take every N-th stereo frame of each run.
    #[arg(long, default_value_t = 10)]
    every: usize,
    /// Inertial task: one window ending every this many ms.
    #[arg(long, default_value_t = 100)]
    stride_ms: i64,
}

fn bar(template: &str) -> Result<ProgressBar> {
    Ok(ProgressBar::new(0).with_style(
        ProgressStyle::with_template(template)
            .context("progress bar template")?
            .progress_chars("=> "),
    ))
}

pub fn run_pretrain_command(args: &PretrainArgs) -> Result<()> {
    if args.runs.len() < 2 {
        bail!("--runs: pretraining needs at least 2 run folders (one is held out)");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let options = PretrainOptions {
        epochs: args.epochs,
        batch_size: 32,
        learning_rate: 1e-3,
        seed: args.seed,
    };
    match args.encoder {
        Encoder::Keypoint => {
            let frontend = FrontendParams::default();
            let labeller =
                KeypointLabeller::new(frontend.fast_threshold, frontend.border_px.ceil() as usize);
            let reading = bar("labelling {msg} [{bar:40}] {pos}/{len} frames")?;
            let mut runs = Vec::with_capacity(args.runs.len());
            for run in &args.runs {
                reading.set_message(run.display().to_string());
                runs.push(
                    keypoint_samples(run, args.every, &labeller, &mut |done, total| {
                        reading.set_length(total as u64);
                        reading.set_position(done as u64);
                    })
                    .with_context(|| format!("reading {}", run.display()))?,
                );
            }
            reading.finish_and_clear();
            pretrain(
                "keypoint",
                &runs,
                &options,
                KeypointEncoder::new,
                |m: &KeypointEncoder, s: &[&(Thumbnail, KeypointLabels)], d| m.loss(s, d),
                (
                    "cross-entropy of the training class frequencies",
                    prior_cross_entropy,
                ),
                &args.out.join(KEYPOINT_WEIGHTS),
            )
        }
        Encoder::Inertial => {
            let mut runs = Vec::with_capacity(args.runs.len());
            for run in &args.runs {
                runs.push(
                    velocity_samples(run, args.stride_ms * 1_000_000)
                        .with_context(|| format!("reading {}", run.display()))?,
                );
            }
            pretrain(
                "inertial",
                &runs,
                &options,
                InertialEncoder::new,
                |m: &InertialEncoder, s: &[&VelocitySample], d| m.loss(s, d),
                (
                    "squared error of the training mean velocity",
                    mean_velocity_error,
                ),
                &args.out.join(INERTIAL_WEIGHTS),
            )
        }
    }
}

/// Splits `runs` by name, fits a fresh model, saves the best weights at
/// `weights` and the report beside them (`.json`), and prints the figures.
fn pretrain<M, S: Clone>(
    task: &str,
    runs: &[RunSamples<S>],
    options: &PretrainOptions,
    new: impl Fn(&burn::tensor::Device) -> M,
    loss: impl Fn(&M, &[&S], &burn::tensor::Device) -> burn::tensor::Tensor<1>,
    (baseline_name, baseline): (&str, impl Fn(&[S], &[S]) -> f64),
    weights: &Path,
) -> Result<()>
where
    M: burn::module::Module + Clone,
{
    let (training_runs, validation_runs) = split_by_name(runs, |r| &r.name, 5);
    let gather = |set: &[&RunSamples<S>]| -> Vec<S> {
        set.iter().flat_map(|r| r.samples.iter().cloned()).collect()
    };
    let training = gather(&training_runs);
    let validation = gather(&validation_runs);
    let device = burn::tensor::Device::flex().autodiff();
    let bar = bar(&format!(
        "pretrain {task} epoch {{msg}} [{{bar:40}}] {{pos}}/{{len}} batches, eta {{eta}}"
    ))?;
    let started = std::time::Instant::now();
    let (model, history) = fit(
        seeded(&device, options.seed, new),
        &training,
        &validation,
        options,
        &device,
        loss,
        &mut |progress| match progress {
            PretrainProgress::Batch {
                epoch,
                batch,
                batches,
            } => {
                bar.set_length(batches as u64);
                bar.set_position(batch as u64);
                bar.set_message(epoch.to_string());
            }
            PretrainProgress::Epoch {
                epoch,
                validation_loss,
            } => bar.suspend(|| println!("epoch {epoch}: validation loss {validation_loss:.4}")),
        },
    );
    bar.finish_and_clear();
    let report = PretrainReport {
        task: task.to_string(),
        options: options.clone(),
        training_runs: training_runs.iter().map(|r| r.name.clone()).collect(),
        validation_runs: validation_runs.iter().map(|r| r.name.clone()).collect(),
        training_samples: training.len(),
        validation_samples: validation.len(),
        best_validation_loss: history
            .iter()
            .map(|e| e.validation_loss)
            .fold(f64::INFINITY, f64::min),
        history,
        baseline: baseline_name.to_string(),
        baseline_validation_loss: baseline(&training, &validation),
    };
    save_weights(&model, weights)?;
    let report_path = weights.with_extension("json");
    let text = serde_json::to_string_pretty(&report).context("report as JSON")?;
    write_atomically(&report_path, |path| {
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))
    })?;
    println!(
        "pretrained {task} on {} samples ({} validation, runs {}) in {:.1} min: validation loss {:.4} vs {:.4} ({}); weights {}",
        report.training_samples,
        report.validation_samples,
        report.validation_runs.join(", "),
        started.elapsed().as_secs_f64() / 60.0,
        report.best_validation_loss,
        report.baseline_validation_loss,
        baseline_name,
        weights.display()
    );
    Ok(())
}
