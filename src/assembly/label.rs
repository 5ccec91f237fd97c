//! One self-labeling round on a simulated cell, graded against the simulator's truth: the
//! arm visits every view, the detections are fused and registered into labels (see
//! [`crate::selflearn::round`]), the labeled images are appended to a BOP dataset, and the
//! labels are scored against the world they were taken in. `physcell selflearn label` prints
//! what this returns.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde_json::{Value, json};

use super::{JobError, at};
use crate::backend::{GroundTruth, open_detector};
use crate::cell::Cell;
use crate::geometry::support_meshes;
use crate::selflearn::grade::{LabelGrade, grade_round};
use crate::selflearn::labeling::LabelingOptions;
use crate::selflearn::round::{RoundAssets, label_round, labeling_models};
use crate::selflearn::session::append_round;
use crate::sim::backend::SimBackend;

/// What to label: the simulated world, the detector and the labeling thresholds.
#[derive(Debug, Clone)]
pub struct LabelRun {
    /// Objects dropped in the world.
    pub objects: usize,
    /// Seed of the drop and the sensor noise.
    pub seed: u64,
    /// Detector spec (`onnx:PATH`, `sim-mask`); `None` for the cell's `[daemon] detector`.
    pub detector: Option<String>,
    /// The labeling thresholds.
    pub options: LabelingOptions,
}

/// What one round labeled and how good the labels are.
#[derive(Debug, Clone)]
pub struct LabelReport {
    /// The scene folder the labeled images were appended as.
    pub scene_dir: PathBuf,
    /// The detector used.
    pub detector: String,
    /// Detections per view, in cell order.
    pub detections_per_view: Vec<usize>,
    /// Objects in the simulated world.
    pub objects_in_world: usize,
    /// Objects whose fused cloud survived cleaning.
    pub fused: usize,
    /// Of those, registered with enough confidence.
    pub registered: usize,
    /// Of those, agreeing with the observed depth.
    pub agreeing: usize,
    /// Objects labeled.
    pub labeled_objects: usize,
    /// The labels against the truth.
    pub grade: LabelGrade,
    /// Wall time of the whole job, s.
    pub seconds: f64,
}

impl LabelReport {
    /// The report as `physcell selflearn label --json` prints it.
    pub fn to_json(&self) -> Value {
        let kept = self.grade.labels;
        json!({
            "scene": self.scene_dir.display().to_string(),
            "detections_per_view": self.detections_per_view,
            "objects_in_world": self.objects_in_world,
            "fused": self.fused, "registered": self.registered, "agreeing": self.agreeing,
            "labeled_objects": self.labeled_objects,
            "labels": kept,
            "box_iou_50_fraction": self.grade.box_iou_50_fraction(),
            "mean_mask_iou": if kept > 0 { json!(self.grade.mean_mask_iou.unwrap_or(0.0)) } else { json!(null) },
            "seconds": self.seconds,
        })
    }
}

/// Starts the simulated `cell` with `run`'s world, labels one round through every view,
/// appends it to the BOP dataset at `out` (created with its `models/` when new) and grades it.
///
/// # Errors
/// The step that failed and why; nothing is appended when labeling fails.
pub fn label_sim_round(cell: &Cell, run: &LabelRun, out: &Path) -> Result<LabelReport, JobError> {
    let started = Instant::now();
    let backend =
        SimBackend::start(cell, run.objects, run.seed).map_err(at("the simulated cell"))?;
    let spec = run
        .detector
        .clone()
        .unwrap_or(cell.config.daemon.detector.clone());
    let truth = backend.truth();
    let detector = open_detector(&spec, Some(&truth)).map_err(at(format!("detector {spec:?}")))?;
    let mut camera = backend.camera(30.0, run.seed);
    let models = labeling_models(&backend.library).map_err(at("the labeling models"))?;
    let scene = truth.scene();
    let supports = support_meshes(&cell.supports());
    let assets = RoundAssets {
        meshes: &backend.meshes,
        models: &models,
        supports: &supports,
    };
    let round = label_round(
        cell,
        backend.arm.as_ref(),
        camera.as_mut(),
        detector.as_ref(),
        &assets,
        &run.options,
        &AtomicBool::new(false),
    )
    .map_err(at("labeling"))?;
    let grade = grade_round(&round, &scene, &assets, run.options.unexplained_margin)
        .map_err(at("grading against the truth"))?;
    let scene_dir = append_round(
        cell,
        out,
        &round,
        json!({"seed": run.seed, "detector": spec}),
    )
    .map_err(at("appending the round"))?;
    Ok(LabelReport {
        scene_dir,
        detector: spec,
        detections_per_view: round.views.iter().map(|v| v.2.len()).collect(),
        objects_in_world: scene.objects.len(),
        fused: round.fused,
        registered: round.registered,
        agreeing: round.agreeing,
        labeled_objects: round.labels.len(),
        grade,
        seconds: started.elapsed().as_secs_f64(),
    })
}
