//! Training MUSE: flights split into training and validation by flight
//! (never by window), windows cut every `window_stride` frames, AdamW with
//! one learning rate for the mean decoder and skip connection and another
//! for everything else (the paper's decoupled optimisation), gradient
//! clipping, a checkpoint after every epoch, and resumption.
//!
//! A model directory holds `config.json` (the [`MuseConfig`]),
//! `model.safetensors` (the weights with the best validation loss),
//! `last.safetensors` plus `optimizer-mean.bin` / `optimizer-rest.bin`
//! and `param-ids.json` (where training stopped: the optimizer states are
//! keyed by parameter ids, which [`ParamIds`] gives back to the loaded
//! weights on resumption), `training.json` (the [`TrainingState`]) and
//! `empirical.json` (the empirical-covariance baseline of the training set).
//! [`recalibrate`] fits a trained model's covariance recalibration on
//! flights of its caller's choosing (`muse recalibrate`: the validation
//! flights); a resumed training drops it, as it was fitted to other
//! weights.
//! Every file is written at a hidden sibling of its final name, synced and
//! renamed into place ([`muse_core::formats::atomic`]), so a crash leaves
//! the previous checkpoint whole.
//!
//! On the CPU a step's batch is cut into [`CPU_SHARDS`] shards, whose
//! forward and backward passes run at once, each on its own share of the
//! cores, and whose gradients are summed before the update: burn runs the
//! small operations of one pass on one thread, so one pass over the whole
//! batch left a core idle for much of the step.

use std::fs;
use std::path::{Path, PathBuf};

use burn::grad_clipping::GradientClippingConfig;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Bytes, Device, Tensor};
use muse_core::formats::atomic::write_file_atomically;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::compute::{ComputeDevice, ComputeError, seeded};
use crate::inference::evaluation::{
    EmpiricalCovariances, FittedRecalibration, RecalibrationFit, evaluation_chunks,
    fit_recalibration,
};
use crate::inference::predict::MuseEstimator;
use crate::network::model::{
    CovarianceBase, MODEL_FORMAT, ModelSpec, Muse, MuseConfig, MuseMode, Recalibration,
};
use crate::records::flight::FlightRecord;
use crate::records::inputs::{batch, fit_normalisation_for, precision_tensor};
use crate::records::window::{StreamInputs, WINDOW_FRAMES, Window, cut_window, window_starts};
use crate::training::loss::losses;
use crate::training::param_ids::ParamIds;

/// Errors of training and of loading a model directory.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// No flight to train or to validate on.
    #[error(
        "no {kind} flight (validation holds out whole flights: give two flights or more, or validation flights of their own)"
    )]
    NoFlights {
        /// `training` or `validation`.
        kind: &'static str,
    },
    /// A flight both to train and to validate on.
    #[error("the flight {0} is among both the training and the validation flights")]
    SharedFlight(String),
    /// A resumed training given other flights than it was started with.
    #[error(
        "{path}: the training was started on the {kind} flights {stored:?}, not {given:?}; resume it with the same data"
    )]
    FlightsChanged {
        /// The training state.
        path: PathBuf,
        /// `training` or `validation`.
        kind: &'static str,
        /// The flights the state names.
        stored: Vec<String>,
        /// The flights given now.
        given: Vec<String>,
    },
    /// No flight is long enough for one window.
    #[error("no {kind} flight has {frames} frames for one window")]
    NoWindows {
        /// `training` or `validation`.
        kind: &'static str,
        /// Frames per window.
        frames: usize,
    },
    /// A loss became NaN or infinite; the last checkpoint is kept.
    #[error(
        "the {term} loss is {value} at epoch {epoch}, batch {batch}; training stopped, the last good checkpoint is kept in {dir}"
    )]
    NonFinite {
        /// Which term.
        term: &'static str,
        /// Its value.
        value: f32,
        /// Epoch (1-based).
        epoch: usize,
        /// Batch within the epoch (1-based).
        batch: usize,
        /// The model directory.
        dir: PathBuf,
    },
    /// The compute device asked for cannot be had.
    #[error(transparent)]
    Device(#[from] ComputeError),
    /// A file of the model directory could not be read or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

fn file_error(path: &Path, error: impl std::fmt::Display) -> TrainError {
    TrainError::File {
        path: path.to_path_buf(),
        message: error.to_string(),
    }
}

/// How to train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Passes over the training windows.
    pub epochs: usize,
    /// Windows per batch (the paper: 32 per GPU).
    pub batch_size: usize,
    /// Frames between the starts of successive training windows.
    pub window_stride: usize,
    /// Learning rate of the mean decoder and skip connection.
    pub learning_rate_mean: f64,
    /// Learning rate of everything else (encoders, Mamba, covariance decoder).
    pub learning_rate_rest: f64,
    /// AdamW's decoupled weight decay.
    pub weight_decay: f32,
    /// Largest gradient norm per parameter tensor before clipping.
    pub gradient_clip_norm: f32,
    /// Every `validation_every`-th flight (by name order) is held out
    /// ([`FlightSplit::every`]) when no validation flights of their own are
    /// given.
    pub validation_every: usize,
    /// Seeds the weights and the batch order.
    pub seed: u64,
    /// Where the steps run. Not stored with the training: a resumed
    /// training runs where it is told to.
    #[serde(skip)]
    pub device: ComputeDevice,
}

