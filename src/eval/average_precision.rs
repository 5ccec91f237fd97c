//! Box average precision of a detector, COCO style, with the paper's protocol (its Table 2:
//! "the most likely bounding-box prediction for each of the known classes in the scene is
//! considered and a mean average precision is calculated", IoU threshold 0.5).
//!
//! The rules, in order:
//! 1. **Ground truth** of an image: each annotated instance's `bbox_visib` (the box of its
//!    visible pixels). Instances with no visible pixel (a box of −1s or zero size) are left
//!    out. Instances whose `visib_fract` is below [`ApOptions::min_visib_fract`] are *ignore
//!    regions*: they are not counted in the recall, and a detection matched to one is neither
//!    a true nor a false positive (it is dropped from the ranking, as COCO does with its
//!    ignored boxes). An ignore region may absorb any number of detections.
//! 2. **The paper's protocol**: in each image, only the highest-scoring detection of each
//!    object the image's ground truth names (visible or not) is kept
//!    ([`most_likely_per_object`]); detections of other objects are dropped.
//! 3. **Matching**, per object over all images: detections in descending score (ties: earlier
//!    image first, then the detector's order), each matched to the unmatched, not-ignored
//!    ground-truth box of the same object in the same image with the highest IoU ≥
//!    [`ApOptions::iou_threshold`] (ties: the first annotated) → true positive; failing that,
//!    to any ignore region of that object in that image with IoU ≥ the threshold → ignored;
//!    otherwise → false positive.
//! 4. **AP**: COCO's 101-point interpolation: the precision envelope (the best precision at
//!    any recall at least as high) read at recall 0, 0.01, …, 1 (0 where the recall is never
//!    reached), averaged. An object with no (not ignored) ground-truth box has no AP and is
//!    left out of the mean; one with boxes but no detection has AP 0.
//!
//! Boxes are `[x, y, width, height]` in the inclusive-pixel convention of our masks' extents
//! (a box covers columns `x ..= x + width − 1`, as [`crate::detect::oracle`] builds it and as
//! `bbox_visib` is written), so the IoU of two boxes is exactly the ratio of pixel counts.

use std::collections::BTreeMap;

use crate::dataset::bop::{GtEntry, GtInfoEntry};
use crate::detect::{DetectedInstance, most_likely_per_object};
use crate::objects::ObjectId;

/// A box `[x, y, width, height]` in pixels, covering columns `x ..= x + width − 1` and rows
/// `y ..= y + height − 1`; a width or height ≤ 0 covers no pixel.
pub type PixelBox = [i64; 4];

/// Recall thresholds COCO reads the precision at: 0, 0.01, …, 1.
pub const RECALL_POINTS: usize = 101;

/// Options of the evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApOptions {
    /// A detection matches a box with at least this IoU. Default 0.5: the paper's ("a
    /// standard IoU value of 0.5") and COCO's AP50.
    pub iou_threshold: f64,
    /// Instances less visible than this are ignore regions. Default 0.1: BOP's rule for
    /// which instances count, the one `physcell eval` uses.
    pub min_visib_fract: f64,
}

impl Default for ApOptions {
    fn default() -> Self {
        ApOptions {
            iou_threshold: 0.5,
            min_visib_fract: 0.1,
        }
    }
}

/// Intersection over union of two boxes: intersection pixels / union pixels; 0 when either
/// covers no pixel.
pub fn iou(a: PixelBox, b: PixelBox) -> f64 {
    let area = |r: PixelBox| r[2].max(0) * r[3].max(0);
    let (area_a, area_b) = (area(a), area(b));
    if area_a == 0 || area_b == 0 {
        return 0.0;
    }
    let overlap = |a0: i64, a_len: i64, b0: i64, b_len: i64| {
        ((a0 + a_len).min(b0 + b_len) - a0.max(b0)).max(0)
    };
    let inter = overlap(a[0], a[2], b[0], b[2]) * overlap(a[1], a[3], b[1], b[3]);
    inter as f64 / (area_a + area_b - inter) as f64
}

