//! The built-in trainer of the segmenter ([`network::Segmenter`]) on BOP datasets, in Rust
//! with candle on the CPU (chosen over burn by measurement: BENCHMARKS.md), and its export
//! to ONNX with the [`SEGMENTER_CONTRACT`] metadata the detector reads.
//!
//! A run is seeded end to end — weight initialisation, shuffling, augmentation — and writes
//! a checkpoint (weights and optimiser state) after every epoch, so an interrupted run
//! resumes where it stopped and ends with the same model. A run starts from random weights
//! or from those of a model it exported before (`init`, fine-tuning).
//!
//! [`SEGMENTER_CONTRACT`]: crate::detect::contract::SEGMENTER_CONTRACT

pub mod adam;
pub mod augment;
mod batchnorm;
pub mod data;
mod epilogue;
mod im2col;
mod init;
mod loss;
pub mod network;
#[cfg(test)]
mod test_tensors;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use candle_core::{DType, Device, Tensor};
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::detect::contract::{
    KEY_CLASSES, KEY_CONTRACT, KEY_INPUT_SIZE, KEY_NORMALIZATION, Normalization, SEGMENTER_CONTRACT,
};
use adam::Adam;
use augment::{Augmentation, augmented};
use data::TrainingSet;
pub use loss::weighted_cross_entropy;
use network::{NetworkSpec, Segmenter};

/// Metadata key of the training provenance (JSON [`Provenance`]).
pub const KEY_PROVENANCE: &str = "physcell.provenance";

/// How to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Passes over the training set.
    pub epochs: usize,
    /// Seed of initialisation, order and augmentation.
    pub seed: u64,
    /// Network input `(width, height)`, multiples of 2^(scales − 1).
    pub input: (usize, usize),
    /// Channels at full resolution.
    pub width: usize,
    /// Resolutions of the network ([`NetworkSpec::scales`]).
    pub scales: usize,
    /// Convolutions per block ([`NetworkSpec::depth`]).
    pub depth: usize,
    /// Batch normalisation after every convolution but the head (`batchnorm`), folded
    /// into the exported model.
    pub batch_norm: bool,
    /// Images per step.
    pub batch: usize,
    /// Adam's initial step size (cosine-decayed over the epochs).
    pub learning_rate: f64,
    /// Augmentation.
    pub augmentation: Augmentation,
    /// Input scaling.
    pub normalization: Normalization,
    /// Start from this model's weights instead of random ones (fine-tuning; `init`).
    pub init: Option<PathBuf>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            epochs: 10,
            seed: 0,
            input: (128, 96),
            width: 12,
            scales: DEFAULT_SCALES,
            depth: DEFAULT_DEPTH,
            batch_norm: false,
            batch: 8,
            learning_rate: 2e-3,
            augmentation: Augmentation::default(),
            normalization: Normalization::default(),
            init: None,
        }
    }
}

/// Resolutions of a network trained with default options.
pub const DEFAULT_SCALES: usize = 5;

/// Convolutions per block of a network trained with default options.
pub const DEFAULT_DEPTH: usize = 1;

/// The scales of networks made before they were a setting.
fn first_scales() -> usize {
    3
}

/// Where a model came from, stored in its metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `(dataset, images)` trained on.
    pub datasets: Vec<(String, usize)>,
    /// Epochs, seed, input, width, batch, learning rate.
    pub epochs: usize,
    /// Seed.
    pub seed: u64,
    /// Input `(width, height)`.
    pub input: (usize, usize),
    /// Channels at full resolution.
    pub width: usize,
    /// Resolutions of the network (3 in models made before it was a setting).
    #[serde(default = "first_scales")]
    pub scales: usize,
    /// Convolutions per block (1 in models made before it was a setting).
    #[serde(default = "network::first_depth")]
    pub depth: usize,
    /// Trained with batch normalisation (folded into the exported weights).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub batch_norm: bool,
    /// Images per step.
    pub batch: usize,
    /// Initial learning rate.
    pub learning_rate: f64,
    /// The model whose weights the run started from (random weights when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<String>,
    /// Mean training loss of each epoch.
    pub epoch_losses: Vec<f64>,
}

