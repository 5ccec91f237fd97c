//! Estimating a BOP split: a [`Perceiver`] on every image of a split, the results CSV rows
//! (and the hypotheses each detection entered the search with), and what became of every
//! detection — what `physcell estimate` and `physcell bench estimate` run.

use indicatif::ProgressBar;
use nalgebra::Isometry3;
use serde_json::{Value, json};
use thiserror::Error;

use super::bop::BopError;
use super::reader::BopDataset;
use super::results::ResultRow;
use crate::detect::DetectedInstance;
use crate::perception::pipeline::{DropReason, ImageEstimate, InstanceEstimate};
use crate::perception::stage_times::{StageSummary, mean};
use crate::perception::{Perceiver, PerceptionError};
use crate::pose::surface::SurfaceMode;

/// Which images of which split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitSelection {
    /// The split (`test`, `val`, …).
    pub split: String,
    /// At most this many scenes, in id order.
    pub max_scenes: Option<usize>,
    /// At most this many images of each scene.
    pub max_images: Option<usize>,
    /// Keep the hypotheses each detection entered the search with.
    pub keep_candidates: bool,
}

/// A split estimated.
#[derive(Debug, Clone)]
pub struct SplitEstimate {
    /// One row per estimated instance.
    pub rows: Vec<ResultRow>,
    /// One row per hypothesis (score = its LCP), when asked for.
    pub candidates: Vec<ResultRow>,
    /// Counts, times per stage, what was dropped and why, per image: the summary `estimate
    /// --json` prints.
    pub summary: Value,
}

/// Why a split could not be estimated.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SplitError {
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
    /// A calibrated surface needs the camera's pose in the world.
    #[error(
        "{dataset}: scene {scene} image {image} has no world pose (identity cam_R_w2c, zero \
         cam_t_w2c): --surface calibrated needs one; use --surface auto"
    )]
    NoWorldPose {
        /// Dataset root.
        dataset: String,
        /// Scene id.
        scene: u32,
        /// Image id.
        image: u32,
    },
    /// Perception failed on an image.
    #[error("scene {scene} image {image}: {source}")]
    Perception {
        /// Scene id.
        scene: u32,
        /// Image id.
        image: u32,
        /// Why.
        source: PerceptionError,
    },
}

/// Runs `perceiver` on the images `selection` names (the ground truth handed to a detector
/// that reads it), one `progress` step per scene.
///
/// # Errors
/// An empty split, an unreadable image, or a pipeline failure.
pub fn estimate_split(
    perceiver: &Perceiver,
    data: &BopDataset,
    selection: &SplitSelection,
    progress: &ProgressBar,
) -> Result<SplitEstimate, SplitError> {
    let dataset = || data.root().display().to_string();
    let scene_ids: Vec<u32> = data
        .scenes(&selection.split)
        .iter()
        .copied()
        .take(selection.max_scenes.unwrap_or(usize::MAX))
        .collect();
    if scene_ids.is_empty() {
        return Err(SplitError::EmptySplit {
            dataset: dataset(),
            split: selection.split.clone(),
        });
    }
    progress.set_length(scene_ids.len() as u64);
    let calibrated = matches!(perceiver.options().surface, SurfaceMode::Calibrated(_));
    let (mut rows, mut candidates, mut images, mut expansions) =
        (Vec::new(), Vec::new(), 0usize, 0usize);
    let (mut seconds, mut search_seconds) = (0.0, 0.0);
    let mut stages = StageSummary::default();
    let mut hypothesis_seconds_per_object = Vec::new();
    let mut tally = DropTally::default();
    for scene in scene_ids {
        let reader = data.open_scene(&selection.split, scene)?;
        let ims: Vec<u32> = reader
            .image_ids()
            .take(selection.max_images.unwrap_or(usize::MAX))
            .collect();
        for im in ims {
            let frame = reader.load_frame(im)?;
            if calibrated && frame.camera_pose == Isometry3::identity() {
                return Err(SplitError::NoWorldPose {
                    dataset: dataset(),
                    scene,
                    image: im,
                });
            }
            let truth = reader.ground_truth_if(perceiver.needs_ground_truth(), im)?;
            let perceived = perceiver
                .perceive(&frame, truth.as_deref())
                .map_err(|source| SplitError::Perception {
                    scene,
                    image: im,
                    source,
                })?;
            let (detections, estimate) = (&perceived.detections, &perceived.estimate);
            // The pipeline's time, the detector's not included (as the paper reports it).
            let time = perceived.seconds - estimate.times.detect;
            stages.add(estimate.times);
            if !detections.is_empty() {
                hypothesis_seconds_per_object
                    .push(estimate.times.hypotheses / detections.len() as f64);
            }
            for d in &estimate.dropped {
                tracing::debug!(
                    "scene {scene} image {im} detection {}: no estimate ({}: {})",
                    d.detection,
                    d.reason.as_str(),
                    d.detail
                );
            }
            tally.add(scene, im, detections, estimate, time);
            let row = |e: &InstanceEstimate| ResultRow {
                scene_id: scene,
                im_id: im,
                obj_id: e.object_id.0,
                score: e.score,
                pose: e.pose,
                time,
            };
            rows.extend(estimate.estimates.iter().map(row));
            if selection.keep_candidates {
                candidates.extend(estimate.candidates.iter().map(row));
            }
            images += 1;
            seconds += time;
            search_seconds += estimate.times.search + estimate.times.polish;
            expansions += estimate.expansions;
        }
        progress.inc(1);
    }
    let per_image = seconds / images.max(1) as f64;
    let rate = if search_seconds > 0.0 {
        expansions as f64 / search_seconds
    } else {
        0.0
    };
    let summary = json!({"images": images, "instances": rows.len(), "seconds_per_image": per_image,
          "expansions_per_second": rate, "detections": tally.detections,
          "estimated": tally.estimated, "dropped": tally.counts_json(),
          "dropped_text": tally.counts_text(),
          "stages": stages.to_json(),
          "hypotheses_seconds_per_object": mean(&hypothesis_seconds_per_object),
          "threads": rayon::current_num_threads(),
          "budget_s": perceiver.options().budget.map(|b| b.as_secs_f64()),
          "budget_cuts": {"matching": tally.matching_cut, "search_images": tally.search_cut},
          "per_image": tally.per_image});
    Ok(SplitEstimate {
        rows,
        candidates,
        summary,
    })
}