/// One ground-truth box of an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruthBox {
    /// Which object.
    pub object_id: ObjectId,
    /// Its visible part's box.
    pub bbox: PixelBox,
    /// An ignore region (too little visible): neither counted nor penalised.
    pub ignore: bool,
}

/// What an image holds.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImageGroundTruth {
    /// The objects the image's ground truth names, visible or not, ascending, once each:
    /// the "known classes in the scene" of the protocol.
    pub known: Vec<ObjectId>,
    /// The boxes of the instances with visible pixels, in annotation order.
    pub boxes: Vec<GroundTruthBox>,
}

/// The ground truth of one image from its `scene_gt.json` and `scene_gt_info.json` entries
/// (same order, as BOP has them; extra entries on either side are ignored, the caller checks
/// the lengths): instances with no visible pixel are left out of the boxes, those less than
/// `min_visib_fract` visible are ignore regions.
pub fn image_ground_truth(
    gt: &[GtEntry],
    info: &[GtInfoEntry],
    min_visib_fract: f64,
) -> ImageGroundTruth {
    let mut known: Vec<ObjectId> = gt.iter().map(|g| ObjectId(g.obj_id)).collect();
    known.sort_unstable();
    known.dedup();
    let boxes = gt
        .iter()
        .zip(info)
        .filter(|(_, i)| i.bbox_visib[2] > 0 && i.bbox_visib[3] > 0)
        .map(|(g, i)| GroundTruthBox {
            object_id: ObjectId(g.obj_id),
            bbox: i.bbox_visib,
            ignore: i.visib_fract < min_visib_fract,
        })
        .collect();
    ImageGroundTruth { known, boxes }
}

/// A scored box of one object in image `image` (any number identifying it in the run).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RankedDetection {
    /// The image.
    pub image: usize,
    /// Confidence; higher ranks first.
    pub score: f64,
    /// The box.
    pub bbox: PixelBox,
}

/// A ground-truth box of one object in image `image`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RankedTruth {
    /// The image.
    pub image: usize,
    /// The box.
    pub bbox: PixelBox,
    /// An ignore region.
    pub ignore: bool,
}

/// What one detection turned out to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Matched a ground-truth box.
    TruePositive,
    /// Matched nothing.
    FalsePositive,
    /// Matched only an ignore region: out of the ranking.
    Ignored,
}

/// The detections of one object ranked (descending score, ties in the given order, which
/// callers keep as image order then detector order) and matched to `truths` of the same
/// object (rule 3 of the module docs). Returns `(index into detections, outcome)` in rank
/// order.
pub fn match_detections(
    detections: &[RankedDetection],
    truths: &[RankedTruth],
    iou_threshold: f64,
) -> Vec<(usize, Outcome)> {
    let mut order: Vec<usize> = (0..detections.len()).collect();
    // Stable: equal scores keep the given order.
    order.sort_by(|&a, &b| detections[b].score.total_cmp(&detections[a].score));
    let mut by_image: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (t, truth) in truths.iter().enumerate() {
        by_image.entry(truth.image).or_default().push(t);
    }
    let mut matched = vec![false; truths.len()];
    order
        .into_iter()
        .map(|d| {
            let det = &detections[d];
            let mut best: Option<(usize, f64)> = None;
            let mut hits_ignore = false;
            for &t in by_image.get(&det.image).map_or(&[][..], Vec::as_slice) {
                let truth = &truths[t];
                let overlap = iou(det.bbox, truth.bbox);
                if overlap < iou_threshold {
                    continue;
                }
                if truth.ignore {
                    hits_ignore = true;
                } else if !matched[t] && best.is_none_or(|(_, b)| overlap > b) {
                    best = Some((t, overlap));
                }
            }
            let outcome = match best {
                Some((t, _)) => {
                    matched[t] = true;
                    Outcome::TruePositive
                }
                None if hits_ignore => Outcome::Ignored,
                None => Outcome::FalsePositive,
            };
            (d, outcome)
        })
        .collect()
}