/// What a checkpoint holds besides tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct CheckpointState {
    provenance: Provenance,
    epochs_done: usize,
    step: u64,
}

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Tensor operations.
    #[error("training: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Checkpoint files.
    #[error("{path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The model to start from ([`TrainOptions::init`]).
    #[error("starting weights {path}: {message}")]
    Init {
        /// The model.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Options that cannot work.
    #[error("{0}")]
    Options(String),
    /// A stop request ended the run between two steps.
    #[error("stopped after {epochs_done} epochs; the checkpoint holds them")]
    Stopped {
        /// Epochs finished (and checkpointed) before the stop.
        epochs_done: usize,
    },
}

/// The checkpoint files of a model written to `out`: `<out>.checkpoint.json` and
/// `<out>.checkpoint.safetensors`.
pub fn checkpoint_paths(out: &Path) -> (PathBuf, PathBuf) {
    let with = |suffix: &str| {
        let mut s = out.as_os_str().to_owned();
        s.push(suffix);
        PathBuf::from(s)
    };
    (with(".checkpoint.json"), with(".checkpoint.safetensors"))
}

/// A trained model and how it went.
pub struct Trained {
    /// The network.
    pub network: Segmenter,
    /// Provenance (with per-epoch losses).
    pub provenance: Provenance,
    /// Epochs run by this call (0 when a finished checkpoint was resumed).
    pub epochs_run: usize,
}

/// Class weights: inverse square root of each class's pixel frequency, scaled so that the
/// mean weight over all pixels is 1; classes never seen weigh 0 (they cannot occur).
/// Ignored pixels ([`data::IGNORED_LABEL`]) count for no class.
pub fn class_weights(set: &TrainingSet) -> Vec<f32> {
    let mut counts = vec![0u64; set.classes.len() + 1];
    for s in &set.samples {
        for &l in s.labels.iter().filter(|&&l| l != data::IGNORED_LABEL) {
            counts[usize::from(l)] += 1;
        }
    }
    let total: u64 = counts.iter().sum();
    let raw: Vec<f64> = counts
        .iter()
        .map(|&c| {
            if c == 0 {
                0.0
            } else {
                (total as f64 / c as f64).sqrt()
            }
        })
        .collect();
    let mean: f64 = raw
        .iter()
        .zip(&counts)
        .map(|(w, &c)| w * c as f64)
        .sum::<f64>()
        / total.max(1) as f64;
    raw.iter()
        .map(|w| (w / mean.max(f64::MIN_POSITIVE)) as f32)
        .collect()
}

