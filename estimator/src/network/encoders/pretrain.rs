//! The supervised loop both encoders are pretrained with: AdamW over
//! shuffled mini-batches, a validation pass after every epoch, and the
//! weights of the best validation epoch kept.

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How an encoder is pretrained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretrainOptions {
    /// Passes over the training samples.
    pub epochs: usize,
    /// Samples per optimisation step.
    pub batch_size: usize,
    /// AdamW learning rate.
    pub learning_rate: f64,
    /// Seed of the initial weights and the batch order.
    pub seed: u64,
}

/// One epoch of pretraining: mean losses over the epoch's batches and over
/// the validation samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretrainEpoch {
    /// Epoch number, from 1.
    pub epoch: usize,
    /// Mean training loss of the epoch's batches.
    pub training_loss: f64,
    /// Mean validation loss after the epoch.
    pub validation_loss: f64,
}

/// What [`fit`] reports after each batch and epoch.
#[derive(Debug, Clone, Copy)]
pub enum PretrainProgress {
    /// A batch was trained on.
    Batch {
        /// Epoch, from 1.
        epoch: usize,
        /// Batch within the epoch, from 1.
        batch: usize,
        /// Batches per epoch.
        batches: usize,
    },
    /// An epoch ended.
    Epoch {
        /// Epoch, from 1.
        epoch: usize,
        /// Validation loss after it.
        validation_loss: f64,
    },
}

/// Trains `model` (on an autodiff device) to lower `loss` (the mean loss of
/// a batch of samples, a `[1]` tensor) on `training`; returns the model of
/// the epoch with the lowest mean validation loss, on the inner device, and
/// the epochs' record. The validation loss is the sample-weighted mean of
/// `loss` over batches of `validation` run without autodiff.
pub fn fit<M, S>(
    mut model: M,
    training: &[S],
    validation: &[S],
    options: &PretrainOptions,
    device: &Device,
    loss: impl Fn(&M, &[&S], &Device) -> Tensor<1>,
    progress: &mut dyn FnMut(PretrainProgress),
) -> (M, Vec<PretrainEpoch>)
where
    M: Module + Clone,
{
    let mut optimizer = AdamWConfig::new().with_weight_decay(1e-4).init();
    let batch_size = options.batch_size.max(1);
    let batches = training.len().div_ceil(batch_size);
    let inner = device.clone().inner();
    let mut best = (f64::INFINITY, model.valid());
    let mut history = Vec::with_capacity(options.epochs);
    let mut order: Vec<usize> = (0..training.len()).collect();
    for epoch in 1..=options.epochs {
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed.wrapping_add(epoch as u64));
        order.shuffle(&mut rng);
        let mut loss_sum = 0.0f64;
        for (index, chunk) in order.chunks(batch_size).enumerate() {
            let samples: Vec<&S> = chunk.iter().map(|&k| &training[k]).collect();
            let value = loss(&model, &samples, device);
            loss_sum += scalar(&value);
            let grads = GradientsParams::from_grads(value.backward(), &model);
            model = optimizer.step(options.learning_rate, model, grads);
            progress(PretrainProgress::Batch {
                epoch,
                batch: index + 1,
                batches,
            });
        }
        let evaluated = model.valid();
        let validation_loss = mean_loss(&evaluated, validation, batch_size, &inner, &loss);
        history.push(PretrainEpoch {
            epoch,
            training_loss: loss_sum / batches.max(1) as f64,
            validation_loss,
        });
        if validation_loss < best.0 {
            best = (validation_loss, evaluated);
        }
        progress(PretrainProgress::Epoch {
            epoch,
            validation_loss,
        });
    }
    (best.1, history)
}

/// Sample-weighted mean of `loss` over batches of `samples` (0 for none).
pub fn mean_loss<M, S>(
    model: &M,
    samples: &[S],
    batch_size: usize,
    device: &Device,
    loss: &impl Fn(&M, &[&S], &Device) -> Tensor<1>,
) -> f64 {
    let mut sum = 0.0;
    for chunk in samples.chunks(batch_size.max(1)) {
        let refs: Vec<&S> = chunk.iter().collect();
        sum += scalar(&loss(model, &refs, device)) * chunk.len() as f64;
    }
    sum / samples.len().max(1) as f64
}

fn scalar(value: &Tensor<1>) -> f64 {
    value
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .map_or(f64::NAN, |values| f64::from(values[0]))
}

/// What pretraining an encoder did, saved beside its weights as JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretrainReport {
    /// The task: `keypoint` or `inertial`.
    pub task: String,
    /// The options used.
    pub options: PretrainOptions,
    /// Runs trained on, by name.
    pub training_runs: Vec<String>,
    /// Runs validated on (every 5th by name).
    pub validation_runs: Vec<String>,
    /// Training samples.
    pub training_samples: usize,
    /// Validation samples.
    pub validation_samples: usize,
    /// The epochs.
    pub history: Vec<PretrainEpoch>,
    /// Validation loss of the kept weights.
    pub best_validation_loss: f64,
    /// What the baseline is (the loss of an input-blind predictor).
    pub baseline: String,
    /// The baseline's validation loss.
    pub baseline_validation_loss: f64,
}

/// Test support: fits `new`'s model for 8 epochs (batch 16, learning rate
/// 3e-3, `seed`) and returns the final mean validation loss and the
/// history.
#[cfg(test)]
pub(crate) fn fit_briefly<M: Module + Clone, S>(
    new: impl Fn(&Device) -> M,
    training: &[S],
    validation: &[S],
    seed: u64,
    loss: impl Fn(&M, &[&S], &Device) -> Tensor<1>,
) -> (f64, Vec<PretrainEpoch>) {
    let device = Device::flex().autodiff();
    let options = PretrainOptions {
        epochs: 8,
        batch_size: 16,
        learning_rate: 3e-3,
        seed,
    };
    let (model, history) = fit(
        crate::compute::seeded(&device, seed, new),
        training,
        validation,
        &options,
        &device,
        &loss,
        &mut |_| {},
    );
    let trained = mean_loss(&model, validation, 16, &Device::flex(), &loss);
    (trained, history)
}
