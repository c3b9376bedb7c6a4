//! The learning commands: `muse dataset` (run folders into a MUSE training
//! dataset: the VIO run over each, frame records with ground truth and
//! features, written as safetensors files and a manifest), `muse train` and
//! `muse eval` (MUSE and its baselines on chunks, corrected trajectories).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use muse_core::data::PoseStamped;
use muse_core::formats::covariance::{PoseCovariance, read_covariance_csv, write_covariance_csv};
use muse_core::formats::trajectory_file::read_trajectory;
use muse_core::formats::tum::write_tum;
use muse_core::metrics::uncertainty::{CHUNK_STRIDE, ENCE_BINS};
use muse_estimator::compute::ComputeDevice;
use muse_estimator::inference::evaluation::{
    EmpiricalCovariances, RecalibrationFit, calibration_table, evaluation_chunks, markdown_table,
    nees_table, score_methods,
};
use muse_estimator::inference::predict::{CorrectedPose, MuseEstimator, correct_flight};
use muse_estimator::network::encoders::FeatureEncoders;
use muse_estimator::network::model::{
    CovarianceBase, Modalities, ModelSpec, MuseMode, TokenLayout,
};
use muse_estimator::records::dataset::{
    FlightEntry, MANIFEST_FILE, Manifest, read_dataset, read_manifest, write_dataset,
};
use muse_estimator::records::flight::{
    FlightRecord, FrameRecord, flight_name, load_flight, with_external_estimates,
};
use muse_estimator::records::window::{ImageInput, ImuInput, StreamInputs, WINDOW_FRAMES};
use muse_estimator::training::train::{
    FlightSplit, ModelDir, TrainOptions, TrainProgress, TrainingState, read_json, recalibrate,
    train,
};
use muse_reports::calibration_plot::{CalibrationSeries, write_calibration_svg};
use muse_vio::odometry::VioParams;

use crate::odometry::{load_params, write_atomically};

#[derive(Args)]
pub struct DatasetArgs {
    /// Run folders as `muse generate` writes them (`mav0/` with ground
    /// truth, and `faults.csv`); each is one flight, named after its folder.
    #[arg(long, value_name = "DIR", num_args = 1.., required = true)]
    runs: Vec<PathBuf>,
    /// Output dataset folder (`manifest.json`, `flights/<name>.safetensors`);
    /// a dataset already there is replaced, anything else is refused.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// VIO settings, as `muse vio --params` takes them (TOML; keys as
    /// `VioParams`, missing keys take their defaults, unknown keys are
    /// errors).
    #[arg(long, value_name = "FILE.toml")]
    params: Option<PathBuf>,
}

pub fn run_dataset_command(args: &DatasetArgs) -> Result<()> {
    let params = load_params(args.params.as_deref())?;
    check_unique_names(&args.runs)?;
    let encoders = shipped_encoders()?;
    let mut flights = Vec::with_capacity(args.runs.len());
    for (index, run) in args.runs.iter().enumerate() {
        let flight = load_run(run, &params, &encoders, index, args.runs.len())?;
        println!("{}", flight_summary(&flight));
        flights.push(flight);
    }
    let manifest = write_dataset(&args.out, &flights, encoders.identity())
        .with_context(|| format!("writing the dataset {}", args.out.display()))?;
    let frames: usize = manifest.flights.iter().map(|f| f.frames).sum();
    println!(
        "wrote {}: {} flight(s), {} frames",
        args.out.display(),
        manifest.flights.len(),
        frames
    );
    Ok(())
}

/// Refuses two runs that would give flights of the same name, before any
/// of them is loaded.
fn check_unique_names(runs: &[PathBuf]) -> Result<()> {
    let mut seen: HashMap<String, &Path> = HashMap::new();
    for run in runs {
        let name = flight_name(run)?;
        if let Some(first) = seen.insert(name.clone(), run) {
            bail!(
                "--runs {} and {} would both be flight {name:?}: flights are named after their folder",
                first.display(),
                run.display()
            );
        }
    }
    Ok(())
}

/// The frozen encoders compiled into this binary.
fn shipped_encoders() -> Result<FeatureEncoders> {
    FeatureEncoders::shipped().context("loading the encoders compiled into this binary")
}

