//! What a detector's score means, measured on a validation set: the precision of everything it
//! reports above a score, and the lowest score whose detections reach a wanted precision.
//!
//! Unlike the paper's protocol ([`super::average_precision`]), which scores only each object's
//! most likely detection among the objects known to be in the image, a running cell knows
//! nothing of the scene and acts on every detection: here every detection counts. Each object's
//! detections are matched to its boxes as the AP does (highest score first, IoU ≥ 0.5, one
//! detection per box; one that meets only an ignore region — an instance less than 10 %
//! visible — is neither true nor false), then all objects' outcomes are ranked together.

use std::collections::BTreeMap;

use super::average_precision::{
    ApOptions, ImageGroundTruth, Outcome, RankedDetection, RankedTruth, match_detections,
    rank_detections, rank_truths,
};
use crate::detect::DetectedInstance;
use crate::detect::contract::Confidence;
use crate::objects::ObjectId;

/// Every detection and box of the images added so far.
#[derive(Debug, Clone, Default)]
pub struct ScoreSamples {
    options: ApOptions,
    images: usize,
    detections: BTreeMap<ObjectId, Vec<RankedDetection>>,
    truths: BTreeMap<ObjectId, Vec<RankedTruth>>,
}

/// Precision and recall of the detections scored at least `threshold`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct OperatingPoint {
    /// The score.
    pub threshold: f64,
    /// True detections over counted detections at or above it (1 when there are none).
    pub precision: f64,
    /// True detections over the boxes that count.
    pub recall: f64,
    /// Detections at or above it that count (true or false).
    pub detections: usize,
}

/// Why no threshold could be chosen.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// The precision asked for is not a fraction.
    #[error("target precision {0}: must be in (0, 1]")]
    Target(f64),
    /// No detection at any score reaches the precision.
    #[error(
        "no score reaches precision {target}: even the highest-scored detections are {best:.3} \
         precise"
    )]
    Unreachable {
        /// Asked for.
        target: f64,
        /// The best precision over any prefix of the ranking.
        best: f64,
    },
    /// The images held no detection that counts.
    #[error("no detection to calibrate on ({images} images)")]
    NoDetections {
        /// Images added.
        images: usize,
    },
}

impl ScoreSamples {
    /// No image yet.
    pub fn new(options: ApOptions) -> Self {
        ScoreSamples {
            options,
            ..Self::default()
        }
    }

    /// Images added.
    pub fn images(&self) -> usize {
        self.images
    }

    /// Adds one image: its boxes and everything the detector reported in it.
    pub fn add_image(&mut self, truth: &ImageGroundTruth, detections: &[DetectedInstance]) {
        rank_truths(&mut self.truths, self.images, truth);
        rank_detections(&mut self.detections, self.images, detections);
        self.images += 1;
    }

    /// Every counted detection's score and whether it was true, highest score first, and the
    /// number of boxes that count.
    fn ranked(&self) -> (Vec<(f64, bool)>, usize) {
        let mut ranked = Vec::new();
        for (object, detections) in &self.detections {
            let truths = self.truths.get(object).map_or(&[][..], Vec::as_slice);
            for (d, outcome) in match_detections(detections, truths, self.options.iou_threshold) {
                match outcome {
                    Outcome::TruePositive => ranked.push((detections[d].score, true)),
                    Outcome::FalsePositive => ranked.push((detections[d].score, false)),
                    Outcome::Ignored => {}
                }
            }
        }
        ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
        let boxes = self.truths.values().flatten().filter(|t| !t.ignore).count();
        (ranked, boxes)
    }

    /// Precision and recall at each of `thresholds`.
    pub fn curve(&self, thresholds: &[f64]) -> Vec<OperatingPoint> {
        let (ranked, boxes) = self.ranked();
        thresholds
            .iter()
            .map(|&threshold| {
                let above = ranked.iter().take_while(|(s, _)| *s >= threshold);
                let (count, true_count) = above.fold((0usize, 0usize), |(n, t), &(_, ok)| {
                    (n + 1, t + usize::from(ok))
                });
                point(threshold, count, true_count, boxes)
            })
            .collect()
    }

    /// The lowest score at which the detections at or above it are at least `target` precise
    /// (scores tied with it taken together), with that operating point.
    ///
    /// # Errors
    /// A target outside (0, 1], no counted detection, or no score reaching the target.
    pub fn calibrate(&self, target: f64) -> Result<OperatingPoint, CalibrationError> {
        if !(target > 0.0 && target <= 1.0) {
            return Err(CalibrationError::Target(target));
        }
        let (ranked, boxes) = self.ranked();
        if ranked.is_empty() {
            return Err(CalibrationError::NoDetections {
                images: self.images,
            });
        }
        let (mut count, mut true_count) = (0usize, 0usize);
        let (mut best, mut chosen) = (0.0f64, None);
        for (i, &(score, ok)) in ranked.iter().enumerate() {
            count += 1;
            true_count += usize::from(ok);
            // Only where the next detection scores lower: a threshold takes ties together.
            if ranked.get(i + 1).is_some_and(|next| next.0 == score) {
                continue;
            }
            let precision = true_count as f64 / count as f64;
            best = best.max(precision);
            if precision >= target {
                chosen = Some(point(score, count, true_count, boxes));
            }
        }
        chosen.ok_or(CalibrationError::Unreachable { target, best })
    }

