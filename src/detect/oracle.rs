//! Ground-truth detections from a BOP scene: every annotated instance visible enough, as its
//! visible mask (`gt-mask`) or as the box of its visible part (`gt-bbox`). A box keeps the
//! pixels of whatever else lies in it — the contamination a real detector's boxes carry and
//! the scene search is meant to correct.

use super::{DetectError, DetectedInstance, Detector, DetectorInput};
use crate::dataset::bop::BopError;
use crate::dataset::reader::SceneReader;
use crate::objects::ObjectId;
use crate::pose::segment::Detection;

/// What the oracle reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OracleKind {
    /// The visible mask (`mask_visib`).
    Mask,
    /// The visible mask's bounding box.
    Box,
}

/// The annotated instances of image `im_id` with at least `min_visible_pixels` visible
/// pixels, in annotation order, each with score 1.
///
/// # Errors
/// A missing `mask_visib` folder or an unreadable mask.
pub fn oracle_detections(
    reader: &SceneReader,
    im_id: u32,
    kind: OracleKind,
    min_visible_pixels: u64,
) -> Result<Vec<DetectedInstance>, BopError> {
    let Some(gts) = reader.annotations().gt.get(&im_id) else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for (k, gt) in gts.iter().enumerate() {
        let Some(mask) = reader.load_masks(im_id, k)?.visib else {
            return Err(BopError::Invalid {
                path: reader.mask_visib_path(im_id, k),
                message: "no mask_visib folder: ground-truth detections need visible masks".into(),
            });
        };
        if mask.count() < min_visible_pixels {
            continue;
        }
        let (x0, y0, x1, y1) = mask.extent().expect("a mask with pixels has an extent");
        let bbox = [x0, y0, x1 - x0 + 1, y1 - y0 + 1];
        let detection = match kind {
            OracleKind::Mask => Detection::Mask(mask.pixels),
            OracleKind::Box => Detection::Box(bbox),
        };
        out.push(DetectedInstance {
            object_id: ObjectId(gt.obj_id),
            score: 1.0,
            bbox,
            detection,
        });
    }
    Ok(out)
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

    fn detect(&self, input: &DetectorInput<'_>) -> Result<Vec<DetectedInstance>, DetectError> {
        let image = input.annotated.ok_or(DetectError::NotAnnotated)?;
        Ok(oracle_detections(
            image.scene,
            image.im_id,
            self.kind,
            self.min_visible_pixels,
        )?)
    }
}
