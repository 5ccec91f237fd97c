//! Detectors: where each known object is in an image. The pose stages take a detection per
//! instance — a visible mask or a box — and do not care where it came from.
//!
//! - [`onnx`]: an ONNX model — the built-in segmenter ([`segmenter`]) or a YOLO-style box
//!   detector (`yolo`) — its [`contract`] read from the model's metadata;
//! - [`oracle`]: the ground truth of a BOP scene as detections (`gt-mask`, `gt-bbox`), to
//!   evaluate the pose stages alone, as the paper's "ground-truth segmentation" rows do.
//!
//! Every detector implements [`Detector`]; [`DetectorSpec`] is how the command line names
//! one (`gt-mask`, `gt-bbox`, `onnx:PATH`).

pub mod contract;
mod detection;
pub mod onnx;
pub mod oracle;
pub mod segmenter;
mod yolo;

use std::path::PathBuf;

use crate::camera::frame::RgbdFrame;
use crate::objects::ObjectId;

pub use detection::{Detection, mask_bounds};
pub use oracle::{OracleDetector, OracleKind, oracle_detections};

/// One detected instance.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectedInstance {
    /// Which object.
    pub object_id: ObjectId,
    /// Confidence in [0, 1].
    pub score: f64,
    /// Its box `[x, y, width, height]` in pixels of the frame.
    pub bbox: [u32; 4],
    /// What the pose stages use: the mask where the detector gives one, otherwise the box.
    pub detection: Detection,
}

/// What a detector is given: one RGB-D frame, and when it comes from a dataset, the ground
/// truth of that image (the oracle reports it; a model ignores it).
#[derive(Clone, Copy)]
pub struct DetectorInput<'a> {
    /// The frame.
    pub frame: &'a RgbdFrame,
    /// The image's annotated instances, when the caller has them (see
    /// [`Detector::needs_ground_truth`]).
    pub ground_truth: Option<&'a [GroundTruthInstance]>,
}

/// One annotated instance of an image: which object, and the pixels of it that are visible.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruthInstance {
    /// Which object.
    pub object_id: ObjectId,
    /// Width of the mask, px (the frame's).
    pub width: u32,
    /// Its visible pixels, row-major.
    pub visible: Vec<bool>,
}

impl GroundTruthInstance {
    /// Visible pixels.
    pub fn visible_pixels(&self) -> u64 {
        self.visible.iter().filter(|&&v| v).count() as u64
    }
}

/// Why a detector gave no answer.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The oracle was asked about a frame without its ground truth.
    #[error("the ground-truth detector needs an annotated dataset image, not a live frame")]
    NotAnnotated,
    /// A detector name that is none of the known ones.
    #[error("detector {0:?}: expected gt-mask, gt-bbox or onnx:PATH")]
    UnknownSpec(String),
    /// The model failed to load or to run.
    #[error("{0}")]
    Model(String),
}

/// A source of detections.
pub trait Detector: Send + Sync {
    /// A short description for logs and reports (`gt-bbox`, `onnx:model.onnx (tract)`).
    fn describe(&self) -> String;

    /// The inference backend that runs it (`onnxruntime`, `tract`); `None` for detectors
    /// that run no model.
    fn backend(&self) -> Option<&'static str> {
        None
    }

    /// Whether [`Detector::detect`] reads [`DetectorInput::ground_truth`]: callers that read a
    /// dataset load an image's masks only for a detector that needs them.
    fn needs_ground_truth(&self) -> bool {
        false
    }

    /// What its scores were measured to mean (a calibrated model's threshold); `None` for a
    /// detector whose scores nobody measured — the caller then takes every detection as
    /// confident — and for the ground truth.
    fn confidence(&self) -> Option<&contract::Confidence> {
        None
    }

    /// The instances found in `input`, in no particular order.
    ///
    /// # Errors
    /// See [`DetectError`].
    fn detect(&self, input: &DetectorInput<'_>) -> Result<Vec<DetectedInstance>, DetectError>;
}

/// A detector as the command line names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DetectorSpec {
    /// Ground truth of the dataset (`gt-mask`, `gt-bbox`).
    Oracle(OracleKind),
    /// An ONNX model (`onnx:PATH`).
    Onnx(PathBuf),
}

impl std::str::FromStr for DetectorSpec {
    type Err = DetectError;

    fn from_str(s: &str) -> Result<Self, DetectError> {
        match s {
            "gt-mask" => Ok(Self::Oracle(OracleKind::Mask)),
            "gt-bbox" => Ok(Self::Oracle(OracleKind::Box)),
            _ => match s.strip_prefix("onnx:") {
                Some(path) if !path.is_empty() => Ok(Self::Onnx(PathBuf::from(path))),
                _ => Err(DetectError::UnknownSpec(s.to_owned())),
            },
        }
    }
}

impl DetectorSpec {
    /// Opens the detector. `min_visible_pixels` is the oracle's visibility threshold.
    ///
    /// # Errors
    /// A model that fails to load.
    pub fn open(&self, min_visible_pixels: u64) -> Result<Box<dyn Detector>, DetectError> {
        match self {
            Self::Oracle(kind) => Ok(Box::new(OracleDetector {
                kind: *kind,
                min_visible_pixels,
            })),
            Self::Onnx(path) => Ok(Box::new(onnx::OnnxDetector::load(path)?)),
        }
    }
}

/// The paper's detection protocol: the most likely instance of each object in `known`
/// (those the scene is known to hold), highest score first among equals in `detections`.
pub fn most_likely_per_object(
    detections: &[DetectedInstance],
    known: &[ObjectId],
) -> Vec<DetectedInstance> {
    let mut best: Vec<DetectedInstance> = Vec::new();
    for d in detections.iter().filter(|d| known.contains(&d.object_id)) {
        match best.iter_mut().find(|b| b.object_id == d.object_id) {
            Some(b) if b.score < d.score => *b = d.clone(),
            Some(_) => {}
            None => best.push(d.clone()),
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn instance(id: u32, score: f64) -> DetectedInstance {
        DetectedInstance {
            object_id: ObjectId(id),
            score,
            bbox: [0, 0, 1, 1],
            detection: Detection::Box([0, 0, 1, 1]),
        }
    }

    #[test]
    fn specs_parse_and_unknown_ones_are_named() {
        assert_eq!(
            "gt-mask".parse::<DetectorSpec>().unwrap(),
            DetectorSpec::Oracle(OracleKind::Mask)
        );
        assert_eq!(
            "onnx:m.onnx".parse::<DetectorSpec>().unwrap(),
            DetectorSpec::Onnx("m.onnx".into())
        );
        let err = "yolo".parse::<DetectorSpec>().unwrap_err().to_string();
        assert!(err.contains("\"yolo\""), "{err}");
        assert!("onnx:".parse::<DetectorSpec>().is_err());
    }

    #[test]
    fn most_likely_keeps_the_best_of_each_known_object() {
        let dets = [
            instance(1, 0.4),
            instance(2, 0.9),
            instance(1, 0.7),
            instance(3, 1.0),
        ];
        let best = most_likely_per_object(&dets, &[ObjectId(1), ObjectId(2)]);
        assert_eq!(best.len(), 2);
        assert_eq!(best[0].object_id, ObjectId(1));
        assert_eq!(best[0].score, 0.7);
        assert_eq!(best[1].score, 0.9);
    }
}
