//! One scene estimate of a frame: detector → segments and hypotheses → scene search, the
//! poses in the world frame, and what gets published, recorded and answered. Replay runs
//! the same [`Perceiver`] on recorded frames.

use std::collections::BTreeMap;

use serde_json::{Value, json};

use super::DaemonError;
use crate::camera::RgbdFrame;
use crate::config::CellConfig;
use crate::detect::{DetectedInstance, Detector, DetectorInput};
use crate::ipc::frames::unix_ns;
use crate::ipc::layout::{MAX_POSES, PoseArrayV1, PoseEstimateV1, TransformV1, pose_status};
use crate::ipc::services::SamplePublisher;
use crate::objects::{ObjectId, ObjectLibrary};
use crate::perception::pipeline::{Assets, EstimateOptions, Method, estimate_image};
use crate::physics::ConvexCache;
use crate::physics::Support;
use crate::pose::shape_symmetry::{ShapeSymmetries, error_up_to, shape_symmetries};
use crate::pose::super4pcs::Super4pcsOptions;
use crate::pose::surface::{CalibratedSurface, SurfaceMode};
use crate::record::{DetectionRecord, DroppedRecord, EstimateRecord, ObjectPoseRecord, PoseRecord};
use crate::sim::backend::SimBackend;
use crate::sim::mask_detector::open_live_detector;
use crate::sim::scene::SimScene;

/// Render agreement below which an estimate is published as low confidence.
pub const CONFIDENT_SCORE: f64 = 0.5;

/// The pipeline settings of the daemon's estimates: a fixed amount of matching work (no
/// wall-clock budgets), so that the same frame and seed give the same poses on replay; the
/// resting surface and its colliders from the cell's calibration (`config`).
pub fn settings(
    config: &CellConfig,
    method: Method,
    budget_expansions: usize,
    seed: u64,
) -> EstimateOptions {
    let colliders = config.supports().iter().flat_map(Support::boxes).collect();
    let mut options = EstimateOptions {
        method,
        surface: SurfaceMode::Calibrated(CalibratedSurface {
            surface_pose: config.surface_pose,
            colliders,
        }),
        ..EstimateOptions::default()
    };
    options.search.max_expansions = Some(budget_expansions);
    options.search.seed = seed;
    options
}

/// The matcher of the daemon's estimates (as `physcell estimate`'s defaults).
fn matcher() -> Super4pcsOptions {
    Super4pcsOptions {
        time_budget: None,
        max_bases: Some(200),
        min_lcp: 0.25,
        ..Super4pcsOptions::default()
    }
}

/// Detector and pose pipeline of a library.
pub struct Perceiver {
    detector: Box<dyn Detector>,
    detector_spec: String,
    assets: Assets,
    options: EstimateOptions,
    names: BTreeMap<u32, String>,
}

/// A frame's estimate before it is published.
pub struct Perceived {
    /// What the detector found.
    pub detections: Vec<DetectedInstance>,
    /// Estimated objects, in the record's form (world and camera poses).
    pub record: EstimateRecord,
}

impl Perceiver {
    /// Opens `detector` (`onnx:PATH`; `sim-mask` needs `scene`) and builds the matching
    /// models and physical bodies of `library`.
    ///
    /// # Errors
    /// An unknown or unloadable detector, or objects that cannot be prepared.
    pub fn new(
        detector: &str,
        library: &ObjectLibrary,
        scene: Option<std::sync::Arc<std::sync::RwLock<SimScene>>>,
        options: EstimateOptions,
    ) -> Result<Self, DaemonError> {
        let detector_spec = detector.to_owned();
        let detector = open_live_detector(detector, scene)
            .map_err(|e| DaemonError::Perception(format!("detector {detector:?}: {e}")))?;
        let assets = Assets::new(library, &ConvexCache::default_location(), &matcher())
            .map_err(|e| DaemonError::Perception(format!("object models: {e}")))?;
        let names = library
            .objects()
            .iter()
            .map(|o| (o.id.0, o.name.clone()))
            .collect();
        Ok(Perceiver {
            detector,
            detector_spec,
            assets,
            options,
            names,
        })
    }

    /// What runs, for logs.
    pub fn describe(&self) -> String {
        self.detector.describe()
    }

    /// The detector as the cell file or the command line names it (`onnx:PATH`, `sim-mask`).
    pub fn detector_spec(&self) -> &str {
        &self.detector_spec
    }

    /// Uses `detector`, named `spec`, from the next estimate on (a hot swap).
    pub fn replace_detector(&mut self, spec: &str, detector: Box<dyn Detector>) {
        self.detector = detector;
        self.detector_spec = spec.to_owned();
    }