impl Default for TrainOptions {
    /// The defaults used for the shipped model. The mean's learning rate is
    /// 1/30 of the rest's, near the paper's ratio (1e-6 mean, 1e-4
    /// covariance, batch 128 for an hour on four GPUs): a first run here
    /// with 3e-4 / 1e-3 for 4 epochs fitted the training flights' drift
    /// (validation loss 49-112) and corrected held-out flights the wrong
    /// way (RMSE 1.1-1.5x the raw VIO's). The rest's rate is a third of
    /// that run's; neither was tuned further. Eight epochs, the best kept:
    /// on the validation suite (`scenarios/suites/muse_val.toml`) the
    /// shipped model's validation loss fell to its lowest after the fourth
    /// (21.61, 20.87, 20.32, 19.05) and stayed above it after.
    fn default() -> Self {
        Self {
            epochs: 8,
            batch_size: 32,
            window_stride: 10,
            learning_rate_mean: 1e-5,
            learning_rate_rest: 3e-4,
            weight_decay: 1e-4,
            gradient_clip_norm: 1.0,
            validation_every: 5,
            seed: 0,
            device: ComputeDevice::Cpu,
        }
    }
}

/// Loss of one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochSummary {
    /// Epoch, 1-based.
    pub epoch: usize,
    /// Mean total training loss over the epoch's batches.
    pub training_loss: f64,
    /// Total loss on the validation windows after the epoch.
    pub validation_loss: f64,
    /// Validation terms: L_geo, L_s, L_nll.
    pub validation_terms: [f64; 3],
}

/// Where training stands; `training.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingState {
    /// The model's switches.
    pub spec: ModelSpec,
    /// The options training runs with.
    pub options: TrainOptions,
    /// Flights trained on.
    pub training_flights: Vec<String>,
    /// Flights held out.
    pub validation_flights: Vec<String>,
    /// Epochs done.
    pub history: Vec<EpochSummary>,
    /// Best validation loss so far (the epoch saved as `model.safetensors`).
    pub best_validation_loss: f64,
}

/// Progress of a training run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrainProgress {
    /// A batch finished: epoch (1-based), batch (1-based), batches per epoch, its loss.
    Batch {
        /// Epoch.
        epoch: usize,
        /// Batch.
        batch: usize,
        /// Batches per epoch.
        batches: usize,
        /// Total loss of the batch.
        loss: f32,
    },
    /// An epoch finished, with its validation loss.
    Epoch {
        /// Epoch.
        epoch: usize,
        /// Validation loss.
        validation_loss: f64,
    },
}

/// Flights to train on and flights to validate on (the kept epoch's
/// choice), apart by flight, each sorted by name.
#[derive(Debug, Clone)]
pub struct FlightSplit<'a> {
    /// Trained on.
    pub training: Vec<&'a FlightRecord>,
    /// Validated on.
    pub validation: Vec<&'a FlightRecord>,
}

impl<'a> FlightSplit<'a> {
    /// `flights` split by name: every `every`-th (1-based) is held out
    /// ([`split_by_name`]).
    pub fn every(flights: &'a [FlightRecord], every: usize) -> Self {
        let (training, validation) = split_by_name(flights, |f| &f.name, every);
        Self {
            training,
            validation,
        }
    }

    /// All of `training` trained on, all of `validation` (other flights,
    /// such as a validation suite's) validated on.
    pub fn separate(training: &'a [FlightRecord], validation: &'a [FlightRecord]) -> Self {
        Self {
            training: sorted_by_name(training, |f| &f.name),
            validation: sorted_by_name(validation, |f| &f.name),
        }
    }
}

fn flight_names(flights: &[&FlightRecord]) -> Vec<String> {
    flights.iter().map(|f| f.name.clone()).collect()
}

fn sorted_by_name<T>(items: &[T], name: impl Fn(&T) -> &str) -> Vec<&T> {
    let mut sorted: Vec<&T> = items.iter().collect();
    sorted.sort_by(|a, b| name(a).cmp(name(b)));
    sorted
}

/// `items` sorted by `name` and split: every `every`-th (1-based, at least
/// the 2nd) is held out, and the last one when that holds out none.
pub fn split_by_name<T>(
    items: &[T],
    name: impl Fn(&T) -> &str,
    every: usize,
) -> (Vec<&T>, Vec<&T>) {
    let sorted = sorted_by_name(items, name);
    let every = every.max(2);
    let mut training = Vec::new();
    let mut validation = Vec::new();
    for (k, item) in sorted.into_iter().enumerate() {
        if (k + 1) % every == 0 {
            validation.push(item)
        } else {
            training.push(item)
        }
    }
    if validation.is_empty()
        && let Some(last) = training.pop()
    {
        validation.push(last);
    }
    (training, validation)
}

/// Every window of `frames` frames of `flights`, `stride` apart, with the
/// image and IMU inputs `inputs` chooses.
pub fn windows_of(
    flights: &[&FlightRecord],
    frames: usize,
    stride: usize,
    inputs: StreamInputs,
) -> Vec<Window> {
    flights
        .iter()
        .flat_map(|flight| {
            window_starts(flight.frames.len(), frames, stride)
                .into_iter()
                .map(|start| cut_window(flight, start, frames, inputs))
        })
        .collect()
}

/// Shards of a training batch on the CPU. A fixed count, not one per
/// core, so that a step's sums, and so the trained weights, are the same
/// on every machine.
pub const CPU_SHARDS: usize = 2;