/// Trains on `set`, checkpointing next to `out`; with `resume`, continues from the
/// checkpoint there when it exists and was made with the same settings. `stop` set ends the
/// run before its next step (a self-learning session's stop request must not wait for a
/// whole training).
///
/// # Errors
/// Options that cannot work, a checkpoint of other settings, tensor failures; a stop.
pub fn train(
    set: &TrainingSet,
    options: &TrainOptions,
    out: &Path,
    resume: bool,
    stop: &AtomicBool,
    progress: &ProgressBar,
) -> Result<Trained, TrainError> {
    let (w, h) = options.input;
    let spec = NetworkSpec {
        outputs: set.classes.len() + 1,
        width: options.width,
        scales: options.scales,
        depth: options.depth,
        batch_norm: options.batch_norm,
    };
    NetworkSpec::check_depth(spec.depth).map_err(TrainError::Options)?;
    let multiple = NetworkSpec::input_multiple(spec.scales).map_err(TrainError::Options)?;
    if w % multiple != 0 || h % multiple != 0 || w > set.width || h > set.height {
        return Err(TrainError::Options(format!(
            "input {w}×{h}: must be multiples of {multiple} ({} scales) and at most the stored {}×{}",
            spec.scales, set.width, set.height
        )));
    }
    if options.batch == 0 || options.epochs == 0 || set.samples.is_empty() {
        return Err(TrainError::Options(
            "batch, epochs and the training set must not be empty".into(),
        ));
    }
    let network = Segmenter::new(spec, options.seed)?;
    if let Some(model) = &options.init {
        if options.batch_norm {
            return Err(TrainError::Options(
                "--init with batch normalisation: an exported model holds its statistics folded \
                 into its convolutions, so it starts a run without --batch-norm"
                    .into(),
            ));
        }
        init::load_initial_weights(&network, model, &set.classes, options)?;
    }
    let mut adam = Adam::new(options.learning_rate);
    let mut provenance = Provenance {
        datasets: set
            .sources
            .iter()
            .map(|(p, n)| (p.display().to_string(), *n))
            .collect(),
        epochs: options.epochs,
        seed: options.seed,
        input: options.input,
        width: options.width,
        scales: options.scales,
        depth: options.depth,
        batch_norm: options.batch_norm,
        batch: options.batch,
        learning_rate: options.learning_rate,
        init: options.init.as_ref().map(|p| p.display().to_string()),
        epoch_losses: Vec::new(),
    };
    let (state_path, tensors_path) = checkpoint_paths(out);
    let mut first_epoch = 0;
    if resume && state_path.exists() {
        let state = read_checkpoint(&state_path, &tensors_path, &network, &mut adam)?;
        let same = |p: &Provenance| Provenance {
            epochs: 0,
            epoch_losses: Vec::new(),
            ..p.clone()
        };
        if same(&state.provenance) != same(&provenance) {
            return Err(TrainError::Checkpoint {
                path: state_path,
                message: "made with other datasets or settings; remove it or drop --resume".into(),
            });
        }
        first_epoch = state.epochs_done.min(options.epochs);
        provenance.epoch_losses = state.provenance.epoch_losses;
        provenance.epoch_losses.truncate(first_epoch);
        tracing::info!("resuming after epoch {first_epoch} (step {})", state.step);
    }
    let weights = Tensor::new(class_weights(set), &Device::Cpu)?;
    let batches = set.samples.len().div_ceil(options.batch);
    progress.set_length((batches * options.epochs) as u64);
    progress.set_position((batches * first_epoch) as u64);
    let parameters = network.parameters();
    for epoch in first_epoch..options.epochs {
        adam.learning_rate = options.learning_rate
            * 0.5
            * (1.0 + (std::f64::consts::PI * epoch as f64 / options.epochs as f64).cos());
        let order = epoch_order(set, options.seed, epoch as u64);
        let mut loss_sum = 0.0;
        for chunk in order.chunks(options.batch) {
            if stop.load(Ordering::Relaxed) {
                return Err(TrainError::Stopped { epochs_done: epoch });
            }
            let draws = augmented_batch(set, options, epoch as u64, chunk);
            let (x, y) = batch_tensors(&draws, w, h)?;
            let loss = weighted_cross_entropy(&network.forward(&x)?, &y, &weights)?;
            let grads = loss.backward()?;
            adam.step(&parameters, &grads)?;
            let value = f64::from(loss.to_scalar::<f32>()?);
            loss_sum += value;
            progress.set_message(format!(
                "epoch {}/{} loss {value:.3}",
                epoch + 1,
                options.epochs
            ));
            progress.inc(1);
        }
        provenance.epoch_losses.push(loss_sum / batches as f64);
        write_checkpoint(
            &state_path,
            &tensors_path,
            &network,
            &adam,
            &CheckpointState {
                provenance: provenance.clone(),
                epochs_done: epoch + 1,
                step: adam.step,
            },
        )?;
    }
    let network = if options.batch_norm {
        folded_for_export(&network, set, options)?
    } else {
        network
    };
    Ok(Trained {
        network,
        provenance,
        epochs_run: options.epochs - first_epoch,
    })
}