/// Every detection's outcome: counts over the run and one record per image, so that `eval
/// --estimate FILE` can say why each missed instance was missed.
#[derive(Default)]
struct DropTally {
    detections: usize,
    estimated: usize,
    counts: std::collections::BTreeMap<DropReason, usize>,
    per_image: Vec<Value>,
    /// Detections whose matching the anytime budget stopped.
    matching_cut: usize,
    /// Images whose search the anytime budget stopped.
    search_cut: usize,
}

impl DropTally {
    fn add(
        &mut self,
        scene: u32,
        im: u32,
        detections: &[DetectedInstance],
        estimate: &ImageEstimate,
        seconds: f64,
    ) {
        self.detections += detections.len();
        self.estimated += estimate.estimates.len();
        self.matching_cut += estimate.budget_cuts.matching;
        self.search_cut += usize::from(estimate.budget_cuts.search);
        for d in &estimate.dropped {
            *self.counts.entry(d.reason).or_default() += 1;
        }
        let dropped: Vec<Value> = estimate
            .dropped
            .iter()
            .map(|d| {
                let det = &detections[d.detection];
                json!({"detection": d.detection, "obj_id": det.object_id.0, "bbox": det.bbox,
                       "reason": d.reason.as_str(), "detail": d.detail})
            })
            .collect();
        self.per_image.push(json!({
            "scene_id": scene, "im_id": im, "detections": detections.len(),
            "estimated": estimate.estimates.len(), "dropped": dropped,
            "boxes": detections.iter().map(|d| {
                let [x, y, w, h] = d.bbox;
                [d.object_id.0, x, y, w, h]
            }).collect::<Vec<_>>(),
            "surface": estimate.surface.source.as_str(), "walls": estimate.surface.walls,
            "seconds": seconds, "stages": estimate.times.to_json(),
            "budget_cuts": estimate.budget_cuts,
        }));
    }

    /// `{reason: count}` with every reason listed.
    fn counts_json(&self) -> Value {
        DropReason::ALL
            .iter()
            .map(|r| {
                (
                    r.as_str().to_owned(),
                    json!(self.counts.get(r).copied().unwrap_or(0)),
                )
            })
            .collect::<serde_json::Map<_, _>>()
            .into()
    }

    fn counts_text(&self) -> String {
        let parts: Vec<String> = self
            .counts
            .iter()
            .map(|(r, n)| format!("{n} {}", r.as_str()))
            .collect();
        if parts.is_empty() {
            "none dropped".into()
        } else {
            parts.join(", ")
        }
    }
}
