//! The daemon's estimates: a frame through the [`Perceiver`], its poses in the world frame,
//! and what gets published, recorded and answered (with the ground truth, on a simulated
//! cell, how far each estimate is from it).

use std::collections::BTreeMap;

use serde_json::{Value, json};

use super::DaemonError;
use crate::backend::{GroundTruth, open_detector};
use crate::camera::RgbdFrame;
use crate::detect::Detector;
use crate::ipc::frames::unix_ns;
use crate::ipc::layout::{MAX_POSES, PoseArrayV1, PoseEstimateV1, TransformV1, pose_status};
use crate::ipc::services::SamplePublisher;
use crate::objects::{ObjectId, ObjectLibrary};
use crate::perception::pipeline::instance_numbers;
use crate::perception::{Perceived, Perceiver, Settings};
use crate::pose::shape_symmetry::{ShapeSymmetries, error_up_to, shape_symmetries};
use crate::record::{
    BudgetCutsRecord, DetectionRecord, DroppedRecord, EstimateRecord, ObjectPoseRecord, PoseRecord,
};

/// Render agreement below which an estimate is published as low confidence.
///
/// Chosen on the daemon's validation seeds (`bench cell-estimates --worlds 4 --seed 300`,
/// EXPERIMENTS.md "Detector: fewer missed and false objects"): the false objects agreed
/// 0.57–0.69 with their frames while all but one found object agreed ≥ 0.87; 0.7 is the
/// lowest threshold that published none of them (0.5 published 3 per 20 estimates).
pub const CONFIDENT_SCORE: f64 = 0.7;

/// The daemon's perception: the perceiver, the object names and the estimate counter.
pub struct Perception {
    perceiver: Perceiver,
    names: BTreeMap<u32, String>,
    symmetries: BTreeMap<u32, ShapeSymmetries>,
    next_id: u64,
}

impl Perception {
    /// Perception of `library` with `detector` (`onnx:PATH`, or one `truth` offers) and
    /// `settings`.
    ///
    /// # Errors
    /// An unknown or unloadable detector, or objects that cannot be prepared.
    pub fn new(
        detector: &str,
        library: &ObjectLibrary,
        truth: Option<&dyn GroundTruth>,
        settings: Settings,
    ) -> Result<Self, DaemonError> {
        let opened = open_detector(detector, truth)
            .map_err(|e| DaemonError::Perception(format!("detector {detector:?}: {e}")))?;
        let perceiver = Perceiver::new(opened, detector, library, settings)
            .map_err(|e| DaemonError::Perception(e.to_string()))?;
        tracing::info!("perception: {}", perceiver.describe());
        Ok(Perception {
            perceiver,
            names: library
                .objects()
                .iter()
                .map(|o| (o.id.0, o.name.clone()))
                .collect(),
            symmetries: BTreeMap::new(),
            next_id: 1,
        })
    }

    /// The detector in use, as named (`onnx:PATH`, `sim-mask`).
    pub fn detector_spec(&self) -> &str {
        self.perceiver.detector_spec()
    }

    /// Swaps the detector in (see [`Perceiver::replace_detector`]).
    pub fn replace_detector(&mut self, spec: &str, detector: Box<dyn Detector>) {
        tracing::info!("perception: detector {spec}");
        self.perceiver.replace_detector(spec, detector);
    }

