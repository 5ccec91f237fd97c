//! Detectors: where each known object is in an image. The pose stages take a detection per
//! instance — a visible mask or a box — and do not care where it came from.
//!
//! - [`oracle`]: the ground truth of a BOP scene as detections (`gt-mask`, `gt-bbox`), to
//!   evaluate the pose stages alone, as the paper's "ground-truth segmentation" rows do.

pub mod oracle;

use crate::pose::segment::Detection;
use crate::world::objects::ObjectId;

/// One detected instance.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectedInstance {
    /// Which object.
    pub object_id: ObjectId,
    /// Confidence in [0, 1].
    pub score: f64,
    /// Where: a mask or a box.
    pub detection: Detection,
}
