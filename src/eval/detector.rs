//! Running a detector over every image of a BOP split and scoring it with
//! [`super::average_precision`]: what `physcell detect eval` and the self-learning
//! session's model comparison share.

use std::time::{Duration, Instant};

use indicatif::ProgressBar;

use super::average_precision::{
    ApOptions, DetectionEvaluation, ImageGroundTruth, image_ground_truth,
};
use crate::camera::RgbdFrame;
use crate::dataset::bop::BopError;
use crate::dataset::reader::{BopDataset, SceneReader};
use crate::detect::{DetectError, DetectedInstance, Detector, DetectorInput};

/// Why an evaluation stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvaluateError {
    /// A dataset file.
    #[error(transparent)]
    Dataset(#[from] BopError),
    /// The split holds no scene.
    #[error("{dataset}: no scenes in split {split:?}")]
    EmptySplit {
        /// Dataset root.
        dataset: String,
        /// The split.
        split: String,
    },
    /// The detector failed on an image.
    #[error("scene {scene} image {image}: {source}")]
    Detector {
        /// Scene id.
        scene: u32,
        /// Image id.
        image: u32,
        /// Why.
        source: DetectError,
    },
    /// The annotations do not support an evaluation.
    #[error("{0}")]
    Annotations(String),
    /// The per-image callback failed.
    #[error("{0}")]
    Callback(String),
}

/// One evaluated image, handed to the caller (to draw it, say).
pub struct EvaluatedImage<'a> {
    /// Scene id.
    pub scene: u32,
    /// Image id.
    pub image: u32,
    /// The image.
    pub frame: &'a RgbdFrame,
    /// The detections the protocol kept.
    pub kept: &'a [DetectedInstance],
    /// Everything the detector reported.
    pub all: &'a [DetectedInstance],
    /// The ground truth.
    pub truth: &'a ImageGroundTruth,
}

/// The scores and the time spent detecting.
pub struct SplitEvaluation {
    /// Per-class and mean AP.
    pub evaluation: DetectionEvaluation,
    /// Total inference time.
    pub detect_time: Duration,
}

impl SplitEvaluation {
    /// Mean inference time per image, ms.
    pub fn ms_per_image(&self) -> f64 {
        self.detect_time.as_secs_f64() * 1000.0 / self.evaluation.images().max(1) as f64
    }
}

/// Runs `detector` on at most `max_images` images of split `split` of `data` (scenes in id
/// order, their images in id order), calling `each` per image.
///
/// # Errors
/// Unreadable files, an empty split, annotations without visibility, a detector failure or
/// a failing `each`.
pub fn evaluate_split(
    detector: &dyn Detector,
    data: &BopDataset,
    split: &str,
    max_images: Option<usize>,
    options: ApOptions,
    progress: &ProgressBar,
    mut each: impl FnMut(&EvaluatedImage<'_>) -> Result<(), String>,
) -> Result<SplitEvaluation, EvaluateError> {
    let scene_ids = data.scenes(split);
    if scene_ids.is_empty() {
        return Err(EvaluateError::EmptySplit {
            dataset: data.root().display().to_string(),
            split: split.to_owned(),
        });
    }
    let limit = max_images.unwrap_or(usize::MAX);
    let mut scenes: Vec<(u32, SceneReader, Vec<u32>)> = Vec::new();
    let mut total = 0usize;
    for &scene_id in scene_ids {
        if total >= limit {
            break;
        }
        let reader = data.open_scene(split, scene_id)?;
        let ims: Vec<u32> = reader.image_ids().take(limit - total).collect();
        total += ims.len();
        scenes.push((scene_id, reader, ims));
    }
    progress.set_length(total as u64);
    let min_visib_fract = options.min_visib_fract;
    let mut evaluation = DetectionEvaluation::new(options);
    let mut detect_time = Duration::ZERO;
    for (scene_id, reader, ims) in &scenes {
        for &im in ims {
            let truth = ground_truth(reader, im, min_visib_fract)?;
            let frame = reader.load_frame(im)?;
            let annotations = reader.ground_truth_if(detector.needs_ground_truth(), im)?;
            let input = DetectorInput {
                frame: &frame,
                ground_truth: annotations.as_deref(),
            };
            let started = Instant::now();
            let detections = detector
                .detect(&input)
                .map_err(|source| EvaluateError::Detector {
                    scene: *scene_id,
                    image: im,
                    source,
                })?;
            detect_time += started.elapsed();
            let kept = evaluation.add_image(&truth, &detections);
            each(&EvaluatedImage {
                scene: *scene_id,
                image: im,
                frame: &frame,
                kept: &kept,
                all: &detections,
                truth: &truth,
            })
            .map_err(EvaluateError::Callback)?;
            progress.inc(1);
        }
    }
    Ok(SplitEvaluation {
        evaluation,
        detect_time,
    })
}

/// The image's ground truth, which needs `scene_gt_info.json` (its `bbox_visib` and
/// `visib_fract`) wherever the image has instances.
fn ground_truth(
    reader: &SceneReader,
    im: u32,
    min_visib_fract: f64,
) -> Result<ImageGroundTruth, EvaluateError> {
    let a = reader.annotations();
    let gt = a.gt.get(&im).map_or(&[][..], Vec::as_slice);
    let info = a.gt_info.get(&im).map_or(&[][..], Vec::as_slice);
    if gt.len() != info.len() {
        let path = reader.dir().join("scene_gt_info.json");
        if a.gt_info.is_empty() {
            return Err(EvaluateError::Annotations(format!(
                "{}: missing; evaluating a detector needs each instance's bbox_visib and \
                 visib_fract",
                path.display()
            )));
        }
        return Err(EvaluateError::Annotations(format!(
            "{}: image \"{im}\" has {} entries but scene_gt.json has {} instances",
            path.display(),
            info.len(),
            gt.len()
        )));
    }
    Ok(image_ground_truth(gt, info, min_visib_fract))
}
