//! Why a missed instance was missed: the estimate's own account of its detections
//! (`physcell estimate --json`, its `per_image` records) matched to the instances that
//! `eval` found without an estimate.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use crate::dataset::bop::BopError;
use crate::eval::average_precision::iou;

/// The reason of a missed instance that no detection of its object overlaps.
pub const NOT_DETECTED: &str = "not detected";
/// The reason of a missed instance whose detection was estimated, but whose estimate the
/// one-to-one matching gave to another instance (or that matched none).
pub const ESTIMATED_ELSEWHERE: &str = "estimated, matched to another instance";

/// A detection overlapping an instance's visible box by at least this IoU is its detection.
pub const MIN_DETECTION_IOU: f64 = 0.3;

/// One image's detections as the estimate reported them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImageDetections {
    /// `(obj_id, [x, y, w, h])` of every detection, in detection order.
    pub boxes: Vec<(u32, [u32; 4])>,
    /// Reason per dropped detection index.
    pub dropped: BTreeMap<usize, String>,
}

/// Every image's detections, by `(scene_id, im_id)`.
pub type EstimateDetections = BTreeMap<(u32, u32), ImageDetections>;

#[derive(Deserialize)]
struct Report {
    per_image: Vec<ImageRecord>,
}

#[derive(Deserialize)]
struct ImageRecord {
    scene_id: u32,
    im_id: u32,
    boxes: Vec<[u32; 5]>,
    dropped: Vec<DroppedRecord>,
}

#[derive(Deserialize)]
struct DroppedRecord {
    detection: usize,
    reason: String,
}

/// Reads the JSON `physcell estimate --json` printed.
///
/// # Errors
/// The file cannot be read, or is not such a report (line and column named).
pub fn read_estimate_detections(path: &Path) -> Result<EstimateDetections, BopError> {
    let text = std::fs::read_to_string(path).map_err(|source| BopError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let report: Report = serde_json::from_str(&text).map_err(|e| BopError::Invalid {
        path: path.to_path_buf(),
        message: format!(
            "line {} column {}: {e} (expected the output of `physcell estimate --json`)",
            e.line(),
            e.column()
        ),
    })?;
    Ok(report
        .per_image
        .into_iter()
        .map(|r| {
            let image = ImageDetections {
                boxes: r
                    .boxes
                    .iter()
                    .map(|[obj, x, y, w, h]| (*obj, [*x, *y, *w, *h]))
                    .collect(),
                dropped: r
                    .dropped
                    .into_iter()
                    .map(|d| (d.detection, d.reason))
                    .collect(),
            };
            ((r.scene_id, r.im_id), image)
        })
        .collect())
}

impl ImageDetections {
    /// Why the instance of `obj_id` with visible box `bbox_visib` was missed: the reason of
    /// the detection of that object overlapping it most (IoU ≥ [`MIN_DETECTION_IOU`]),
    /// [`ESTIMATED_ELSEWHERE`] when that detection was estimated, [`NOT_DETECTED`] when none
    /// overlaps it.
    pub fn reason_missed(&self, obj_id: u32, bbox_visib: [i64; 4]) -> &str {
        let best = self
            .boxes
            .iter()
            .enumerate()
            .filter(|(_, (o, _))| *o == obj_id)
            .map(|(i, (_, b))| (i, iou(b.map(i64::from), bbox_visib)))
            .filter(|&(_, iou)| iou >= MIN_DETECTION_IOU)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            None => NOT_DETECTED,
            Some((i, _)) => self
                .dropped
                .get(&i)
                .map_or(ESTIMATED_ELSEWHERE, String::as_str),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missed_instance_takes_the_reason_of_its_overlapping_detection() {
        let image = ImageDetections {
            boxes: vec![
                (1, [0, 0, 10, 10]),
                (1, [100, 100, 10, 10]),
                (2, [0, 0, 10, 10]),
            ],
            dropped: [(1, "no segment".to_string())].into_iter().collect(),
        };
        assert_eq!(image.reason_missed(1, [101, 101, 10, 10]), "no segment");
        assert_eq!(image.reason_missed(1, [1, 0, 10, 10]), ESTIMATED_ELSEWHERE);
        assert_eq!(image.reason_missed(1, [50, 50, 10, 10]), NOT_DETECTED);
        // Object 2's detection does not answer for object 3.
        assert_eq!(image.reason_missed(3, [0, 0, 10, 10]), NOT_DETECTED);
    }
}
