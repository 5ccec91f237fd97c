//! Retraining the detector on synthetic plus self-labeled images, scoring the new model on a
//! held-out `real`-domain set, and the decision to swap it in: only a model that scores
//! higher than the one in use replaces it. Every model is kept with its evaluation.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::ProgressBar;
use serde::Serialize;

use crate::dataset::reader::BopDataset;
use crate::detect::DetectorSpec;
use crate::eval::average_precision::ApOptions;
use crate::eval::detector::{EvaluateError, evaluate_split};
use crate::train::data::load_training_set;
use crate::train::{TrainError, TrainOptions, export_onnx, train};

/// What retraining trains on and is judged by.
#[derive(Debug, Clone)]
pub struct RetrainSettings {
    /// Synthetic BOP datasets (their `train` split) trained on with the self-labeled images.
    pub synthetic: Vec<PathBuf>,
    /// The held-out `real`-domain BOP dataset (its `test` split) models are scored on.
    pub heldout: PathBuf,
    /// At most this many held-out images are scored (all by default).
    pub max_eval_images: Option<usize>,
    /// The trainer's settings.
    pub train: TrainOptions,
    /// Start from the weights of the model in use (fine-tuning; its classes and network
    /// must be the training's) rather than from random ones.
    pub fine_tune: bool,
    /// The new model replaces the one in use only when its mAP@0.5 is higher by more than
    /// this (0: any rise; a small held-out set's score is noisy, and a margin keeps a cell
    /// from swapping on noise). In [-1, 1]: 1 never swaps (scoring only), -1 swaps in every
    /// model that can be scored.
    pub min_map_gain: f64,
}

