//! A detector that runs an ONNX model through `ort` on the process's backend (ONNX Runtime
//! or tract, [`crate::onnx::backend`](mod@crate::onnx::backend)). The model's contract ([`Contract`]) is read from
//! its metadata and checked against its shapes when it is loaded.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::session::Session;
use ort::value::Tensor;

use super::contract::{Confidence, Contract};
use super::segmenter::{SegmenterOptions, input_tensor, instances_from_logits};
use super::yolo::{YoloOptions, decode, letterbox_input};
use super::{DetectError, DetectedInstance, Detector, DetectorInput};
use crate::onnx::model_file::read_model;
use crate::onnx::{BackendKind, backend};

/// Threads ONNX Runtime uses per inference (this machine class has two cores).
const INTRA_THREADS: usize = 2;

/// An ONNX model as a [`Detector`].
pub struct OnnxDetector {
    path: PathBuf,
    contract: Contract,
    confidence: Option<Confidence>,
    backend: &'static BackendKind,
    session: Mutex<Session>,
    input_name: String,
    /// Thresholds for segmenter outputs.
    pub segmenter: SegmenterOptions,
    /// Thresholds for YOLO outputs.
    pub yolo: YoloOptions,
}

impl OnnxDetector {
    /// Loads `path`, checks its contract and opens a session on the process's backend.
    ///
    /// # Errors
    /// [`DetectError::Model`] naming the file: unreadable, not ONNX, a contract that does
    /// not match the graph, or a graph the backend cannot run.
    pub fn load(path: &Path) -> Result<Self, DetectError> {
        let fail = |what: String| DetectError::Model(format!("{}: {what}", path.display()));
        let (bytes, summary) = read_model(path).map_err(|e| DetectError::Model(e.to_string()))?;
        let contract = Contract::from_summary(&summary).map_err(fail)?;
        let confidence = Confidence::from_summary(&summary).map_err(fail)?;
        let backend = backend().map_err(|e| fail(e.to_string()))?;
        let session = Session::builder(&backend.environment)
            .and_then(|b| Ok(b.with_intra_threads(INTRA_THREADS)?))
            .and_then(|mut b| b.commit_from_memory(&bytes))
            .map_err(|e| fail(format!("{} cannot run it: {e}", backend.kind.name())))?;
        Ok(Self {
            path: path.to_owned(),
            input_name: summary.inputs[0].0.clone(),
            contract,
            confidence,
            backend: &backend.kind,
            session: Mutex::new(session),
            segmenter: SegmenterOptions::default(),
            yolo: YoloOptions::default(),
        })
    }

    /// The model's contract.
    pub fn contract(&self) -> &Contract {
        &self.contract
    }

    /// Runs the model on an input tensor of the contract's dims; returns the output.
    ///
    /// # Errors
    /// An input of the wrong size, or a failed inference.
    pub fn run_tensor(&self, input: Vec<f32>) -> Result<Vec<f32>, DetectError> {
        let dims = self.contract.input_dims();
        if input.len() != dims.iter().product::<usize>() {
            return Err(DetectError::Model(format!(
                "{}: input of {} values, the model takes {dims:?}",
                self.path.display(),
                input.len()
            )));
        }
        let fail = |e: ort::Error| DetectError::Model(format!("{}: {e}", self.path.display()));
        let tensor = Tensor::from_array((dims.map(|d| d as i64), input)).map_err(fail)?;
        let mut session = self.session.lock().expect("no inference panicked");
        let outputs = session
            .run(ort::inputs![self.input_name.as_str() => tensor])
            .map_err(fail)?;
        let (_, values) = outputs[0].try_extract_tensor::<f32>().map_err(fail)?;
        Ok(values.to_vec())
    }
}

impl Detector for OnnxDetector {
    fn describe(&self) -> String {
        format!(
            "onnx:{} ({}, {})",
            self.path.display(),
            self.contract.name(),
            self.backend.name()
        )
    }

    fn backend(&self) -> Option<&'static str> {
        Some(self.backend.name())
    }

    fn confidence(&self) -> Option<&Confidence> {
        self.confidence.as_ref()
    }

    fn detect(&self, input: &DetectorInput<'_>) -> Result<Vec<DetectedInstance>, DetectError> {
        let frame = input.frame;
        let (fw, fh) = (
            frame.intrinsics.width as usize,
            frame.intrinsics.height as usize,
        );
        match &self.contract {
            Contract::Segmenter {
                classes,
                width,
                height,
                normalization,
            } => {
                let tensor = input_tensor(
                    &frame.rgb,
                    &frame.depth,
                    frame.intrinsics.depth_scale,
                    (fw, fh),
                    (*width, *height),
                    normalization,
                );
                let logits = self.run_tensor(tensor)?;
                Ok(instances_from_logits(
                    &logits,
                    classes,
                    *width,
                    *height,
                    fw,
                    fh,
                    &self.segmenter,
                ))
            }
            Contract::Yolo {
                classes,
                width,
                height,
                candidates,
            } => {
                let (tensor, letterbox) = letterbox_input(&frame.rgb, fw, fh, *width, *height);
                let output = self.run_tensor(tensor)?;
                Ok(decode(
                    &output,
                    classes,
                    *candidates,
                    letterbox,
                    fw,
                    fh,
                    &self.yolo,
                ))
            }
        }
    }
}