/// A model and its optimisers on an autodiff device.
pub struct Trainer {
    /// The model being trained.
    pub model: Muse,
    /// Its configuration.
    pub config: MuseConfig,
    optimizer_mean: ModuleOptimizer,
    optimizer_rest: ModuleOptimizer,
    options: TrainOptions,
    precision: Tensor<2>,
    device: Device,
    /// One thread pool per shard, each with its share of the caller's
    /// threads; on a GPU, which takes the batch as one, a single pool
    /// with all of them.
    shard_pools: Vec<rayon::ThreadPool>,
}

/// One shard's share of a step: its loss terms (L_geo, L_s, L_nll, total)
/// and the gradients of its total loss times its share of the batch,
/// those of the mean head apart.
struct ShardGradients {
    values: [f32; 4],
    mean: Option<GradientsParams>,
    rest: GradientsParams,
}

/// The forward and backward pass of `windows`, `weight` of the batch, on
/// `model`'s own autodiff graph on `device`.
fn shard_gradients(
    model: Muse,
    windows: &[&Window],
    config: &MuseConfig,
    precision: &Tensor<2>,
    device: &Device,
    weight: f32,
) -> Result<ShardGradients, (&'static str, f32)> {
    let batch = batch(
        windows,
        &config.normalisation,
        config.spec.covariance_base,
        device,
    );
    let output = model.forward(&batch.input);
    let terms = losses(
        output.mean,
        output.ldl,
        batch.target,
        precision,
        batch.base.as_ref(),
    );
    let total = terms.total(config.spec.mode == MuseMode::NonZeroMean);
    let values = [
        scalar(&terms.geodesic),
        scalar(&terms.smoothness),
        scalar(&terms.nll),
        scalar(&total),
    ];
    for (name, value) in ["L_geo", "L_s", "L_nll", "total"].into_iter().zip(values) {
        if !value.is_finite() {
            return Err((name, value));
        }
    }
    let mut grads = (total * weight).backward();
    let mean = model
        .mean_head
        .as_ref()
        .map(|head| GradientsParams::from_module(&mut grads, head));
    let rest = GradientsParams::from_grads(grads, &model);
    Ok(ShardGradients { values, mean, rest })
}

/// Thread pools that split the caller's threads evenly among `shards`
/// (one thread each when there are fewer threads than shards).
fn shard_pools(shards: usize) -> Vec<rayon::ThreadPool> {
    let threads = (rayon::current_num_threads() / shards).max(1);
    (0..shards)
        .map(|shard| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(move |k| format!("muse-train-shard{shard}-{k}"))
                .build()
                .unwrap_or_else(|error| {
                    panic!("training: no thread pool for shard {shard}: {error}")
                })
        })
        .collect()
}

impl Trainer {
    /// A fresh model for `config`, seeded by `options.seed`, on `device`
    /// (an autodiff device).
    pub fn new(config: MuseConfig, options: TrainOptions, device: &Device) -> Self {
        let model = seeded(device, options.seed, |device| config.init(device));
        Self::with_model(model, config, options, device)
    }

    fn with_model(model: Muse, config: MuseConfig, options: TrainOptions, device: &Device) -> Self {
        let shards = if *device == Device::flex().autodiff() {
            CPU_SHARDS
        } else {
            1
        };
        Self::with_shards(model, config, options, device, shards)
    }

    fn with_shards(
        model: Muse,
        config: MuseConfig,
        options: TrainOptions,
        device: &Device,
        shards: usize,
    ) -> Self {
        let optimizer = || {
            AdamWConfig::new()
                .with_weight_decay(options.weight_decay)
                .with_grad_clipping(Some(GradientClippingConfig::Norm(
                    options.gradient_clip_norm,
                )))
                .init()
        };
        let precision = precision_tensor(&config.normalisation, device);
        Self {
            model,
            config,
            optimizer_mean: optimizer(),
            optimizer_rest: optimizer(),
            options,
            precision,
            device: device.clone(),
            shard_pools: shard_pools(shards),
        }
    }

    /// Shards a batch is cut into: [`CPU_SHARDS`] on the CPU, 1 on a GPU.
    pub fn shards(&self) -> usize {
        self.shard_pools.len()
    }