    /// The metadata entry for a model calibrated at `point` for `target` on `dataset`.
    pub fn confidence(&self, point: &OperatingPoint, target: f64, dataset: &str) -> Confidence {
        Confidence {
            threshold: point.threshold,
            target_precision: target,
            precision: point.precision,
            recall: point.recall,
            dataset: dataset.to_owned(),
            images: self.images,
        }
    }
}

fn point(threshold: f64, count: usize, true_count: usize, boxes: usize) -> OperatingPoint {
    OperatingPoint {
        threshold,
        precision: if count == 0 {
            1.0
        } else {
            true_count as f64 / count as f64
        },
        recall: if boxes == 0 {
            0.0
        } else {
            true_count as f64 / boxes as f64
        },
        detections: count,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::Detection;
    use crate::eval::average_precision::GroundTruthBox;

    fn detection(id: u32, score: f64, bbox: [u32; 4]) -> DetectedInstance {
        DetectedInstance {
            object_id: ObjectId(id),
            score,
            bbox,
            detection: Detection::Box(bbox),
        }
    }

    fn truth(boxes: &[(u32, [i64; 4], bool)]) -> ImageGroundTruth {
        ImageGroundTruth {
            known: boxes.iter().map(|b| ObjectId(b.0)).collect(),
            boxes: boxes
                .iter()
                .map(|&(id, bbox, ignore)| GroundTruthBox {
                    object_id: ObjectId(id),
                    bbox,
                    ignore,
                })
                .collect(),
        }
    }

    /// Two images: true detections at 0.9, 0.8 and 0.5, false ones at 0.7 (wrong place) and
    /// 0.6 (an object not in the image), one on an ignore region at 0.95.
    fn samples() -> ScoreSamples {
        let mut s = ScoreSamples::new(ApOptions::default());
        s.add_image(
            &truth(&[
                (1, [0, 0, 10, 10], false),
                (2, [20, 20, 10, 10], false),
                (3, [40, 40, 10, 10], true),
            ]),
            &[
                detection(1, 0.9, [0, 0, 10, 10]),
                detection(2, 0.7, [60, 60, 10, 10]),
                detection(3, 0.95, [40, 40, 10, 10]),
            ],
        );
        s.add_image(
            &truth(&[(1, [5, 5, 10, 10], false), (2, [30, 0, 10, 10], false)]),
            &[
                detection(1, 0.8, [5, 5, 10, 10]),
                detection(4, 0.6, [0, 0, 5, 5]),
                detection(2, 0.5, [30, 0, 10, 10]),
            ],
        );
        s
    }

    #[test]
    fn the_curve_counts_every_detection_but_ignore_regions() {
        let curve = samples().curve(&[0.0, 0.65, 0.85, 0.99]);
        // All 5 counted: 3 true of 4 boxes.
        assert_eq!(curve[0].detections, 5);
        assert!((curve[0].precision - 0.6).abs() < 1e-12);
        assert!((curve[0].recall - 0.75).abs() < 1e-12);
        // ≥ 0.65: 0.9 and 0.8 true, 0.7 false.
        assert_eq!(curve[1].detections, 3);
        assert!((curve[1].precision - 2.0 / 3.0).abs() < 1e-12);
        assert!((curve[2].precision - 1.0).abs() < 1e-12);
        assert!((curve[2].recall - 0.25).abs() < 1e-12);
        assert_eq!(curve[3].detections, 0);
        assert_eq!(curve[3].precision, 1.0);
    }

    #[test]
    fn the_threshold_is_the_lowest_score_reaching_the_target() {
        let s = samples();
        // Precision by prefix: 1, 1, 2/3, 2/4, 3/5.
        let p = s.calibrate(0.9).unwrap();
        assert_eq!(p.threshold, 0.8);
        assert_eq!(p.detections, 2);
        let p = s.calibrate(0.6).unwrap();
        assert_eq!(p.threshold, 0.5, "the whole ranking is 0.6 precise");
        let p = s.calibrate(0.66).unwrap();
        assert_eq!(p.threshold, 0.7);
        let c = s.confidence(&p, 0.66, "val");
        assert_eq!((c.threshold, c.images, c.dataset.as_str()), (0.7, 2, "val"));
    }

    #[test]
    fn impossible_targets_are_refused_with_why() {
        let mut s = ScoreSamples::new(ApOptions::default());
        assert!(matches!(
            s.calibrate(0.9),
            Err(CalibrationError::NoDetections { images: 0 })
        ));
        s.add_image(
            &truth(&[(1, [0, 0, 10, 10], false)]),
            &[detection(1, 0.9, [50, 50, 10, 10])],
        );
        let err = s.calibrate(0.5).unwrap_err();
        assert!(err.to_string().contains("0.000 precise"), "{err}");
        assert!(matches!(s.calibrate(1.5), Err(CalibrationError::Target(_))));
        assert!(matches!(s.calibrate(0.0), Err(CalibrationError::Target(_))));
    }
}