    /// Estimates `frame`, publishes the poses with `publisher`, and returns the record and
    /// the reply; with the ground truth (`truth`, a simulated cell), the reply also says how
    /// far each estimate is from it.
    ///
    /// # Errors
    /// Perception fails, or the publisher refuses.
    pub fn estimate(
        &mut self,
        camera: &str,
        frame: &RgbdFrame,
        truth: Option<&dyn GroundTruth>,
        library: &ObjectLibrary,
        publisher: &SamplePublisher<PoseArrayV1>,
    ) -> Result<(EstimateRecord, Value), DaemonError> {
        let id = self.next_id;
        self.next_id += 1;
        let perceived = self
            .perceiver
            .perceive(frame, None)
            .map_err(|e| DaemonError::Perception(e.to_string()))?;
        let trusted = self.perceiver.confident_detection_score();
        let record = estimate_record(&perceived, camera, id, frame, &self.names, trusted);
        publish(publisher, &record)?;
        let errors = match truth {
            Some(truth) => self.truth_errors(&record, truth, library),
            None => vec![Value::Null; record.objects.len()],
        };
        let reply = json!({
            "estimate_id": record.estimate_id,
            "frame_id": record.frame_id,
            "seconds": record.seconds,
            "detections": record.detections.len(),
            "objects": record.objects.iter().zip(&errors).map(|(o, err)| json!({
                "name": o.name,
                "object_id": o.object_id,
                "instance": o.instance,
                "score": o.score,
                "detection_score": o.detection_score,
                "confident": o.confident,
                "translation": o.world.translation,
                "rotation_xyzw": o.world.rotation_xyzw,
                "sim_truth_error": err,
            })).collect::<Vec<_>>(),
            "dropped": record.dropped,
            "stages": record.stages,
            "budget_s": self.perceiver.options().budget.map(|b| b.as_secs_f64()),
            "budget_cuts": record.budget_cuts,
        });
        Ok((record, reply))
    }

    /// Per estimate, the rotation (°, up to the shape's symmetries) and translation (mm)
    /// error to the nearest true instance of the same object; `null` when none is in the
    /// world.
    fn truth_errors(
        &mut self,
        record: &EstimateRecord,
        truth: &dyn GroundTruth,
        library: &ObjectLibrary,
    ) -> Vec<Value> {
        let scene = truth.scene();
        record
            .objects
            .iter()
            .map(|o| {
                let Some(object) = library.get(ObjectId(o.object_id)) else {
                    return Value::Null;
                };
                let symmetries = self
                    .symmetries
                    .entry(o.object_id)
                    .or_insert_with(|| shape_symmetries(&object.mesh, 0.002));
                let estimate = o.world.to_isometry();
                scene
                    .objects
                    .iter()
                    .filter(|t| t.object_id.0 == o.object_id)
                    .map(|t| error_up_to(&estimate, &t.pose, symmetries))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map_or(Value::Null, |(rot, trans)| {
                        json!({"rotation_deg": rot.to_degrees(), "translation_mm": trans * 1000.0})
                    })
            })
            .collect()
    }
}

/// `perceived` in the record's form: world and camera poses, instance numbers per object,
/// whether each is confident (render agreement ≥ [`CONFIDENT_SCORE`] and, with a calibrated
/// detector, its detection scored at least `trusted_detection`), the detections and what was
/// dropped.
pub fn estimate_record(
    perceived: &Perceived,
    camera: &str,
    estimate_id: u64,
    frame: &RgbdFrame,
    names: &BTreeMap<u32, String>,
    trusted_detection: Option<f64>,
) -> EstimateRecord {
    let (detections, estimate) = (&perceived.detections, &perceived.estimate);
    let objects = estimate
        .estimates
        .iter()
        .zip(instance_numbers(&estimate.estimates))
        .map(|(e, instance)| {
            let detection_score = detections[e.detection].score;
            ObjectPoseRecord {
                object_id: e.object_id.0,
                name: names.get(&e.object_id.0).cloned().unwrap_or_default(),
                instance,
                score: e.score,
                detection_score,
                confident: is_confident(e.score, detection_score, trusted_detection),
                world: PoseRecord::from(&(frame.camera_pose * e.pose)),
                camera: PoseRecord::from(&e.pose),
            }
        })
        .collect();
    EstimateRecord {
        estimate_id,
        camera: camera.to_string(),
        frame_id: frame.frame_id,
        seconds: perceived.seconds,
        detections: detections
            .iter()
            .map(|d| DetectionRecord {
                object_id: d.object_id.0,
                score: d.score,
                bbox: d.bbox,
            })
            .collect(),
        objects,
        dropped: estimate
            .dropped
            .iter()
            .map(|d| DroppedRecord {
                detection: d.detection,
                object_id: detections[d.detection].object_id.0,
                reason: d.reason.as_str().into(),
                detail: d.detail.clone(),
            })
            .collect(),
        stages: estimate
            .times
            .named()
            .map(|(name, s)| (name.to_owned(), s))
            .collect(),
        budget_cuts: BudgetCutsRecord {
            matching: estimate.budget_cuts.matching,
            search: estimate.budget_cuts.search,
        },
    }
}