/// COCO's 101-point interpolated average precision of ranked outcomes against
/// `ground_truth` boxes (not counting ignore regions); `None` when there are none.
pub fn average_precision(outcomes: &[Outcome], ground_truth: usize) -> Option<f64> {
    if ground_truth == 0 {
        return None;
    }
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut precision = Vec::with_capacity(outcomes.len());
    let mut recall = Vec::with_capacity(outcomes.len());
    for outcome in outcomes {
        match outcome {
            Outcome::TruePositive => tp += 1,
            Outcome::FalsePositive => fp += 1,
            Outcome::Ignored => continue,
        }
        precision.push(tp as f64 / (tp + fp) as f64);
        recall.push(tp as f64 / ground_truth as f64);
    }
    // The envelope: the best precision at this recall or any higher one.
    for i in (1..precision.len()).rev() {
        precision[i - 1] = precision[i - 1].max(precision[i]);
    }
    // `i / 100` and `tp / ground_truth` are both correctly rounded quotients, so a recall that
    // equals a threshold as a fraction compares equal to it.
    let sum: f64 = (0..RECALL_POINTS)
        .map(|i| {
            let threshold = i as f64 / (RECALL_POINTS - 1) as f64;
            let first = recall.partition_point(|&r| r < threshold);
            precision.get(first).copied().unwrap_or(0.0)
        })
        .sum();
    Some(sum / RECALL_POINTS as f64)
}

/// One object's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassAp {
    /// Average precision at the IoU threshold; `None` when the object has no (not ignored)
    /// ground-truth box.
    pub ap: Option<f64>,
    /// Ground-truth boxes counted (ignore regions excluded).
    pub ground_truth: usize,
    /// Detections kept by the protocol.
    pub detections: usize,
    /// Of those, true positives.
    pub true_positives: usize,
    /// Of those, matched only an ignore region.
    pub ignored: usize,
}

/// The evaluation's result.
#[derive(Debug, Clone, PartialEq)]
pub struct ApReport {
    /// Per object seen in the ground truth or the kept detections.
    pub per_class: BTreeMap<ObjectId, ClassAp>,
    /// Mean of the APs of the objects that have one; `None` when none has.
    pub mean_ap: Option<f64>,
}

/// Mean of the defined APs; `None` when there are none.
pub fn mean_ap<'a>(aps: impl IntoIterator<Item = &'a ClassAp>) -> Option<f64> {
    let defined: Vec<f64> = aps.into_iter().filter_map(|c| c.ap).collect();
    (!defined.is_empty()).then(|| defined.iter().sum::<f64>() / defined.len() as f64)
}

/// Appends `truth`'s boxes, as image `image`, to each object's list.
pub fn rank_truths(
    truths: &mut BTreeMap<ObjectId, Vec<RankedTruth>>,
    image: usize,
    truth: &ImageGroundTruth,
) {
    for b in &truth.boxes {
        truths.entry(b.object_id).or_default().push(RankedTruth {
            image,
            bbox: b.bbox,
            ignore: b.ignore,
        });
    }
}

/// Appends `detections`, as image `image`, to each object's list.
pub fn rank_detections(
    ranked: &mut BTreeMap<ObjectId, Vec<RankedDetection>>,
    image: usize,
    detections: &[DetectedInstance],
) {
    for d in detections {
        ranked
            .entry(d.object_id)
            .or_default()
            .push(RankedDetection {
                image,
                score: d.score,
                bbox: d.bbox.map(i64::from),
            });
    }
}

/// Accumulates images, then scores them ([`DetectionEvaluation::report`]).
#[derive(Debug, Clone, Default)]
pub struct DetectionEvaluation {
    options: ApOptions,
    images: usize,
    detections: BTreeMap<ObjectId, Vec<RankedDetection>>,
    truths: BTreeMap<ObjectId, Vec<RankedTruth>>,
}

impl DetectionEvaluation {
    /// An empty evaluation.
    pub fn new(options: ApOptions) -> Self {
        DetectionEvaluation {
            options,
            ..Self::default()
        }
    }