/// Images whose statistics the exported model normalises with (`folded_for_export`).
pub const CALIBRATION_IMAGES: usize = 256;

/// The trained `network` with its normalisation folded in, by each layer's statistics over
/// [`CALIBRATION_IMAGES`] training images drawn and augmented as in one more epoch: the
/// images a training batch sees, so the statistics are those the weights were fitted
/// under.
fn folded_for_export(
    network: &Segmenter,
    set: &TrainingSet,
    options: &TrainOptions,
) -> Result<Segmenter, TrainError> {
    let (w, h) = options.input;
    let epoch = options.epochs as u64;
    let mut order = epoch_order(set, options.seed, epoch);
    order.truncate(CALIBRATION_IMAGES);
    let mut moments = network.empty_moments();
    for chunk in order.chunks(options.batch) {
        let draws = augmented_batch(set, options, epoch, chunk);
        let (x, _) = batch_tensors(&draws, w, h)?;
        network.gather_moments(&x, &mut moments)?;
    }
    Ok(network.folded(&moments)?)
}

/// The order in which `epoch` of run `seed` visits the samples.
fn epoch_order(set: &TrainingSet, seed: u64, epoch: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..set.samples.len()).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(mix(seed, epoch, 0)));
    order
}

/// The augmented training inputs and labels of the samples `chunk` in `epoch`.
fn augmented_batch(
    set: &TrainingSet,
    options: &TrainOptions,
    epoch: u64,
    chunk: &[usize],
) -> Vec<(Vec<f32>, Vec<u8>)> {
    chunk
        .par_iter()
        .map(|&i| {
            let mut rng = ChaCha8Rng::seed_from_u64(mix(options.seed, epoch, i as u64 + 1));
            augmented(
                &set.samples[i],
                options.input,
                &options.normalization,
                &options.augmentation,
                &mut rng,
            )
        })
        .collect()
}

/// The ONNX model of a trained network, with its contract and provenance metadata.
///
/// # Errors
/// Tensor read-back failures.
pub fn export_onnx(
    trained: &Trained,
    set: &TrainingSet,
    options: &TrainOptions,
) -> Result<Vec<u8>, TrainError> {
    let (w, h) = options.input;
    let metadata = [
        (KEY_CONTRACT, SEGMENTER_CONTRACT.to_owned()),
        (KEY_CLASSES, set.classes.to_json()),
        (KEY_INPUT_SIZE, format!("{w}x{h}")),
        (
            KEY_NORMALIZATION,
            serde_json::to_string(&options.normalization).expect("serialisable"),
        ),
        (
            KEY_PROVENANCE,
            serde_json::to_string(&trained.provenance).expect("serialisable"),
        ),
    ];
    Ok(trained.network.to_onnx(w, h, &metadata)?)
}

fn batch_tensors(
    draws: &[(Vec<f32>, Vec<u8>)],
    w: usize,
    h: usize,
) -> candle_core::Result<(Tensor, Tensor)> {
    let n = draws.len();
    let x: Vec<f32> = draws.iter().flat_map(|(x, _)| x.iter().copied()).collect();
    let y: Vec<u32> = draws
        .iter()
        .flat_map(|(_, y)| y.iter().map(|&l| u32::from(l)))
        .collect();
    Ok((
        Tensor::from_vec(x, (n, 4, h, w), &Device::Cpu)?,
        Tensor::from_vec(y, (n, h, w), &Device::Cpu)?,
    ))
}