/// Whether an estimate of render agreement `score` from a detection scored `detection_score`
/// is published as confident: the agreement reaches [`CONFIDENT_SCORE`] and, when the detector
/// is calibrated, the detection reaches its threshold `trusted_detection`.
pub fn is_confident(score: f64, detection_score: f64, trusted_detection: Option<f64>) -> bool {
    score >= CONFIDENT_SCORE && trusted_detection.is_none_or(|t| detection_score >= t)
}

/// The [`pose_status`] an object is published with.
fn status_of(o: &ObjectPoseRecord) -> u32 {
    if o.confident {
        pose_status::OK
    } else if o.score < CONFIDENT_SCORE {
        pose_status::LOW_CONFIDENCE
    } else {
        pose_status::UNCERTAIN_DETECTION
    }
}

/// The same numbers as shared-memory layout (not renormalised: clients read exactly what
/// replies and recordings hold).
fn transform(p: &PoseRecord) -> TransformV1 {
    TransformV1 {
        translation: p.translation,
        rotation_xyzw: p.rotation_xyzw,
    }
}

/// Publishes `record` as a pose sample.
fn publish(
    publisher: &SamplePublisher<PoseArrayV1>,
    record: &EstimateRecord,
) -> Result<(), DaemonError> {
    {
        let mut sample = PoseArrayV1 {
            estimate_id: record.estimate_id,
            frame_id: record.frame_id,
            unix_ns: unix_ns(),
            seconds: record.seconds,
            count: record.objects.len().min(MAX_POSES) as u32,
            ..PoseArrayV1::default()
        };
        for (slot, o) in sample.poses.iter_mut().zip(&record.objects) {
            *slot = PoseEstimateV1 {
                object_id: o.object_id,
                instance: o.instance,
                status: status_of(o),
                reserved: 0,
                score: o.score,
                frame_id: record.frame_id,
                world: transform(&o.world),
                camera: transform(&o.camera),
            };
        }
        publisher
            .send_copy(sample)
            .map_err(|e| DaemonError::Perception(format!("publishing poses: {e:?}")))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Isometry3;

    use super::*;

    fn object(score: f64, detection_score: f64, trusted: Option<f64>) -> ObjectPoseRecord {
        let pose = PoseRecord::from(&Isometry3::identity());
        ObjectPoseRecord {
            object_id: 1,
            name: "box".into(),
            instance: 0,
            score,
            detection_score,
            confident: is_confident(score, detection_score, trusted),
            world: pose,
            camera: pose,
        }
    }

    #[test]
    fn an_uncalibrated_detector_is_trusted_and_a_calibrated_one_only_above_its_threshold() {
        assert_eq!(status_of(&object(0.8, 0.3, None)), pose_status::OK);
        assert_eq!(status_of(&object(0.8, 0.7, Some(0.6))), pose_status::OK);
        assert_eq!(
            status_of(&object(0.8, 0.5, Some(0.6))),
            pose_status::UNCERTAIN_DETECTION
        );
        // A poor render agreement says so first, whatever the detection.
        assert_eq!(
            status_of(&object(0.4, 0.9, Some(0.6))),
            pose_status::LOW_CONFIDENCE
        );
        assert_eq!(
            status_of(&object(0.4, 0.3, None)),
            pose_status::LOW_CONFIDENCE
        );
        assert!(is_confident(CONFIDENT_SCORE, 0.6, Some(0.6)));
    }
}
