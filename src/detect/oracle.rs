//! Ground-truth detections: every annotated instance it is handed that is visible enough, as its
//! visible mask (`gt-mask`) or as the box of its visible part (`gt-bbox`). A box keeps the
//! pixels of whatever else lies in it — the contamination a real detector's boxes carry and
//! the scene search is meant to correct.

use super::{
    DetectError, DetectedInstance, Detection, Detector, DetectorInput, GroundTruthInstance,
    mask_bounds,
};

/// What the oracle reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OracleKind {
    /// The visible mask (`mask_visib`).
    Mask,
    /// The visible mask's bounding box.
    Box,
}

/// The instances of `truth` with at least `min_visible_pixels` visible pixels, in annotation
/// order, each with score 1.
pub fn oracle_detections(
    truth: &[GroundTruthInstance],
    kind: OracleKind,
    min_visible_pixels: u64,
) -> Vec<DetectedInstance> {
    truth
        .iter()
        .filter_map(|gt| {
            if gt.visible_pixels() < min_visible_pixels {
                return None;
            }
            let height = gt.visible.len() as u32 / gt.width.max(1);
            let [x0, y0, x1, y1] = mask_bounds(&gt.visible, gt.width, height)?;
            let bbox = [x0, y0, x1 - x0, y1 - y0];
            let detection = match kind {
                OracleKind::Mask => Detection::Mask(gt.visible.clone()),
                OracleKind::Box => Detection::Box(bbox),
            };
            Some(DetectedInstance {
                object_id: gt.object_id,
                score: 1.0,
                bbox,
                detection,
            })
        })
        .collect()
}

/// The ground truth as a [`Detector`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OracleDetector {
    /// Masks or boxes.
    pub kind: OracleKind,
    /// Instances with fewer visible pixels are left out.
    pub min_visible_pixels: u64,
}

impl Detector for OracleDetector {
    fn describe(&self) -> String {
        match self.kind {
            OracleKind::Mask => "gt-mask".into(),
            OracleKind::Box => "gt-bbox".into(),
        }
    }

    fn needs_ground_truth(&self) -> bool {
        true
    }

    fn detect(&self, input: &DetectorInput<'_>) -> Result<Vec<DetectedInstance>, DetectError> {
        let truth = input.ground_truth.ok_or(DetectError::NotAnnotated)?;
        Ok(oracle_detections(truth, self.kind, self.min_visible_pixels))
    }
}