/// Loads one run, with a progress bar over its frames.
fn load_run(
    run: &Path,
    params: &VioParams,
    encoders: &FeatureEncoders,
    index: usize,
    runs: usize,
) -> Result<FlightRecord> {
    let bar = ProgressBar::new(0).with_style(
        ProgressStyle::with_template(
            "dataset {msg} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}",
        )
        .context("progress bar template")?
        .progress_chars("=> "),
    );
    bar.set_message(format!("{} ({}/{runs})", run.display(), index + 1));
    let flight = load_flight(run, params, encoders, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .with_context(|| format!("loading the run {}", run.display()))?;
    bar.finish_and_clear();
    if flight.frames.is_empty() {
        bail!(
            "{}: the VIO never initialised: too short, or no texture",
            run.display()
        );
    }
    Ok(flight)
}

/// One line about a loaded flight.
fn flight_summary(flight: &FlightRecord) -> String {
    let entry = FlightEntry::of(flight);
    format!(
        "{}: {} frames over {:.2} s, {:.0} % with a fault, final position error {:.3} m (VIO anchored to the ground truth at the first frame)",
        entry.name,
        entry.frames,
        entry.duration_s,
        100.0 * entry.fault_fraction,
        final_position_error_m(&flight.frames)
    )
}

/// Distance between the VIO's and the true position at the last frame, m,
/// after moving the VIO's world onto the ground truth's by the transform
/// that makes their first poses equal: `true_from_vio = T_true,0 T_vio,0^-1`.
/// 0 without frames.
fn final_position_error_m(frames: &[FrameRecord]) -> f64 {
    let (Some(first), Some(last)) = (frames.first(), frames.last()) else {
        return 0.0;
    };
    let true_from_vio = first.world_from_body_true * first.world_from_body_vio.inverse();
    let anchored = true_from_vio * last.world_from_body_vio;
    (anchored.translation.vector - last.world_from_body_true.translation.vector).norm()
}

/// The streams `--modalities` names.
fn parse_modalities(text: &str) -> Result<Modalities> {
    let mut modalities = Modalities {
        camera: false,
        imu: false,
        odometry: false,
    };
    for name in text.split(',').map(str::trim) {
        match name {
            "cam" | "camera" => modalities.camera = true,
            "imu" => modalities.imu = true,
            "odom" | "odometry" => modalities.odometry = true,
            other => bail!(
                "--modalities: unknown stream {other:?}; expected a comma-separated list of cam, imu, odom"
            ),
        }
    }
    if modalities.count() == 0 {
        bail!("--modalities: name at least one of cam, imu, odom");
    }
    Ok(modalities)
}

#[derive(Args)]
pub struct TrainArgs {
    /// Dataset folder written by `muse dataset`.
    #[arg(long, value_name = "DS")]
    data: PathBuf,
    /// A dataset of other flights (`muse dataset`, the same encoders) to
    /// keep the best epoch on; all of --data then trains. Without it every
    /// 5th flight of --data by name is held out for that.
    #[arg(long, value_name = "DS")]
    validation: Option<PathBuf>,
    /// Model folder: config.json, model.safetensors (best), last.safetensors,
    /// optimiser states, training.json, empirical.json.
    #[arg(long, value_name = "MODEL_DIR")]
    out: PathBuf,
    /// non-zero-mean (mean and covariance) or zero-mean (covariance only).
    #[arg(long, default_value = "non-zero-mean", value_parser = ["non-zero-mean", "zero-mean"])]
    mode: String,
    /// Input streams, comma-separated: cam, imu, odom.
    #[arg(long, default_value = "cam,imu,odom")]
    modalities: String,
    /// Token order: concatenated (the paper's) or interleaved (streaming).
    #[arg(long, default_value = "concatenated", value_parser = ["concatenated", "interleaved"])]
    layout: String,
    /// Image tokens from the frozen keypoint encoder's features or from the
    /// hand-built image statistics.
    #[arg(long, default_value = "keypoint", value_parser = ["keypoint", "statistics"])]
    image_encoder: String,
    /// IMU tokens from the frozen ResNet1D's features or from the frame's
    /// raw samples.
    #[arg(long, default_value = "resnet", value_parser = ["resnet", "samples"])]
    imu_encoder: String,
    /// The covariance predicted outright (free, the paper's), as a
    /// correction of the VIO's reported covariance (filter; the VIO's
    /// covariance is then needed at run time too), or as a correction of
    /// the training errors' covariance at the frame's index in the window
    /// (empirical).
    #[arg(long, default_value = "free", value_parser = ["free", "filter", "empirical"])]
    covariance_base: String,
    /// Passes over the training windows [default: 8]; with --resume, the
    /// total to continue to [default: the resumed training's own].
    #[arg(long)]
    epochs: Option<usize>,
    /// Seeds the weights and the batch order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// AdamW learning rate of the mean decoder and the skip connection.
    #[arg(long, default_value_t = TrainOptions::default().learning_rate_mean)]
    lr_mean: f64,
    /// AdamW learning rate of everything else (encoders, Mamba, covariance
    /// decoder).
    #[arg(long, default_value_t = TrainOptions::default().learning_rate_rest)]
    lr_rest: f64,
    /// Continue the training found in --out (same data).
    #[arg(long)]
    resume: bool,
    /// Where the network trains: cpu, or wgpu (a GPU; needs a build with
    /// `--features wgpu`).
    #[arg(long, default_value = "cpu", value_name = "cpu|wgpu")]
    device: ComputeDevice,
}

/// A dataset's manifest and flights.
fn read_manifest_and_flights(dir: &Path) -> Result<(Manifest, Vec<FlightRecord>)> {
    let reading = || format!("reading the dataset {}", dir.display());
    let manifest = read_manifest(dir).with_context(reading)?;
    let flights = read_dataset(dir).with_context(reading)?;
    Ok((manifest, flights))
}

pub fn run_train_command(args: &TrainArgs) -> Result<()> {
    let (manifest, flights) = read_manifest_and_flights(&args.data)?;
    let validation_flights = match &args.validation {
        Some(path) => {
            let (validation, flights) = read_manifest_and_flights(path)?;
            if validation.encoders != manifest.encoders {
                bail!(
                    "{}: made with the encoders {}, --data {} with {}; rebuild one with the other's",
                    path.display(),
                    validation.encoders,
                    args.data.display(),
                    manifest.encoders
                );
            }
            Some(flights)
        }
        None => None,
    };
    let spec = ModelSpec {
        mode: if args.mode == "zero-mean" {
            MuseMode::ZeroMean
        } else {
            MuseMode::NonZeroMean
        },
        layout: if args.layout == "interleaved" {
            TokenLayout::Interleaved
        } else {
            TokenLayout::Concatenated
        },
        modalities: parse_modalities(&args.modalities)?,
        inputs: StreamInputs {
            image: if args.image_encoder == "statistics" {
                ImageInput::Statistics
            } else {
                ImageInput::Keypoint
            },
            imu: if args.imu_encoder == "samples" {
                ImuInput::Samples
            } else {
                ImuInput::Resnet
            },
        },
        covariance_base: match args.covariance_base.as_str() {
            "filter" => CovarianceBase::Filter,
            "empirical" => CovarianceBase::Empirical,
            _ => CovarianceBase::Free,
        },
    };
    let state_path = ModelDir::new(&args.out).state();
    let epochs = match args.epochs {
        Some(epochs) => epochs,
        None if args.resume && state_path.exists() => {
            read_json::<TrainingState>(&state_path)?.options.epochs
        }
        None => TrainOptions::default().epochs,
    };
    let options = TrainOptions {
        epochs,
        seed: args.seed,
        learning_rate_mean: args.lr_mean,
        learning_rate_rest: args.lr_rest,
        device: args.device,
        ..TrainOptions::default()
    };
    let bar = ProgressBar::new(0).with_style(
        ProgressStyle::with_template(
            "train epoch {msg} [{bar:40}] {pos}/{len} batches, {per_sec}, eta {eta}",
        )
        .context("progress bar template")?
        .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let dir = ModelDir::new(&args.out);
    let split = match &validation_flights {
        Some(validation) => FlightSplit::separate(&flights, validation),
        None => FlightSplit::every(&flights, options.validation_every),
    };
    let state = train(
        &split,
        spec,
        &manifest.encoders,
        options,
        &dir,
        args.resume,
        &mut |progress| match progress {
            TrainProgress::Batch {
                epoch,
                batch,
                batches,
                loss,
            } => {
                bar.set_length(batches as u64);
                bar.set_position(batch as u64);
                bar.set_message(format!("{epoch} (loss {loss:.3})"));
            }
            TrainProgress::Epoch {
                epoch,
                validation_loss,
            } => {
                // Printed even when the bar is hidden (output not a terminal).
                bar.suspend(|| println!("epoch {epoch}: validation loss {validation_loss:.4}"));
            }
        },
    )
    .with_context(|| format!("training into {}", args.out.display()))?;
    bar.finish_and_clear();
    println!(
        "trained {} epochs on {} flights (validation: {}) in {:.1} min; best validation loss {:.4}; model in {}",
        state.history.len(),
        state.training_flights.len(),
        state.validation_flights.join(", "),
        started.elapsed().as_secs_f64() / 60.0,
        state.best_validation_loss,
        args.out.display()
    );
    Ok(())
}

#[derive(Args)]
pub struct RecalibrateArgs {
    /// Model folder written by `muse train`.
    #[arg(long, value_name = "MODEL_DIR")]
    model: PathBuf,
    /// A dataset holding its validation flights, as `training.json` names
    /// them: the one it was trained on, or its `--validation` dataset.
    #[arg(long, value_name = "DS")]
    data: PathBuf,
    /// Also fit the factor on the whole covariance (std scaling), not only
    /// the one on the translation-rotation cross-covariance.
    #[arg(long)]
    scale: bool,
}

/// Fits a trained model's covariance recalibration on its validation
/// flights and writes it into its `config.json`.
pub fn run_recalibrate_command(args: &RecalibrateArgs) -> Result<()> {
    let dir = ModelDir::new(&args.model);
    let state: TrainingState = read_json(&dir.state())?;
    let flights = read_dataset(&args.data)
        .with_context(|| format!("reading the dataset {}", args.data.display()))?;
    let mut validation = Vec::with_capacity(state.validation_flights.len());
    for name in &state.validation_flights {
        match flights.iter().find(|f| &f.name == name) {
            Some(flight) => validation.push(flight),
            None => bail!(
                "{}: no flight {name}, a validation flight of {}",
                args.data.display(),
                dir.state().display()
            ),
        }
    }
    let fit = if args.scale {
        RecalibrationFit::CrossCovarianceAndScale
    } else {
        RecalibrationFit::CrossCovariance
    };
    let fitted = recalibrate(&dir, &validation, fit)
        .with_context(|| format!("recalibrating {}", args.model.display()))?;
    let [ll_before, ll_after] = fitted.log_likelihood;
    let [nees_before, nees_after] = fitted.mean_nees;
    println!(
        "cross-covariance factor {:.4}, scale {:.4}, fitted on the chunks of {}: LL {ll_before:.2} -> {ll_after:.2}, mean NEES {nees_before:.2} -> {nees_after:.2}; written to {}",
        fitted.recalibration.cross_covariance,
        fitted.recalibration.scale,
        state.validation_flights.join(", "),
        dir.config().display()
    );
    Ok(())
}

#[derive(Args)]
pub struct EvalArgs {
    /// Model folder written by `muse train`.
    #[arg(long, value_name = "MODEL_DIR")]
    model: PathBuf,
    /// A run folder (`muse generate`, EuRoC layout with ground truth), on
    /// which the toy VIO is run, or a dataset folder (`muse dataset`).
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// Poses of another VIO on the run (TUM), to be corrected instead of
    /// the toy VIO's; needs a run folder.
    #[arg(long, value_name = "EST.tum")]
    vio: Option<PathBuf>,
    /// That VIO's pose covariances (`muse vio --cov` format, MUSE
    /// convention); without it the covariance features are a constant, and
    /// a model trained with `--covariance-base filter` is refused.
    #[arg(long, value_name = "COV.csv", requires = "vio")]
    cov: Option<PathBuf>,
    /// Where to write, per flight, the corrected trajectory (TUM) and
    /// its covariances (CSV), and metrics.md.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// VIO settings TOML, as `muse vio --params` (run folders only).
    #[arg(long, value_name = "FILE.toml")]
    params: Option<PathBuf>,
    /// Where the network runs: cpu, or wgpu (a GPU; needs a build with
    /// `--features wgpu`).
    #[arg(long, default_value = "cpu", value_name = "cpu|wgpu")]
    device: ComputeDevice,
}

/// The flights `muse eval` runs on, and the identity of the encoders
/// behind their features.
fn eval_flights(args: &EvalArgs) -> Result<(Vec<FlightRecord>, String)> {
    if args.dataset.join(MANIFEST_FILE).exists() {
        if args.vio.is_some() {
            bail!(
                "--vio needs a run folder, but {} is a dataset",
                args.dataset.display()
            );
        }
        let (manifest, flights) = read_manifest_and_flights(&args.dataset)?;
        return Ok((flights, manifest.encoders));
    }
    let params = load_params(args.params.as_deref())?;
    let encoders = shipped_encoders()?;
    let identity = encoders.identity().to_string();
    let flight = load_run(&args.dataset, &params, &encoders, 0, 1)?;
    let Some(vio) = &args.vio else {
        return Ok((vec![flight], identity));
    };
    let poses = read_trajectory(vio).with_context(|| format!("reading {}", vio.display()))?;
    let covariances = match &args.cov {
        Some(path) => {
            Some(read_covariance_csv(path).with_context(|| format!("reading {}", path.display()))?)
        }
        None => None,
    };
    let replaced =
        with_external_estimates(&flight, &poses, covariances.as_deref()).with_context(|| {
            format!(
                "matching {} to the frames of {}",
                vio.display(),
                args.dataset.display()
            )
        })?;
    Ok((vec![replaced], identity))
}

pub fn run_eval_command(args: &EvalArgs) -> Result<()> {
    let estimator = MuseEstimator::load_on(&args.model, args.device)
        .with_context(|| format!("loading the model {}", args.model.display()))?;
    let empirical_path = ModelDir::new(&args.model).empirical();
    let empirical: Option<EmpiricalCovariances> = if empirical_path.exists() {
        Some(read_json(&empirical_path)?)
    } else {
        None
    };
    if let (Some(vio), None, CovarianceBase::Filter) = (
        &args.vio,
        &args.cov,
        estimator.config().spec.covariance_base,
    ) {
        bail!(
            "{}: the model predicts its covariance relative to the VIO's (covariance base filter), but no --cov was given for {}",
            args.model.display(),
            vio.display()
        );
    }
    let (flights, encoders) = eval_flights(args)?;
    let trained_on = &estimator.config().encoders;
    if *trained_on != encoders {
        bail!(
            "{}: the model was trained on features of the encoders {trained_on}, but {} has features of {encoders}; rebuild the dataset with this binary (muse dataset) or retrain the model",
            args.model.display(),
            args.dataset.display()
        );
    }
    let refs: Vec<&FlightRecord> = flights.iter().collect();
    let chunks = evaluation_chunks(&refs, estimator.config().spec.inputs);
    if chunks.is_empty() {
        bail!("no flight has the {WINDOW_FRAMES} frames of one chunk");
    }
    let scores =
        score_methods(&estimator, empirical.as_ref(), &chunks).context("scoring the chunks")?;
    let faulted = chunks.iter().filter(|c| c.has_fault()).count();
    let table = format!(
        "{} chunk(s) of {WINDOW_FRAMES} frames every {CHUNK_STRIDE} ({faulted} with a fault) from {} flight(s); anchor frames not scored\n\n{}\nThe NEES by block (under the marginals; 6, 3 and 3 when consistent):\n\n{}\nThe ENCE bins (m plus rad; a ratio RMSE / RMV above 1 is over-confident):\n\n{}",
        chunks.len(),
        flights.len(),
        markdown_table(&scores),
        nees_table(&scores),
        calibration_table(&scores)
    );
    println!("{table}");
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        for flight in &flights {
            write_corrected(out, flight, &correct_flight(&estimator, flight))?;
        }
        let metrics = out.join("metrics.md");
        write_atomically(&metrics, |path| {
            std::fs::write(path, &table).with_context(|| format!("writing {}", metrics.display()))
        })?;
        let diagram = out.join("calibration.svg");
        let labels: Vec<String> = scores
            .iter()
            .map(|s| format!("{} (ENCE {:.3})", s.method, s.metrics.ence))
            .collect();
        let series: Vec<CalibrationSeries> = scores
            .iter()
            .zip(&labels)
            .map(|(score, label)| CalibrationSeries {
                label,
                bins: &score.metrics.calibration_bins,
            })
            .collect();
        let title = format!(
            "{} chunks of {} flight(s): RMSE against RMV in the {ENCE_BINS} ENCE bins",
            chunks.len(),
            flights.len()
        );
        write_atomically(&diagram, |path| {
            write_calibration_svg(path, &title, &series)
                .with_context(|| format!("drawing {}", diagram.display()))
        })?;
        println!(
            "wrote corrected trajectories, covariances, metrics.md and calibration.svg (reliability diagram) to {}",
            out.display()
        );
    }
    Ok(())
}

/// Writes `<flight>.tum` and `<flight>_cov.csv` into `out`.
fn write_corrected(out: &Path, flight: &FlightRecord, corrected: &[CorrectedPose]) -> Result<()> {
    let poses: Vec<PoseStamped> = corrected
        .iter()
        .map(|c| PoseStamped {
            timestamp_ns: c.timestamp_ns,
            world_from_body: c.world_from_body,
        })
        .collect();
    let covariances: Vec<PoseCovariance> = corrected
        .iter()
        .map(|c| PoseCovariance {
            timestamp_ns: c.timestamp_ns,
            covariance: c.covariance,
        })
        .collect();
    let tum = out.join(format!("{}.tum", flight.name));
    write_atomically(&tum, |path| {
        write_tum(path, &poses).with_context(|| format!("writing {}", tum.display()))
    })?;
    let cov = out.join(format!("{}_cov.csv", flight.name));
    write_atomically(&cov, |path| {
        write_covariance_csv(path, &covariances)
            .with_context(|| format!("writing {}", cov.display()))
    })
}
