//! The hardware seam: a cell's devices as the daemon and self-learning drive them — an arm, a
//! gripper, a source of wrist-camera streams, and, only where the cell is simulated, the
//! ground truth (where the objects really are) for audits, label grading and the truth
//! errors of estimates.
//!
//! Everything above this seam holds trait objects; which implementations fill a [`Backend`]
//! is decided where a binary is assembled, from the cell file's `[daemon] backend`
//! ([`crate::assembly`]). The simulated cell is one backend among those that may exist
//! ([`crate::sim::backend`]); a real arm or camera implements the same traits.

use std::sync::Arc;

use nalgebra::Isometry3;

use crate::camera::Camera;
use crate::detect::{DetectError, Detector, DetectorSpec};
use crate::geometry::Mesh;
use crate::objects::ObjectId;
use crate::robot::{Arm, Gripper};

/// A cell's devices.
pub struct Backend {
    /// What the status calls it (`sim`).
    pub kind: String,
    /// The arm, at home with its control loop running.
    pub arm: Arc<dyn Arm>,
    /// The gripper.
    pub gripper: Arc<dyn Gripper>,
    /// The wrist camera's streams.
    pub cameras: Arc<dyn CameraSource>,
    /// Where the objects really are; `None` on a real cell.
    pub truth: Option<Arc<dyn GroundTruth>>,
}

/// Opens the wrist camera's streams: the daemon's own, and the stills a self-learning
/// session takes.
pub trait CameraSource: Send + Sync {
    /// A stream of frames at `fps` from the camera on the arm. A simulated camera draws its
    /// noise from `seed` (so that a session's stills do not depend on the wall clock); a real
    /// one ignores it.
    fn open(&self, fps: f64, seed: u64) -> Box<dyn Camera>;
}

/// The truth a simulated cell knows and a real one does not.
pub trait GroundTruth: Send + Sync {
    /// The objects where they are now.
    fn scene(&self) -> TrueScene;

    /// A detector that reads the truth, by the name a cell file or a request gives it
    /// (`sim-mask`); `None` for a name it does not offer.
    fn detector(&self, spec: &str) -> Option<Box<dyn Detector>>;

    /// Makes the gripper lose its grip, to test how a cell copes with a failed grasp.
    ///
    /// # Errors
    /// [`Slip::Now`] while the gripper holds nothing.
    fn slip(&self, when: Slip) -> Result<(), String>;
}

/// When the simulated gripper slips ([`GroundTruth::slip`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slip {
    /// The next grasp closes on nothing (the fingers close fully).
    NextGrasp,
    /// The object held now falls out (the fingers close on).
    Now,
}

impl Slip {
    /// The name in requests: `next-grasp` or `now`.
    pub fn name(self) -> &'static str {
        match self {
            Slip::NextGrasp => "next-grasp",
            Slip::Now => "now",
        }
    }

    /// Parses [`Slip::name`]'s names.
    pub fn parse(name: &str) -> Option<Slip> {
        [Slip::NextGrasp, Slip::Now]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

/// Where every object is.
#[derive(Debug, Clone, Default)]
pub struct TrueScene {
    /// The objects, in their scene order.
    pub objects: Vec<TrueObject>,
    /// The index in `objects` of the one the gripper holds.
    pub held: Option<usize>,
}

/// One object as it really is.
#[derive(Debug, Clone)]
pub struct TrueObject {
    /// Which object.
    pub object_id: ObjectId,
    /// Its instance number (unique in the scene, from 1).
    pub instance: u16,
    /// `T_world_object`.
    pub pose: Isometry3<f64>,
    /// Its mesh (model frame).
    pub mesh: Arc<Mesh>,
}

/// Why a backend did not start.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {reason}")]
pub struct BackendError {
    /// The part that failed (`simulated arm`, `object library`, …).
    pub what: String,
    /// Why.
    pub reason: String,
}

impl BackendError {
    /// `what` failed because of `reason`.
    pub fn new(what: &str, reason: impl std::fmt::Display) -> Self {
        BackendError {
            what: what.to_owned(),
            reason: reason.to_string(),
        }
    }
}

/// Opens the detector of a live cell from its spec: `onnx:PATH`, or one the cell's ground
/// truth offers (`sim-mask` on a simulated cell).
///
/// # Errors
/// An unknown spec, a truth detector where there is no truth, or a model that does not load.
pub fn open_detector(
    spec: &str,
    truth: Option<&dyn GroundTruth>,
) -> Result<Box<dyn Detector>, DetectError> {
    if let Some(detector) = truth.and_then(|t| t.detector(spec)) {
        return Ok(detector);
    }
    match spec.parse::<DetectorSpec>() {
        Ok(spec @ DetectorSpec::Onnx(_)) => spec.open(0),
        _ if truth.is_none() => Err(DetectError::Model(format!(
            "detector {spec:?} needs the simulated world; a recording or a real cell does not \
             have it (use --detector onnx:PATH)"
        ))),
        _ => Err(DetectError::UnknownSpec(format!(
            "{spec} (a live cell needs onnx:PATH or sim-mask)"
        ))),
    }
}