    /// The options it was made with.
    pub fn options(&self) -> &ApOptions {
        &self.options
    }

    /// Images added so far.
    pub fn images(&self) -> usize {
        self.images
    }

    /// Adds one image: its ground truth and everything the detector reported in it. Applies
    /// the paper's protocol and returns the detections kept (those that are scored).
    pub fn add_image(
        &mut self,
        truth: &ImageGroundTruth,
        detections: &[DetectedInstance],
    ) -> Vec<DetectedInstance> {
        let image = self.images;
        self.images += 1;
        rank_truths(&mut self.truths, image, truth);
        let kept = most_likely_per_object(detections, &truth.known);
        rank_detections(&mut self.detections, image, &kept);
        kept
    }

    /// AP per object and their mean.
    pub fn report(&self) -> ApReport {
        let objects: std::collections::BTreeSet<ObjectId> = self
            .truths
            .keys()
            .chain(self.detections.keys())
            .copied()
            .collect();
        let per_class: BTreeMap<ObjectId, ClassAp> = objects
            .into_iter()
            .map(|id| {
                let dets = self.detections.get(&id).map_or(&[][..], Vec::as_slice);
                let truths = self.truths.get(&id).map_or(&[][..], Vec::as_slice);
                let ground_truth = truths.iter().filter(|t| !t.ignore).count();
                let outcomes: Vec<Outcome> =
                    match_detections(dets, truths, self.options.iou_threshold)
                        .into_iter()
                        .map(|(_, o)| o)
                        .collect();
                let count = |o: Outcome| outcomes.iter().filter(|&&x| x == o).count();
                let class = ClassAp {
                    ap: average_precision(&outcomes, ground_truth),
                    ground_truth,
                    detections: dets.len(),
                    true_positives: count(Outcome::TruePositive),
                    ignored: count(Outcome::Ignored),
                };
                (id, class)
            })
            .collect();
        let mean_ap = mean_ap(per_class.values());
        ApReport { per_class, mean_ap }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::Detection;

    fn det(image: usize, score: f64, bbox: PixelBox) -> RankedDetection {
        RankedDetection { image, score, bbox }
    }

    fn truth(image: usize, bbox: PixelBox) -> RankedTruth {
        RankedTruth {
            image,
            bbox,
            ignore: false,
        }
    }

    fn outcomes(dets: &[RankedDetection], truths: &[RankedTruth]) -> Vec<Outcome> {
        match_detections(dets, truths, 0.5)
            .into_iter()
            .map(|(_, o)| o)
            .collect()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn iou_counts_pixels_of_inclusive_boxes() {
        // Identical boxes.
        assert_eq!(iou([3, 4, 10, 5], [3, 4, 10, 5]), 1.0);
        // [0, 0, 2, 2] covers pixels (0..=1, 0..=1); [1, 1, 2, 2] covers (1..=2, 1..=2): one
        // shared pixel, 4 + 4 − 1 = 7 in the union.
        assert!(close(iou([0, 0, 2, 2], [1, 1, 2, 2]), 1.0 / 7.0));
        // Touching edges share no pixel: columns 0..=1 and 2..=3.
        assert_eq!(iou([0, 0, 2, 2], [2, 0, 2, 2]), 0.0);
        // One inside the other: 4×4 = 16 of 10×10 = 100.
        assert!(close(iou([0, 0, 10, 10], [3, 3, 4, 4]), 0.16));
        // Half overlap along x: 5×10 of 10×10 + 10×10 − 50 = 150.
        assert!(close(iou([0, 0, 10, 10], [5, 0, 10, 10]), 50.0 / 150.0));
        // Single pixels: the same one, and neighbours.
        assert_eq!(iou([7, 7, 1, 1], [7, 7, 1, 1]), 1.0);
        assert_eq!(iou([7, 7, 1, 1], [8, 7, 1, 1]), 0.0);
        // Empty boxes (BOP's −1s) overlap nothing.
        assert_eq!(iou([-1, -1, -1, -1], [-1, -1, -1, -1]), 0.0);
        assert_eq!(iou([0, 0, 0, 5], [0, 0, 3, 5]), 0.0);
        // Symmetric.
        assert_eq!(
            iou([1, 2, 5, 7], [3, 1, 6, 4]),
            iou([3, 1, 6, 4], [1, 2, 5, 7])
        );
    }

    #[test]
    fn iou_agrees_with_the_oracles_box_of_a_mask_extent() {
        // A mask spanning x 2..=5 and y 1..=3 gives the oracle box [2, 1, 4, 3] (w = x1 − x0
        // + 1); the same extent written as bbox_visib matches it exactly.
        let (x0, y0, x1, y1) = (2i64, 1i64, 5i64, 3i64);
        let oracle = [x0, y0, x1 - x0 + 1, y1 - y0 + 1];
        assert_eq!(iou(oracle, [2, 1, 4, 3]), 1.0);
        // The BOP toolkit's width convention (x1 − x0) loses a column and a row: 3×2 of 4×3.
        assert!(close(iou(oracle, [2, 1, 3, 2]), 6.0 / 12.0));
    }

    #[test]
    fn perfect_detections_have_ap_one() {
        let truths = [
            truth(0, [0, 0, 10, 10]),
            truth(1, [5, 5, 10, 10]),
            truth(2, [20, 0, 4, 4]),
        ];
        let dets = [
            det(0, 0.9, [0, 0, 10, 10]),
            det(1, 0.3, [5, 5, 10, 10]),
            det(2, 0.6, [20, 0, 4, 4]),
        ];
        let o = outcomes(&dets, &truths);
        assert!(o.iter().all(|&x| x == Outcome::TruePositive));
        assert_eq!(average_precision(&o, 3), Some(1.0));
    }

    #[test]
    fn a_false_positive_ranked_above_the_only_true_positive_halves_ap() {
        // Ranked: FP (0.9), TP (0.8). Precision [0, 1/2], recall [0, 1]; the envelope is 1/2
        // everywhere, so every one of the 101 points reads 1/2.
        let truths = [truth(0, [0, 0, 10, 10])];
        let dets = [det(0, 0.8, [0, 0, 10, 10]), det(1, 0.9, [0, 0, 10, 10])];
        let o = outcomes(&dets, &truths);
        assert_eq!(o, [Outcome::FalsePositive, Outcome::TruePositive]);
        assert!(close(average_precision(&o, 1).unwrap(), 0.5));
        // Below the only true positive instead, it costs nothing.
        assert_eq!(
            average_precision(&[Outcome::TruePositive, Outcome::FalsePositive], 1),
            Some(1.0)
        );
    }

    #[test]
    fn interpolation_reads_the_envelope_at_101_recalls() {
        // Two boxes; ranked TP, FP, TP: precision [1, 1/2, 2/3], recall [1/2, 1/2, 1];
        // envelope [1, 2/3, 2/3]. Recalls 0 ..= 0.50 (51 points) read 1, 0.51 ..= 1 (50
        // points) read 2/3: AP = (51 + 50·2/3) / 101.
        let o = [
            Outcome::TruePositive,
            Outcome::FalsePositive,
            Outcome::TruePositive,
        ];
        let expected = (51.0 + 50.0 * 2.0 / 3.0) / 101.0;
        assert!(close(average_precision(&o, 2).unwrap(), expected));
        // One of two boxes found, nothing wrong: recalls 0 ..= 0.5 read 1, the rest 0.
        assert!(close(
            average_precision(&[Outcome::TruePositive], 2).unwrap(),
            51.0 / 101.0
        ));
    }

    #[test]
    fn no_detections_give_zero_and_no_ground_truth_gives_none() {
        assert_eq!(average_precision(&[], 3), Some(0.0));
        assert_eq!(average_precision(&[Outcome::FalsePositive], 3), Some(0.0));
        assert_eq!(average_precision(&[Outcome::FalsePositive], 0), None);
        assert_eq!(average_precision(&[], 0), None);
    }

    #[test]
    fn matching_takes_the_best_unmatched_box_of_the_same_image() {
        let truths = [truth(0, [0, 0, 10, 10]), truth(0, [4, 0, 10, 10])];
        // The first detection overlaps the second box better (IoU 1 vs 60/140); the second
        // detection then takes the first box (IoU 80/120 ≥ 0.5).
        let dets = [det(0, 0.9, [4, 0, 10, 10]), det(0, 0.8, [2, 0, 10, 10])];
        let m = match_detections(&dets, &truths, 0.5);
        assert_eq!(m, [(0, Outcome::TruePositive), (1, Outcome::TruePositive)]);
        // A third one on the same spot finds both taken: a duplicate is a false positive.
        let dets = [
            det(0, 0.9, [0, 0, 10, 10]),
            det(0, 0.8, [4, 0, 10, 10]),
            det(0, 0.7, [0, 0, 10, 10]),
        ];
        assert_eq!(
            outcomes(&dets, &truths),
            [
                Outcome::TruePositive,
                Outcome::TruePositive,
                Outcome::FalsePositive
            ]
        );
        // A perfect box in another image matches nothing here.
        assert_eq!(
            outcomes(&[det(1, 1.0, [0, 0, 10, 10])], &truths[..1]),
            [Outcome::FalsePositive]
        );
        // IoU exactly 0.5 is a match: [0, 0, 10, 10] against [0, 0, 10, 5] is 50 / 100.
        assert_eq!(
            outcomes(&[det(0, 1.0, [0, 0, 10, 5])], &truths[..1]),
            [Outcome::TruePositive]
        );
        // Just below it is not: 49 / 100.
        assert_eq!(
            outcomes(&[det(0, 1.0, [0, 0, 7, 7])], &truths[..1]),
            [Outcome::FalsePositive]
        );
    }

    #[test]
    fn equal_scores_rank_in_the_given_order() {
        // Both detections fit the one box; with equal scores the first given takes it.
        let truths = [truth(0, [0, 0, 10, 10])];
        let dets = [det(0, 0.5, [1, 0, 10, 10]), det(0, 0.5, [0, 0, 10, 10])];
        assert_eq!(
            match_detections(&dets, &truths, 0.5),
            [(0, Outcome::TruePositive), (1, Outcome::FalsePositive)]
        );
    }

    #[test]
    fn ignore_regions_neither_reward_nor_penalise() {
        let truths = [
            truth(0, [0, 0, 10, 10]),
            RankedTruth {
                image: 0,
                bbox: [50, 50, 10, 10],
                ignore: true,
            },
        ];
        let dets = [
            det(0, 0.95, [50, 50, 10, 10]),
            det(0, 0.9, [51, 50, 10, 10]),
            det(0, 0.8, [0, 0, 10, 10]),
        ];
        let o = outcomes(&dets, &truths);
        assert_eq!(
            o,
            [Outcome::Ignored, Outcome::Ignored, Outcome::TruePositive]
        );
        // The ignore region is not in the recall's denominator: one box, found, AP 1.
        assert_eq!(average_precision(&o, 1), Some(1.0));
        // A detection fitting both a box and an ignore region takes the box.
        let both = [
            truth(0, [0, 0, 10, 10]),
            RankedTruth {
                image: 0,
                bbox: [0, 0, 10, 10],
                ignore: true,
            },
        ];
        assert_eq!(
            outcomes(&[det(0, 1.0, [0, 0, 10, 10])], &both),
            [Outcome::TruePositive]
        );
    }

    fn gt(obj_id: u32) -> GtEntry {
        GtEntry {
            cam_r_m2c: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            cam_t_m2c: [0.0, 0.0, 500.0],
            obj_id,
        }
    }

    fn info(bbox_visib: PixelBox, visib_fract: f64) -> GtInfoEntry {
        GtInfoEntry {
            bbox_obj: bbox_visib,
            bbox_visib,
            px_count_all: 100,
            px_count_valid: 100,
            px_count_visib: (visib_fract * 100.0) as u64,
            visib_fract,
        }
    }

    fn instance(id: u32, score: f64, bbox: [u32; 4]) -> DetectedInstance {
        DetectedInstance {
            object_id: ObjectId(id),
            score,
            bbox,
            detection: Detection::Box(bbox),
        }
    }

    #[test]
    fn ground_truth_marks_barely_visible_instances_and_drops_invisible_ones() {
        let truth = image_ground_truth(
            &[gt(3), gt(1), gt(3), gt(2)],
            &[
                info([0, 0, 10, 10], 0.8),
                info([20, 20, 5, 5], 0.05),
                info([-1, -1, -1, -1], 0.0),
                info([40, 0, 8, 8], 0.1),
            ],
            0.1,
        );
        assert_eq!(truth.known, [ObjectId(1), ObjectId(2), ObjectId(3)]);
        assert_eq!(
            truth.boxes,
            [
                GroundTruthBox {
                    object_id: ObjectId(3),
                    bbox: [0, 0, 10, 10],
                    ignore: false
                },
                GroundTruthBox {
                    object_id: ObjectId(1),
                    bbox: [20, 20, 5, 5],
                    ignore: true
                },
                GroundTruthBox {
                    object_id: ObjectId(2),
                    bbox: [40, 0, 8, 8],
                    ignore: false
                },
            ]
        );
    }

    #[test]
    fn evaluation_keeps_the_most_likely_detection_per_known_object() {
        let mut eval = DetectionEvaluation::new(ApOptions::default());
        let truth = image_ground_truth(
            &[gt(1), gt(2)],
            &[info([0, 0, 10, 10], 1.0), info([30, 0, 10, 10], 1.0)],
            0.1,
        );
        let kept = eval.add_image(
            &truth,
            &[
                // A weaker duplicate of object 1 elsewhere: dropped by the protocol, so it
                // is no false positive.
                instance(1, 0.4, [60, 60, 10, 10]),
                instance(1, 0.9, [0, 0, 10, 10]),
                // Object 2 misplaced.
                instance(2, 0.7, [70, 0, 10, 10]),
                // Object 5 is not in the scene: dropped.
                instance(5, 1.0, [30, 0, 10, 10]),
            ],
        );
        assert_eq!(kept.len(), 2);
        // A second image with object 1 only, not detected.
        let truth = image_ground_truth(&[gt(1)], &[info([5, 5, 10, 10], 0.5)], 0.1);
        assert!(eval.add_image(&truth, &[]).is_empty());
        // Object 3 exists only as an ignore region; its detection is ignored.
        let truth = image_ground_truth(&[gt(3)], &[info([5, 5, 10, 10], 0.01)], 0.1);
        eval.add_image(&truth, &[instance(3, 0.9, [5, 5, 10, 10])]);
        assert_eq!(eval.images(), 3);
        let report = eval.report();
        let c1 = report.per_class[&ObjectId(1)];
        // One of two boxes found, at precision 1: 51 / 101.
        assert!(close(c1.ap.unwrap(), 51.0 / 101.0));
        assert_eq!(
            (c1.ground_truth, c1.detections, c1.true_positives),
            (2, 1, 1)
        );
        let c2 = report.per_class[&ObjectId(2)];
        assert_eq!(c2.ap, Some(0.0));
        let c3 = report.per_class[&ObjectId(3)];
        assert_eq!((c3.ap, c3.ground_truth, c3.ignored), (None, 0, 1));
        assert!(!report.per_class.contains_key(&ObjectId(5)));
        // The mean leaves object 3 out: (51/101 + 0) / 2.
        assert!(close(report.mean_ap.unwrap(), 51.0 / 101.0 / 2.0));
    }

    #[test]
    fn an_evaluation_without_ground_truth_has_no_mean() {
        let report = DetectionEvaluation::new(ApOptions::default()).report();
        assert!(report.per_class.is_empty());
        assert_eq!(report.mean_ap, None);
    }
}