    /// One optimisation step on `windows`; returns the batch's loss terms
    /// (L_geo, L_s, L_nll) and total, or the name of a non-finite term.
    ///
    /// Each shard's pass runs on a fork of the model (its own autodiff
    /// graph) in its own pool; its loss is weighted by its share of the
    /// windows, so the summed gradients and the loss terms are those of
    /// the whole batch's mean.
    pub fn step(&mut self, windows: &[&Window]) -> Result<[f32; 4], (&'static str, f32)> {
        let shard_len = windows.len().div_ceil(self.shards()).max(1);
        let shards: Vec<(&[&Window], f32)> = windows
            .chunks(shard_len)
            .map(|shard| (shard, shard.len() as f32 / windows.len() as f32))
            .collect();
        let (config, precision, device) = (&self.config, &self.precision, &self.device);
        let results: Vec<Result<ShardGradients, (&'static str, f32)>> =
            std::thread::scope(|scope| {
                let passes: Vec<_> = shards
                    .iter()
                    .zip(&self.shard_pools)
                    .map(|(&(shard, weight), pool)| {
                        let model = self.model.clone().fork(device);
                        scope.spawn(move || {
                            pool.install(|| {
                                shard_gradients(model, shard, config, precision, device, weight)
                            })
                        })
                    })
                    .collect();
                passes
                    .into_iter()
                    .map(|pass| {
                        pass.join()
                            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
                    })
                    .collect()
            });
        let mut values = [0.0f32; 4];
        let mut mean_grads = GradientsAccumulator::new();
        let mut rest_grads = GradientsAccumulator::new();
        for ((_, weight), result) in shards.iter().zip(results) {
            let gradients = result?;
            for (sum, value) in values.iter_mut().zip(gradients.values) {
                *sum += weight * value;
            }
            if let (Some(head), Some(grads)) = (&self.model.mean_head, gradients.mean) {
                mean_grads.accumulate(head, grads);
            }
            rest_grads.accumulate(&self.model, gradients.rest);
        }
        let model = self.model.clone();
        let model = if model.mean_head.is_some() {
            self.optimizer_mean
                .step(self.options.learning_rate_mean, model, mean_grads.grads())
        } else {
            model
        };
        self.model =
            self.optimizer_rest
                .step(self.options.learning_rate_rest, model, rest_grads.grads());
        Ok(values)
    }

    /// Mean loss terms (L_geo, L_s, L_nll, total) over `windows` without
    /// training, batch by batch.
    pub fn evaluate(&self, windows: &[Window]) -> [f64; 4] {
        let model = self.model.valid();
        let device = self.device.clone().inner();
        let precision = precision_tensor(&self.config.normalisation, &device);
        let with_mean = self.config.spec.mode == MuseMode::NonZeroMean;
        let mut sums = [0.0f64; 4];
        let mut count = 0usize;
        for chunk in windows.chunks(self.options.batch_size.max(1)) {
            let refs: Vec<&Window> = chunk.iter().collect();
            let batch = batch(
                &refs,
                &self.config.normalisation,
                self.config.spec.covariance_base,
                &device,
            );
            let output = model.forward(&batch.input);
            let terms = losses(
                output.mean,
                output.ldl,
                batch.target,
                &precision,
                batch.base.as_ref(),
            );
            let total = terms.total(with_mean);
            let values = [
                scalar(&terms.geodesic),
                scalar(&terms.smoothness),
                scalar(&terms.nll),
                scalar(&total),
            ];
            for (sum, value) in sums.iter_mut().zip(values) {
                *sum += f64::from(value) * chunk.len() as f64;
            }
            count += chunk.len();
        }
        sums.map(|sum| sum / count.max(1) as f64)
    }
}

fn scalar(tensor: &Tensor<1>) -> f32 {
    tensor
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .map_or(f32::NAN, |values| values[0])
}

/// Paths of a model directory's files.
#[derive(Debug, Clone)]
pub struct ModelDir(PathBuf);

impl ModelDir {
    /// The directory.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self(dir.into())
    }

    /// `config.json`.
    pub fn config(&self) -> PathBuf {
        self.0.join("config.json")
    }

    /// `model.safetensors`: the best weights.
    pub fn best_weights(&self) -> PathBuf {
        self.0.join("model.safetensors")
    }

    /// `last.safetensors`: the weights where training stopped.
    pub fn last_weights(&self) -> PathBuf {
        self.0.join("last.safetensors")
    }

    /// `empirical.json`: the empirical-covariance baseline fitted on the
    /// training windows.
    pub fn empirical(&self) -> PathBuf {
        self.0.join("empirical.json")
    }

    /// `training.json`.
    pub fn state(&self) -> PathBuf {
        self.0.join("training.json")
    }

    fn optimizer(&self, part: &str) -> PathBuf {
        self.0.join(format!("optimizer-{part}.bin"))
    }

    /// `param-ids.json`: the ids under which the optimizer states keep each
    /// parameter of `last.safetensors`.
    fn param_ids(&self) -> PathBuf {
        self.0.join("param-ids.json")
    }

    /// The directory itself.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

/// Writes `bytes` to `path` atomically ([`write_file_atomically`]).
fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    write_file_atomically(path, bytes).map_err(|e| file_error(path, e))
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), TrainError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| file_error(path, e))?;
    write_bytes(path, text.as_bytes())
}

/// Reads a JSON file of a model directory.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, TrainError> {
    let text = fs::read_to_string(path).map_err(|e| file_error(path, e))?;
    serde_json::from_str(&text).map_err(|e| file_error(path, e))
}

/// Saves the model's weights as the encoders' are saved
/// ([`crate::network::encoders::save_weights`]: atomically, as safetensors).
fn save_weights(model: &Muse, path: &Path) -> Result<(), TrainError> {
    crate::network::encoders::save_weights(model, path).map_err(|e| file_error(path, e.message))
}

fn load_optimizer(optimizer: ModuleOptimizer, path: &Path) -> Result<ModuleOptimizer, TrainError> {
    let bytes = fs::read(path).map_err(|e| file_error(path, e))?;
    optimizer
        .from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| file_error(path, format!("{e:?}")))
}