    /// Detects and estimates the objects of `frame` of camera `camera`.
    ///
    /// # Errors
    /// The detector or a pipeline stage fails.
    pub fn perceive(
        &self,
        camera: &str,
        estimate_id: u64,
        frame: &RgbdFrame,
    ) -> Result<Perceived, DaemonError> {
        let started = std::time::Instant::now();
        let detections = self
            .detector
            .detect(&DetectorInput {
                frame,
                ground_truth: None,
            })
            .map_err(|e| DaemonError::Perception(format!("detector: {e}")))?;
        let detect_seconds = started.elapsed().as_secs_f64();
        // The anytime budget runs from the frame's arrival: the detector's time counts.
        let options = EstimateOptions {
            budget: self
                .options
                .budget
                .map(|b| b.saturating_sub(started.elapsed())),
            ..self.options.clone()
        };
        let mut estimate = estimate_image(frame, &detections, &self.assets, &options)
            .map_err(|e| DaemonError::Perception(e.to_string()))?;
        estimate.times.detect = detect_seconds;
        let mut instances: BTreeMap<u32, u32> = BTreeMap::new();
        let objects = estimate
            .estimates
            .iter()
            .map(|e| {
                let id = e.object_id.0;
                let instance = instances.entry(id).or_insert(0);
                let record = ObjectPoseRecord {
                    object_id: id,
                    name: self.names.get(&id).cloned().unwrap_or_default(),
                    instance: *instance,
                    score: e.score,
                    world: PoseRecord::from(&(frame.camera_pose * e.pose)),
                    camera: PoseRecord::from(&e.pose),
                };
                *instance += 1;
                record
            })
            .collect();
        let record = EstimateRecord {
            estimate_id,
            camera: camera.to_string(),
            frame_id: frame.frame_id,
            seconds: started.elapsed().as_secs_f64(),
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
            stages: estimate.times,
            budget_cuts: estimate.budget_cuts,
        };
        Ok(Perceived { detections, record })
    }
}

/// The daemon's perception: the perceiver and the estimate counter.
pub struct Perception {
    perceiver: Perceiver,
    symmetries: BTreeMap<u32, ShapeSymmetries>,
    next_id: u64,
}

impl Perception {
    /// The detector in use, as named (`onnx:PATH`, `sim-mask`).
    pub fn detector_spec(&self) -> &str {
        self.perceiver.detector_spec()
    }

    /// Swaps the detector in (see [`Perceiver::replace_detector`]).
    pub fn replace_detector(&mut self, spec: &str, detector: Box<dyn Detector>) {
        tracing::info!("perception: detector {spec}");
        self.perceiver.replace_detector(spec, detector);
    }

    /// Perception of the simulated cell with `detector`.
    ///
    /// # Errors
    /// See [`Perceiver::new`].
    pub fn new(
        detector: &str,
        backend: &SimBackend,
        options: EstimateOptions,
    ) -> Result<Self, DaemonError> {
        let perceiver = Perceiver::new(
            detector,
            &backend.library,
            Some(backend.scene.clone()),
            options,
        )?;
        tracing::info!("perception: {}", perceiver.describe());
        Ok(Perception {
            perceiver,
            symmetries: BTreeMap::new(),
            next_id: 1,
        })
    }

    /// Estimates `frame`, publishes the poses with `publisher`, and returns the record and
    /// the reply; with
    /// the simulated world's truth, the reply also says how far each estimate is from it.
    ///
    /// # Errors
    /// Perception fails, or the publisher refuses.
    pub fn estimate(
        &mut self,
        camera: &str,
        frame: &RgbdFrame,
        backend: &SimBackend,
        publisher: &SamplePublisher<PoseArrayV1>,
    ) -> Result<(EstimateRecord, Value), DaemonError> {
        let id = self.next_id;
        self.next_id += 1;
        let perceived = self.perceiver.perceive(camera, id, frame)?;
        let record = perceived.record;
        publish(publisher, &record)?;
        let truth = self.truth_errors(&record, backend);
        let reply = json!({
            "estimate_id": record.estimate_id,
            "frame_id": record.frame_id,
            "seconds": record.seconds,
            "detections": record.detections.len(),
            "objects": record.objects.iter().zip(&truth).map(|(o, err)| json!({
                "name": o.name,
                "object_id": o.object_id,
                "instance": o.instance,
                "score": o.score,
                "translation": o.world.translation,
                "rotation_xyzw": o.world.rotation_xyzw,
                "sim_truth_error": err,
            })).collect::<Vec<_>>(),
            "dropped": record.dropped,
            "stages": record.stages.to_json(),
            "budget_s": self.perceiver.options.budget.map(|b| b.as_secs_f64()),
            "budget_cuts": record.budget_cuts,
        });
        Ok((record, reply))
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
                status: if o.score >= CONFIDENT_SCORE {
                    pose_status::OK
                } else {
                    pose_status::LOW_CONFIDENCE
                },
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

impl Perception {
    /// Per estimate, the rotation (°, up to the shape's symmetries) and translation (mm)
    /// error to the nearest true instance of the same object; `null` when none is in the
    /// world.
    fn truth_errors(&mut self, record: &EstimateRecord, backend: &SimBackend) -> Vec<Value> {
        let Ok(scene) = backend.scene.read() else {
            return vec![Value::Null; record.objects.len()];
        };
        record
            .objects
            .iter()
            .map(|o| {
                let Some(object) = backend.library.get(ObjectId(o.object_id)) else {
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
                    .filter(|t| t.object_id == o.object_id)
                    .map(|t| error_up_to(&estimate, &t.pose, symmetries))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map_or(Value::Null, |(rot, trans)| {
                        json!({"rotation_deg": rot.to_degrees(), "translation_mm": trans * 1000.0})
                    })
            })
            .collect()
    }
}
