//! Grading self-labels against the simulator's truth: the truth is projected into each view
//! the same way as the labels, and each label of at least [`MIN_GRADED_PIXELS`] visible
//! pixels is compared with the true label of the same object (box IoU and mask IoU).

use serde::Serialize;

use super::labeling::SelfLabel;
use super::round::{Round, RoundAssets, RoundError, project};
use crate::backend::TrueScene;
use crate::dataset::labels::ImageLabels;
use crate::eval::average_precision::iou;
use crate::render::Renderer;

/// Labels smaller than this (visible pixels) are not graded.
pub const MIN_GRADED_PIXELS: u64 = 500;

/// How good a round's labels are.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelGrade {
    /// Labels graded (over every view).
    pub labels: usize,
    /// Of those, with box IoU ≥ 0.5 against the truth.
    pub box_iou_50: usize,
    /// Mean mask IoU of the graded labels.
    pub mean_mask_iou: Option<f64>,
}

impl LabelGrade {
    /// The fraction of labels with box IoU ≥ 0.5.
    pub fn box_iou_50_fraction(&self) -> Option<f64> {
        (self.labels > 0).then(|| self.box_iou_50 as f64 / self.labels as f64)
    }
}

/// Grades `round`'s labeled images against `truth` (the world as it was during the round).
///
/// # Errors
/// A pose the renderer refuses.
pub fn grade_round(
    round: &Round,
    truth: &TrueScene,
    assets: &RoundAssets<'_>,
    unexplained_margin: f64,
) -> Result<LabelGrade, RoundError> {
    let truth: Vec<SelfLabel> = truth
        .objects
        .iter()
        .map(|o| SelfLabel {
            object_id: o.object_id,
            pose: o.pose,
            confidence: 1.0,
            views_fused: 0,
        })
        .collect();
    let mut renderer = Renderer::new();
    let mut grades = Vec::new();
    for ((_, frame, _), image) in round.views.iter().zip(&round.images) {
        let truth_labels = project(&mut renderer, frame, &truth, assets, unexplained_margin)?;
        grades.extend(grade(&image.labels, &truth_labels));
    }
    let labels = grades.len();
    Ok(LabelGrade {
        labels,
        box_iou_50: grades.iter().filter(|g| g.0 >= 0.5).count(),
        mean_mask_iou: (labels > 0)
            .then(|| grades.iter().map(|g| g.1).sum::<f64>() / labels as f64),
    })
}

/// For each label of at least [`MIN_GRADED_PIXELS`] visible pixels: box IoU and mask IoU with
/// the true label of the same object in the frame (0, 0 when the object is not seen there).
fn grade(labels: &ImageLabels, truth: &ImageLabels) -> Vec<(f64, f64)> {
    labels
        .instances
        .iter()
        .filter(|l| l.info.px_count_visib >= MIN_GRADED_PIXELS)
        .map(|l| {
            let Some(t) = truth.instances.iter().find(|t| t.obj_id == l.obj_id) else {
                return (0.0, 0.0);
            };
            let boxes = iou(
                l.info.bbox_visib.map(i64::from),
                t.info.bbox_visib.map(i64::from),
            );
            let (mut inter, mut union) = (0u64, 0u64);
            for (&a, &b) in l.mask_visib.iter().zip(&t.mask_visib) {
                inter += u64::from(a > 0 && b > 0);
                union += u64::from(a > 0 || b > 0);
            }
            (
                boxes,
                if union == 0 {
                    0.0
                } else {
                    inter as f64 / union as f64
                },
            )
        })
        .collect()
}