/// Loads `config.json` and the weights at `weights` onto `device`.
pub fn load_model(
    dir: &ModelDir,
    weights: &Path,
    device: &Device,
) -> Result<(Muse, MuseConfig), TrainError> {
    let config: MuseConfig = read_json(&dir.config())?;
    if config.format != MODEL_FORMAT {
        return Err(file_error(
            &dir.config(),
            format!(
                "model format {}, this build reads format {MODEL_FORMAT} (errors in the window's frame, not the VIO's world): retrain it with muse train",
                config.format
            ),
        ));
    }
    if config.spec.covariance_base == CovarianceBase::Empirical
        && config.normalisation.empirical_factors.is_empty()
    {
        return Err(file_error(
            &dir.config(),
            "covariance base empirical, but normalisation.empirical_factors is missing or empty",
        ));
    }
    // Its random weights are replaced; drawn under the lock, so that they
    // take no numbers from an initialisation beside this load.
    let mut model = seeded(device, 0, |device| config.init(device));
    let mut store = SafetensorsStore::from_file(weights);
    let result = model
        .load_from(&mut store)
        .map_err(|e| file_error(weights, format!("{e:?}")))?;
    if !result.missing.is_empty() {
        return Err(file_error(
            weights,
            format!(
                "missing tensors {:?} (a model of another configuration?)",
                result.missing
            ),
        ));
    }
    Ok((model, config))
}