/// Why a retraining failed (the model in use stays).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RetrainError {
    /// Reading the training images.
    #[error("training data: {0}")]
    Data(#[from] crate::train::data::TrainingDataError),
    /// Training or exporting.
    #[error("training: {0}")]
    Train(#[from] TrainError),
    /// Scoring a model.
    #[error("evaluating {model}: {source}")]
    Evaluate {
        /// The model.
        model: String,
        /// Why.
        source: EvaluateError,
    },
    /// Opening a dataset or model, or writing a file.
    #[error("{0}")]
    Io(String),
}

/// A model's score on the held-out set.
#[derive(Debug, Clone, Serialize)]
pub struct ModelScore {
    /// The model.
    pub model: PathBuf,
    /// mAP@0.5 over the objects with ground truth.
    pub map50: Option<f64>,
    /// Images scored.
    pub images: usize,
    /// Mean inference time, ms.
    pub ms_per_image: f64,
    /// Time scoring, s.
    pub seconds: f64,
}

/// One retraining.
#[derive(Debug, Clone, Serialize)]
pub struct Retrained {
    /// The new model's score.
    pub score: ModelScore,
    /// The score of the model in use before.
    pub previous: ModelScore,
    /// Whether the new model replaces it (its mAP is higher by more than the settings'
    /// `min_map_gain`).
    pub swapped: bool,
    /// Images trained on: synthetic, self-labeled.
    pub images: (usize, usize),
    /// Mean loss per epoch.
    pub epoch_losses: Vec<f64>,
    /// Time training, s.
    pub train_seconds: f64,
}

/// Scores the ONNX model at `model` on the held-out set.
///
/// # Errors
/// The model or the dataset cannot be read, or the detector fails.
pub fn score(model: &Path, settings: &RetrainSettings) -> Result<ModelScore, RetrainError> {
    let started = Instant::now();
    let failed = |source| RetrainError::Evaluate {
        model: model.display().to_string(),
        source,
    };
    let detector = DetectorSpec::Onnx(model.to_path_buf())
        .open(1)
        .map_err(|e| RetrainError::Io(format!("{}: {e}", model.display())))?;
    let data = BopDataset::open(&settings.heldout)
        .map_err(|e| RetrainError::Io(format!("{}: {e}", settings.heldout.display())))?;
    let result = evaluate_split(
        detector.as_ref(),
        &data,
        "test",
        settings.max_eval_images,
        ApOptions::default(),
        &ProgressBar::hidden(),
        |_| Ok(()),
    )
    .map_err(failed)?;
    Ok(ModelScore {
        model: model.to_path_buf(),
        map50: result.evaluation.report().mean_ap,
        images: result.evaluation.images(),
        ms_per_image: result.ms_per_image(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Trains a model on the synthetic datasets and `self_labeled` (a BOP dataset's `train`
/// split), writes it to `out` with its evaluation beside it (`out` with `.json`), and
/// compares it with `previous`. `stop` set ends the training before its next step.
///
/// # Errors
/// Reading, training, exporting or scoring fails, or a stop; nothing replaces the model in
/// use then.
pub fn retrain(
    settings: &RetrainSettings,
    self_labeled: &Path,
    out: &Path,
    previous: ModelScore,
    stop: &std::sync::atomic::AtomicBool,
    progress: &ProgressBar,
) -> Result<Retrained, RetrainError> {
    let started = Instant::now();
    let (w, h) = settings.train.input;
    // Stored a quarter larger than the input, so that random crops keep most of the view
    // (as `physcell train` does).
    let store = (w * 5 / 4, h * 5 / 4);
    let mut roots = settings.synthetic.clone();
    roots.push(self_labeled.to_path_buf());
    let set = load_training_set(&roots, "train", store.0, store.1, progress)?;
    let self_images = set
        .sources
        .iter()
        .find(|(root, _)| root == self_labeled)
        .map_or(0, |(_, n)| *n);
    let options = TrainOptions {
        init: settings.fine_tune.then(|| previous.model.clone()),
        ..settings.train.clone()
    };
    let trained = train(&set, &options, out, false, stop, progress)?;
    let bytes = export_onnx(&trained, &set, &options)?;
    let write = |path: &Path, bytes: &[u8]| {
        let partial = path.with_extension("partial");
        std::fs::write(&partial, bytes)
            .and_then(|()| std::fs::rename(&partial, path))
            .map_err(|e| RetrainError::Io(format!("{}: {e}", path.display())))
    };
    write(out, &bytes)?;
    let train_seconds = started.elapsed().as_secs_f64();
    let score = score(out, settings)?;
    let swapped = improves(score.map50, previous.map50, settings.min_map_gain);
    let retrained = Retrained {
        score,
        previous,
        swapped,
        images: (set.samples.len() - self_images, self_images),
        epoch_losses: trained.provenance.epoch_losses.clone(),
        train_seconds,
    };
    let report = serde_json::to_vec_pretty(&retrained)
        .map_err(|e| RetrainError::Io(format!("evaluation of {}: {e}", out.display())))?;
    write(&out.with_extension("json"), &report)?;
    Ok(retrained)
}

/// Whether a model scoring `new` replaces one scoring `old`: only an mAP higher by more than
/// `min_gain` does, and every one at `min_gain` −1 (a model that cannot be scored never does;
/// one that can replaces one that cannot).
pub fn improves(new: Option<f64>, old: Option<f64>, min_gain: f64) -> bool {
    match (new, old) {
        (Some(new), Some(old)) => new - old > min_gain || min_gain <= -1.0,
        (Some(_), None) => true,
        (None, _) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::improves;

    #[test]
    fn only_a_higher_score_swaps_the_model() {
        assert!(improves(Some(0.31), Some(0.30), 0.0));
        assert!(!improves(Some(0.30), Some(0.30), 0.0));
        assert!(!improves(Some(0.29), Some(0.30), 0.0));
        assert!(improves(Some(0.1), None, 0.0));
        assert!(!improves(None, Some(0.1), 0.0));
        assert!(!improves(None, None, 0.0));
        // A margin: a rise within it is noise.
        assert!(!improves(Some(0.31), Some(0.30), 0.02));
        assert!(improves(Some(0.33), Some(0.30), 0.02));
        // The ends of the range: never, and every scored model.
        assert!(!improves(Some(1.0), Some(0.0), 1.0));
        assert!(improves(Some(0.0), Some(1.0), -1.0));
        assert!(!improves(None, Some(1.0), -1.0));
    }
}