/// A seed for stream `(epoch, index)` of run `seed` (SplitMix64 finaliser).
fn mix(seed: u64, epoch: u64, index: u64) -> u64 {
    let mut z = seed
        ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn write_checkpoint(
    state_path: &Path,
    tensors_path: &Path,
    network: &Segmenter,
    adam: &Adam,
    state: &CheckpointState,
) -> Result<(), TrainError> {
    let fail = |path: &Path, e: &dyn std::fmt::Display| TrainError::Checkpoint {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let mut tensors: HashMap<String, Tensor> = network
        .parameters()
        .into_iter()
        .map(|(n, v)| (n, v.as_tensor().clone()))
        .collect();
    tensors.extend(adam.state());
    // Write both to temporaries, then rename: a crash leaves the previous checkpoint whole.
    let tmp_tensors = tensors_path.with_extension("safetensors.partial");
    candle_core::safetensors::save(&tensors, &tmp_tensors).map_err(|e| fail(&tmp_tensors, &e))?;
    let tmp_state = state_path.with_extension("json.partial");
    std::fs::write(
        &tmp_state,
        serde_json::to_string_pretty(state).expect("serialisable"),
    )
    .map_err(|e| fail(&tmp_state, &e))?;
    std::fs::rename(&tmp_tensors, tensors_path).map_err(|e| fail(tensors_path, &e))?;
    std::fs::rename(&tmp_state, state_path).map_err(|e| fail(state_path, &e))?;
    Ok(())
}

fn read_checkpoint(
    state_path: &Path,
    tensors_path: &Path,
    network: &Segmenter,
    adam: &mut Adam,
) -> Result<CheckpointState, TrainError> {
    let fail = |path: &Path, message: String| TrainError::Checkpoint {
        path: path.to_owned(),
        message,
    };
    let text = std::fs::read_to_string(state_path).map_err(|e| fail(state_path, e.to_string()))?;
    let state: CheckpointState =
        serde_json::from_str(&text).map_err(|e| fail(state_path, e.to_string()))?;
    let tensors = candle_core::safetensors::load(tensors_path, &Device::Cpu)
        .map_err(|e| fail(tensors_path, e.to_string()))?;
    for (name, var) in network.parameters() {
        let t = tensors
            .get(&name)
            .ok_or_else(|| fail(tensors_path, format!("no tensor {name:?}")))?;
        if t.dims() != var.dims() || t.dtype() != DType::F32 {
            return Err(fail(
                tensors_path,
                format!(
                    "{name:?} is {:?}, the network has {:?}",
                    t.dims(),
                    var.dims()
                ),
            ));
        }
        var.set(t)?;
    }
    adam.restore(&tensors, state.step);
    Ok(state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ignored_pixels_do_not_enter_the_loss() {
        // Two classes, four pixels; the last two are ignored in the second labeling.
        let logits = Tensor::new(
            &[[[[2.0f32, -1.0, 0.5, 3.0]], [[0.0f32, 1.0, -2.0, 0.0]]]],
            &Device::Cpu,
        )
        .unwrap();
        let weights = Tensor::new(&[1.0f32, 2.0], &Device::Cpu).unwrap();
        let loss = |labels: &[u32]| {
            let y = Tensor::from_vec(labels.to_vec(), (1, 1, 4), &Device::Cpu).unwrap();
            weighted_cross_entropy(&logits, &y, &weights)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        let ignored = u32::from(data::IGNORED_LABEL);
        let with_ignored = loss(&[0, 1, ignored, ignored]);
        // The same as the loss over the first two pixels alone, by hand.
        let log_softmax = |a: f32, b: f32, k: usize| {
            let m = a.max(b);
            let z = m + ((a - m).exp() + (b - m).exp()).ln();
            [a, b][k] - z
        };
        let expected = -(log_softmax(2.0, 0.0, 0) + 2.0 * log_softmax(-1.0, 1.0, 1)) / 3.0;
        assert!(
            (with_ignored - expected).abs() < 1e-5,
            "{with_ignored} vs {expected}"
        );
        assert!(loss(&[ignored; 4]).abs() < 1e-12);
    }
}