/// Trains a model on `flights.training`, keeping the epoch best on
/// `flights.validation` (flights whose encoder features came from the
/// encoders named `encoders`), into `dir`, or continues the training found
/// there when `resume` is set (with the spec and options stored there, up
/// to `options.epochs` epochs in all, which may extend it, and the same
/// flights); returns the final state.
pub fn train(
    flights: &FlightSplit<'_>,
    spec: ModelSpec,
    encoders: &str,
    options: TrainOptions,
    dir: &ModelDir,
    resume: bool,
    progress: &mut dyn FnMut(TrainProgress),
) -> Result<TrainingState, TrainError> {
    let FlightSplit {
        training: training_flights,
        validation: validation_flights,
    } = flights;
    for (kind, flights) in [
        ("training", training_flights),
        ("validation", validation_flights),
    ] {
        if flights.is_empty() {
            return Err(TrainError::NoFlights { kind });
        }
    }
    if let Some(shared) = training_flights
        .iter()
        .find(|t| validation_flights.iter().any(|v| v.name == t.name))
    {
        return Err(TrainError::SharedFlight(shared.name.clone()));
    }
    let stored: Option<TrainingState> = if resume && dir.state().exists() {
        Some(read_json(&dir.state())?)
    } else {
        None
    };
    if let Some(state) = &stored {
        for (kind, stored, flights) in [
            ("training", &state.training_flights, training_flights),
            ("validation", &state.validation_flights, validation_flights),
        ] {
            let given = flight_names(flights);
            if &given != stored {
                return Err(TrainError::FlightsChanged {
                    path: dir.state(),
                    kind,
                    stored: stored.clone(),
                    given,
                });
            }
        }
    }
    let inputs = stored
        .as_ref()
        .map_or(spec.inputs, |state| state.spec.inputs);
    let training = windows_of(
        training_flights,
        WINDOW_FRAMES,
        options.window_stride,
        inputs,
    );
    let validation = windows_of(
        validation_flights,
        WINDOW_FRAMES,
        options.window_stride,
        inputs,
    );
    if training.is_empty() {
        return Err(TrainError::NoWindows {
            kind: "training",
            frames: WINDOW_FRAMES,
        });
    }
    if validation.is_empty() {
        return Err(TrainError::NoWindows {
            kind: "validation",
            frames: WINDOW_FRAMES,
        });
    }
    let device = options.device.device()?.autodiff();
    fs::create_dir_all(dir.path()).map_err(|e| file_error(dir.path(), e))?;
    let (mut trainer, mut state) = if let Some(mut state) = stored {
        state.options.epochs = options.epochs;
        let (model, mut config) = load_model(dir, &dir.last_weights(), &device)?;
        if config.normalisation.recalibration != Recalibration::NONE {
            // Fitted to the weights before; `muse recalibrate` refits it.
            config.normalisation.recalibration = Recalibration::NONE;
            write_json(&dir.config(), &config)?;
        }
        let ids: ParamIds = read_json(&dir.param_ids())?;
        let (model, unmatched) = ids.restore(model);
        if !unmatched.is_empty() {
            return Err(file_error(
                &dir.param_ids(),
                format!("no id for the parameters {unmatched:?} (saved by another model?)"),
            ));
        }
        let mut trainer = Trainer::with_model(model, config, state.options.clone(), &device);
        trainer.optimizer_mean = load_optimizer(trainer.optimizer_mean, &dir.optimizer("mean"))?;
        trainer.optimizer_rest = load_optimizer(trainer.optimizer_rest, &dir.optimizer("rest"))?;
        (trainer, state)
    } else {
        let empirical =
            EmpiricalCovariances::fit(&training).map_err(|e| file_error(&dir.empirical(), e))?;
        let normalisation =
            fit_normalisation_for(&training, spec.inputs, spec.covariance_base, &empirical);
        let config = MuseConfig::paper(spec, normalisation, encoders.to_string());
        write_json(&dir.config(), &config)?;
        write_json(&dir.empirical(), &empirical)?;
        let state = TrainingState {
            spec,
            options: options.clone(),
            training_flights: flight_names(training_flights),
            validation_flights: flight_names(validation_flights),
            history: Vec::new(),
            best_validation_loss: f64::INFINITY,
        };
        (Trainer::new(config, options.clone(), &device), state)
    };
    let options = state.options.clone();
    let mut order: Vec<usize> = (0..training.len()).collect();
    let batches = training.len().div_ceil(options.batch_size.max(1));
    for epoch in state.history.len() + 1..=options.epochs {
        let mut rng = ChaCha8Rng::seed_from_u64(
            options.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        order.shuffle(&mut rng);
        let mut loss_sum = 0.0f64;
        for (index, chunk) in order.chunks(options.batch_size.max(1)).enumerate() {
            let refs: Vec<&Window> = chunk.iter().map(|&k| &training[k]).collect();
            let values = trainer
                .step(&refs)
                .map_err(|(term, value)| TrainError::NonFinite {
                    term,
                    value,
                    epoch,
                    batch: index + 1,
                    dir: dir.path().to_path_buf(),
                })?;
            loss_sum += f64::from(values[3]);
            progress(TrainProgress::Batch {
                epoch,
                batch: index + 1,
                batches,
                loss: values[3],
            });
        }
        let [geodesic, smoothness, nll, validation_loss] = trainer.evaluate(&validation);
        state.history.push(EpochSummary {
            epoch,
            training_loss: loss_sum / batches as f64,
            validation_loss,
            validation_terms: [geodesic, smoothness, nll],
        });
        if validation_loss < state.best_validation_loss {
            state.best_validation_loss = validation_loss;
            save_weights(&trainer.model, &dir.best_weights())?;
        }
        save_weights(&trainer.model, &dir.last_weights())?;
        for (part, optimizer) in [
            ("mean", &trainer.optimizer_mean),
            ("rest", &trainer.optimizer_rest),
        ] {
            let path = dir.optimizer(part);
            let bytes = optimizer
                .into_bytes()
                .map_err(|e| file_error(&path, format!("{e:?}")))?;
            write_bytes(&path, &bytes[..])?;
        }
        write_json(&dir.param_ids(), &ParamIds::of(&trainer.model))?;
        write_json(&dir.state(), &state)?;
        progress(TrainProgress::Epoch {
            epoch,
            validation_loss,
        });
    }
    Ok(state)
}

/// Fits the recalibration of the best weights in `dir` on the chunks of
/// `flights` ([`fit_recalibration`]) and writes it into `config.json`.
pub fn recalibrate(
    dir: &ModelDir,
    flights: &[&FlightRecord],
    fit: RecalibrationFit,
) -> Result<FittedRecalibration, TrainError> {
    let estimator = MuseEstimator::load(dir.path())?;
    let chunks = evaluation_chunks(flights, estimator.config().spec.inputs);
    if chunks.is_empty() {
        return Err(TrainError::NoWindows {
            kind: "validation",
            frames: WINDOW_FRAMES,
        });
    }
    let fitted =
        fit_recalibration(&estimator, &chunks, fit).map_err(|e| file_error(&dir.config(), e))?;
    let mut config = estimator.config().clone();
    config.normalisation.recalibration = fitted.recalibration;
    write_json(&dir.config(), &config)?;
    Ok(fitted)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compute::assert_drawn_as_at_first_use;
    use crate::network::mamba::MambaConfig;
    use crate::network::model::{Modalities, TokenLayout};
    use crate::records::inputs::fit_normalisation;
    use crate::records::synthetic::mis_scaled_flight;

    const INPUTS: StreamInputs = StreamInputs::PRETRAINED;

    fn small_config(windows: &[Window]) -> MuseConfig {
        let spec = ModelSpec {
            mode: MuseMode::NonZeroMean,
            layout: TokenLayout::Concatenated,
            modalities: Modalities::ALL,
            inputs: INPUTS,
            covariance_base: CovarianceBase::Free,
        };
        let mut config = MuseConfig::paper(spec, fit_normalisation(windows, INPUTS), "test".into());
        config.image_dim = 32;
        config.imu_dim = 32;
        config.odometry_dim = 32;
        config.mamba = MambaConfig {
            width: 32,
            blocks: 2,
            state: 8,
            expand: 2,
        };
        config
    }

    #[test]
    fn initial_weights_are_the_ones_a_first_forward_pass_draws() {
        let flight = mis_scaled_flight("tiny", 130, 0.05, 0.002, 1);
        let windows = windows_of(&[&flight], WINDOW_FRAMES, 10, INPUTS);
        let config = MuseConfig::paper(
            small_config(&windows).spec,
            fit_normalisation(&windows, INPUTS),
            "test".into(),
        );
        let refs: Vec<&Window> = windows.iter().collect();
        assert_drawn_as_at_first_use(
            |device| config.init(device),
            |model, device| {
                let base = config.spec.covariance_base;
                model.forward(&batch(&refs, &config.normalisation, base, device).input);
            },
        );
    }

    #[test]
    fn training_decreases_the_loss_and_overfits_a_tiny_set() {
        let flight = mis_scaled_flight("tiny", 160, 0.05, 0.002, 1);
        let windows = windows_of(&[&flight], WINDOW_FRAMES, 10, INPUTS);
        assert_eq!(windows.len(), 7);
        let options = TrainOptions {
            learning_rate_mean: 3e-3,
            learning_rate_rest: 3e-3,
            ..TrainOptions::default()
        };
        let mut trainer = Trainer::new(small_config(&windows), options, &Device::flex().autodiff());
        let before = trainer.evaluate(&windows);
        let refs: Vec<&Window> = windows.iter().collect();
        for _ in 0..150 {
            trainer.step(&refs).expect("finite losses");
        }
        let after = trainer.evaluate(&windows);
        println!("before {before:?}\nafter  {after:?}");
        assert!(
            before[0].abs() < 1e-6,
            "zero-initialised decoders start at no correction"
        );
        assert!(
            after[3] < 0.1 * before[3],
            "total loss {} -> {}",
            before[3],
            after[3]
        );
        assert!(
            after[2] < before[2] - 4.0,
            "L_nll {} -> {}",
            before[2],
            after[2]
        );
        // Removing all the error would give L_geo = -0.5 E[xi^T P xi], about
        // -2.9 with the shrunk P; the attitude part is white noise, so only
        // the translation (about half) can be learnt.
        assert!(after[0] < -1.0, "L_geo {}", after[0]);
    }

    /// The batch cut into shards, their gradients summed, takes the step
    /// the whole batch takes in one pass: the same loss terms, and the
    /// same losses after a few steps, to float rounding.
    #[test]
    fn a_step_on_shards_follows_a_step_on_the_whole_batch() {
        let flight = mis_scaled_flight("tiny", 160, 0.05, 0.002, 1);
        let windows = windows_of(&[&flight], WINDOW_FRAMES, 10, INPUTS);
        assert_eq!(windows.len(), 7, "shards of 4 and 3 windows");
        let options = TrainOptions {
            learning_rate_mean: 3e-3,
            learning_rate_rest: 3e-3,
            ..TrainOptions::default()
        };
        let config = small_config(&windows);
        let device = Device::flex().autodiff();
        let whole = Trainer::new(config.clone(), options.clone(), &device);
        assert_eq!(whole.shards(), CPU_SHARDS);
        let model = whole.model.clone();
        let mut trainers = [1, CPU_SHARDS].map(|shards| {
            Trainer::with_shards(
                model.clone(),
                config.clone(),
                options.clone(),
                &device,
                shards,
            )
        });
        let refs: Vec<&Window> = windows.iter().collect();
        for step in 0..5 {
            let [one, sharded] = trainers
                .each_mut()
                .map(|trainer| trainer.step(&refs).expect("finite losses").map(f64::from));
            assert_terms_agree(
                one,
                sharded,
                1e-4,
                &format!("of step {step}, whole batch against shards"),
            );
        }
        let [one, sharded] = trainers
            .each_ref()
            .map(|trainer| trainer.evaluate(&windows));
        println!("after 5 steps: whole batch {one:?}, shards {sharded:?}");
        assert_terms_agree(
            one,
            sharded,
            1e-4,
            "after 5 steps, whole batch against shards",
        );
    }

    /// Panics unless each loss term (L_geo, L_s, L_nll, total) of `a` and
    /// `b` agrees within `tolerance` of `max(|a|, 1)`.
    fn assert_terms_agree(a: [f64; 4], b: [f64; 4], tolerance: f64, context: &str) {
        for (term, (a, b)) in ["geo", "smoothness", "nll", "total"]
            .iter()
            .zip(a.iter().zip(&b))
        {
            assert!(
                (a - b).abs() <= tolerance * a.abs().max(1.0),
                "{term} {context}: {a} against {b}"
            );
        }
    }

    /// Training on burn's wgpu backend (llvmpipe on a machine without a
    /// GPU) follows training on the CPU from the same weights: the same
    /// losses before and after a few steps, so the GPU kernels' forward
    /// and backward and the rest of the step agree with the CPU's.
    #[cfg(feature = "wgpu")]
    #[test]
    fn training_on_wgpu_follows_training_on_the_cpu() {
        let flight = mis_scaled_flight("tiny", 130, 0.05, 0.002, 1);
        let windows = windows_of(&[&flight], WINDOW_FRAMES, 10, INPUTS);
        let options = TrainOptions {
            learning_rate_mean: 3e-3,
            learning_rate_rest: 3e-3,
            ..TrainOptions::default()
        };
        let config = small_config(&windows);
        let mut cpu = Trainer::new(config.clone(), options.clone(), &Device::flex().autodiff());
        let gpu_device = ComputeDevice::Wgpu
            .device()
            .unwrap_or_else(|error| panic!("{error}"))
            .autodiff();
        let mut gpu = Trainer::with_model(
            cpu.model.clone().fork(&gpu_device),
            config,
            options,
            &gpu_device,
        );
        let refs: Vec<&Window> = windows.iter().collect();
        for steps in [0, 5] {
            for _ in 0..steps {
                cpu.step(&refs).expect("finite losses on the CPU");
                gpu.step(&refs).expect("finite losses on wgpu");
            }
            let (on_cpu, on_gpu) = (cpu.evaluate(&windows), gpu.evaluate(&windows));
            println!("after {steps} steps: cpu {on_cpu:?}, wgpu {on_gpu:?}");
            assert_terms_agree(
                on_cpu,
                on_gpu,
                1e-3,
                &format!("after {steps} steps, cpu against wgpu"),
            );
        }
    }

    #[test]
    fn training_writes_a_model_directory_that_resumes_where_it_stopped() {
        let flights = [
            mis_scaled_flight("a", 130, 0.05, 0.002, 1),
            mis_scaled_flight("b", 130, 0.03, 0.002, 2),
        ];
        let dir = tempfile::tempdir().expect("temporary folder");
        let model_dir = ModelDir::new(dir.path().join("model"));
        let spec = ModelSpec {
            mode: MuseMode::NonZeroMean,
            layout: TokenLayout::Concatenated,
            modalities: Modalities::ALL,
            inputs: INPUTS,
            covariance_base: CovarianceBase::Free,
        };
        let options = TrainOptions {
            epochs: 1,
            validation_every: 2,
            ..TrainOptions::default()
        };
        let split = FlightSplit::every(&flights, options.validation_every);
        let first = train(
            &split,
            spec,
            "test",
            options.clone(),
            &model_dir,
            false,
            &mut |_| {},
        )
        .expect("first epoch");
        assert_eq!(first.training_flights, vec!["a".to_string()]);
        assert_eq!(first.validation_flights, vec!["b".to_string()]);
        // Resumed on other flights, it is refused, naming its state file.
        let other = [mis_scaled_flight("c", 130, 0.03, 0.002, 3)];
        let changed = train(
            &FlightSplit::separate(&flights, &other),
            spec,
            "test",
            options.clone(),
            &model_dir,
            true,
            &mut |_| {},
        );
        assert!(
            matches!(&changed, Err(TrainError::FlightsChanged { path, kind: "training", .. })
                if path.ends_with("training.json")),
            "{changed:?}"
        );
        for path in [
            model_dir.config(),
            model_dir.best_weights(),
            model_dir.last_weights(),
            model_dir.state(),
            model_dir.empirical(),
        ] {
            assert!(path.exists(), "{} missing", path.display());
        }
        let resumed = train(
            &split,
            spec,
            "test",
            TrainOptions {
                epochs: 2,
                ..options
            },
            &model_dir,
            true,
            &mut |_| {},
        )
        .expect("resumed");
        assert_eq!(resumed.history.len(), 2);
        assert_eq!(
            resumed.history[0], first.history[0],
            "the first epoch is kept, not redone"
        );
        // The optimizer's moments and step count come back with the
        // weights: the resumed epoch is the one a straight run trains.
        let straight_dir = ModelDir::new(dir.path().join("straight"));
        let straight = train(
            &split,
            spec,
            "test",
            TrainOptions {
                epochs: 2,
                ..options.clone()
            },
            &straight_dir,
            false,
            &mut |_| {},
        )
        .expect("two epochs straight");
        // The loaded weights' memory layout can differ from the trained
        // ones', which moves the losses by a few ulps; restarted moments
        // moved L_geo by 6e-5 (13 %) here.
        let (resumed, straight) = (&resumed.history[1], &straight.history[1]);
        let close = |a: f64, b: f64, tolerance: f64| (a - b).abs() <= tolerance;
        assert!(
            close(
                resumed.training_loss,
                straight.training_loss,
                1e-5 * straight.training_loss.abs()
            ) && close(
                resumed.validation_loss,
                straight.validation_loss,
                1e-6 * straight.validation_loss.abs()
            ) && (0..3).all(|k| close(
                resumed.validation_terms[k],
                straight.validation_terms[k],
                1e-6
            )),
            "resumed {resumed:?}, straight {straight:?}"
        );
        let (_, config) = load_model(&model_dir, &model_dir.best_weights(), &Device::flex())
            .expect("best weights load");
        assert_eq!(config.spec.mode, MuseMode::NonZeroMean);
        assert_eq!(config.format, MODEL_FORMAT);

        // Loading with `config` as config.json must fail; the message.
        let refusal = |config: &serde_json::Value| {
            write_json(&model_dir.config(), config).expect("rewritten");
            match load_model(&model_dir, &model_dir.best_weights(), &Device::flex()) {
                Ok(_) => panic!("loaded {config}"),
                Err(error) => error.to_string(),
            }
        };
        // A model of the first format (no `format` key: errors in the VIO's
        // world) is refused, naming its config.
        let mut old: serde_json::Value = read_json(&model_dir.config()).expect("config");
        old.as_object_mut().expect("an object").remove("format");
        let message = refusal(&old);
        assert!(
            message.contains("config.json") && message.contains("model format 1"),
            "{message}"
        );
        // An empirical-base model without its factors is refused too.
        old["format"] = MODEL_FORMAT.into();
        old["covariance_base"] = "empirical".into();
        let message = refusal(&old);
        assert!(
            message.contains("config.json") && message.contains("empirical_factors"),
            "{message}"
        );
    }

    #[test]
    fn unusable_flight_splits_are_refused_before_anything_is_written() {
        let dir = tempfile::tempdir().expect("temporary folder");
        let model_dir = ModelDir::new(dir.path().join("model"));
        let spec = ModelSpec {
            mode: MuseMode::ZeroMean,
            layout: TokenLayout::Interleaved,
            modalities: Modalities::ALL,
            inputs: INPUTS,
            covariance_base: CovarianceBase::Free,
        };
        let only = [mis_scaled_flight("only", 130, 0.0, 0.001, 1)];
        let other = [mis_scaled_flight("other", 130, 0.0, 0.001, 2)];
        let refusal = |split: &FlightSplit<'_>| {
            let error = train(
                split,
                spec,
                "test",
                TrainOptions::default(),
                &model_dir,
                false,
                &mut |_| {},
            );
            assert!(!model_dir.path().exists());
            error.err().map(|e| e.to_string())
        };
        // One flight split by name: it validates, nothing trains.
        assert!(matches!(
            refusal(&FlightSplit::every(&only, 5)),
            Some(message) if message.contains("no training flight")
        ));
        assert!(matches!(
            refusal(&FlightSplit::separate(&only, &[])),
            Some(message) if message.contains("no validation flight")
        ));
        let shared = [only[0].clone(), other[0].clone()];
        assert!(matches!(
            refusal(&FlightSplit::separate(&shared, &only)),
            Some(message) if message.contains("only") && message.contains("both")
        ));
    }
}
