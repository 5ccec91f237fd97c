//! A self-learning session (Alg. 6): rounds of labeling through the cell's views, each
//! appended to a BOP dataset as soon as it is labeled, and a pick-and-place between rounds
//! so that the next round sees a new configuration; every `retrain_every` rounds the
//! detector is retrained on synthetic plus self-labeled images and swapped in when it scores
//! higher on the held-out set.
//!
//! The session drives a [`SessionCell`]: the daemon's simulated cell, or a real one. A stop
//! request is honoured between steps (a view, a labeling, a pick-and-place): whatever was
//! labeled before is on disk, and `session.jsonl` holds one line per finished round.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::{Value, json};

use super::grade::LabelGrade;
use super::labeling::LabelingOptions;
use super::reconfigure::{Reconfiguration, reconfigure};
use super::retrain::{ModelScore, RetrainSettings, Retrained, retrain, score};
use super::round::{Round, RoundAssets, RoundError, label_round};
use crate::camera::Camera;
use crate::cell::Cell;
use crate::dataset::scene_folder::{finished_scenes, write_scene};
use crate::detect::Detector;
use crate::perception::multiview::SurfaceBounds;
use crate::pick::occupancy::{Occupancy, OccupancyOptions};
use crate::pick::{Hands, KnownObject, KnownScene, MotionAudit, ObjectGeometry, PickOptions};

/// What a session does.
#[derive(Debug, Clone)]
pub struct SessionSettings {
    /// Rounds to run.
    pub rounds: usize,
    /// The session's folder: the BOP dataset (`train/`, `models/`), `session.jsonl`,
    /// `detectors/`.
    pub out: PathBuf,
    /// Seed of the pick-and-place choices.
    pub seed: u64,
    /// Labeling thresholds.
    pub labeling: LabelingOptions,
    /// Pick-and-place settings.
    pub reconfigure: PickOptions,
    /// Retrain after every this many rounds (and never when `None`).
    pub retrain_every: Option<usize>,
    /// What retraining uses.
    pub retrain: Option<RetrainSettings>,
}

/// What a session drives besides the camera: the cell's arm and gripper, its detector and,
/// on a simulated cell, the simulator's truth.
pub trait SessionCell {
    /// The cell.
    fn cell(&self) -> &Cell;
    /// Arm and gripper.
    fn hands(&self) -> Hands<'_>;
    /// The detector in use.
    fn detector(&self) -> &dyn Detector;
    /// The ONNX model file of the detector in use, when it is one (retraining compares
    /// against it).
    fn detector_model(&self) -> Option<PathBuf>;
    /// Uses the ONNX model at `model` from now on.
    ///
    /// # Errors
    /// The model cannot be opened; the detector in use stays.
    fn swap_detector(&mut self, model: &Path) -> Result<(), String>;
    /// Meshes, matching models and supports for labeling.
    fn assets(&self) -> RoundAssets<'_>;
    /// Object geometry for pick-and-place.
    fn geometry(&self) -> ObjectGeometry<'_>;
    /// Checks motions before they run (against the truth on a simulated cell).
    fn audit(&self) -> Box<dyn MotionAudit + '_>;
    /// Grades a round's labels, where a truth exists.
    fn grade(&self, round: &Round, labeling: &LabelingOptions) -> Option<LabelGrade>;
    /// Whether a pick-and-place really put the object down where it was released (the
    /// simulator's truth), where a truth exists.
    fn placed_as_planned(&self, reconfiguration: &Reconfiguration) -> Option<bool>;
    /// A round starts (the daemon starts its recording).
    fn round_started(&mut self, round: usize);
    /// A round ended (the daemon finishes its recording).
    fn round_finished(&mut self, round: usize);
}

/// One finished round, as `session.jsonl` holds it.
#[derive(Debug, Clone, Serialize)]
pub struct RoundReport {
    /// Round number from 0.
    pub round: usize,
    /// The labeled scene's folder.
    pub scene: PathBuf,
    /// Detections per view.
    pub detections_per_view: Vec<usize>,
    /// Objects fused, registered, labeled.
    pub fused: usize,
    /// See `fused`.
    pub registered: usize,
    /// See `fused`.
    pub labeled_objects: usize,
    /// The labels' grade against the truth (simulated cells).
    pub grade: Option<LabelGrade>,
    /// Time labeling, s.
    pub labeling_seconds: f64,
    /// The pick-and-place after the round (none after the last round, or when stopped).
    pub reconfiguration: Option<Reconfiguration>,
    /// Whether the placed object came to rest where it was released (simulated cells).
    pub placed_as_planned: Option<bool>,
    /// A retraining after the round.
    pub retrained: Option<Retrained>,
    /// The detector that labeled the round.
    pub detector: String,
}

/// Why a session stopped early.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    /// A round failed.
    #[error("round {round}: {source}")]
    Round {
        /// Which.
        round: usize,
        /// Why.
        source: RoundError,
    },
    /// The session's files.
    #[error("{path}: {message}")]
    Files {
        /// The file or folder.
        path: String,
        /// Why.
        message: String,
    },
}

/// A [`SessionError::Files`] for `path`.
fn files(path: &Path, e: &dyn std::fmt::Display) -> SessionError {
    SessionError::Files {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// How a session ended.
#[derive(Debug, Clone, Serialize)]
pub struct SessionReport {
    /// Rounds finished.
    pub rounds: usize,
    /// Whether a stop request ended it early.
    pub stopped: bool,
    /// Wall time, s.
    pub seconds: f64,
}

/// Runs a session on `cell` with `camera`; `stop` ends it at the next step; `progress` hears of every
/// finished round.
///
/// # Errors
/// A round that cannot be labeled (a view out of reach, a failed capture or detection) or
/// the session's files; rounds finished before stay on disk.
pub fn run_session(
    cell: &mut dyn SessionCell,
    camera: &mut dyn Camera,
    settings: &SessionSettings,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&RoundReport),
) -> Result<SessionReport, SessionError> {
    let started = Instant::now();
    std::fs::create_dir_all(&settings.out).map_err(|e| files(&settings.out, &e))?;
    let journal_path = settings.out.join("session.jsonl");
    let mut journal = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&journal_path)
        .map_err(|e| files(&journal_path, &e))?;
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let mut in_use: Option<ModelScore> = None;
    let mut finished = 0;
    for round in 0..settings.rounds {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        cell.round_started(round);
        let result = one_round(cell, camera, settings, round, stop, &mut rng, &mut in_use);
        cell.round_finished(round);
        let Some(report) = result? else {
            break;
        };
        let line = serde_json::to_string(&report).map_err(|e| files(&journal_path, &e))?;
        writeln!(journal, "{line}")
            .and_then(|()| journal.flush())
            .map_err(|e| files(&journal_path, &e))?;
        progress(&report);
        finished += 1;
    }
    Ok(SessionReport {
        rounds: finished,
        stopped: finished < settings.rounds,
        seconds: started.elapsed().as_secs_f64(),
    })
}

fn one_round(
    cell: &mut dyn SessionCell,
    camera: &mut dyn Camera,
    settings: &SessionSettings,
    round: usize,
    stop: &AtomicBool,
    rng: &mut ChaCha8Rng,
    in_use: &mut Option<ModelScore>,
) -> Result<Option<RoundReport>, SessionError> {
    let labeling_started = Instant::now();
    let detector = cell.detector().describe();
    let labeled = match label_round(
        cell.cell(),
        cell.hands().arm,
        camera,
        cell.detector(),
        &cell.assets(),
        &settings.labeling,
        stop,
    ) {
        Ok(labeled) => labeled,
        Err(RoundError::Stopped) => return Ok(None),
        Err(source) => return Err(SessionError::Round { round, source }),
    };
    let grade = cell.grade(&labeled, &settings.labeling);
    let scene = append_round(
        cell.cell(),
        &settings.out,
        &labeled,
        json!({"round": round, "session_seed": settings.seed, "detector": detector}),
    )?;
    let labeling_seconds = labeling_started.elapsed().as_secs_f64();
    let last = round + 1 == settings.rounds;
    let mut reconfiguration = None;
    let mut placed_as_planned = None;
    if !last && !stop.load(Ordering::Relaxed) {
        let known: Vec<KnownObject> = labeled
            .labels
            .iter()
            .map(|l| KnownObject {
                object_id: l.object_id,
                pose: l.pose,
            })
            .collect();
        let frames: Vec<&crate::camera::RgbdFrame> = labeled.views.iter().map(|v| &v.1).collect();
        let surface = SurfaceBounds {
            pose: cell.cell().config.surface_pose,
            extent: cell.cell().config.surface.extent,
        };
        let occupancy = Occupancy::observed(&frames, &surface, &OccupancyOptions::default());
        let scene = KnownScene {
            objects: &known,
            occupancy: Some(&occupancy),
        };
        let result = {
            let mut audit = cell.audit();
            reconfigure(
                cell.cell(),
                &cell.hands(),
                &scene,
                &cell.geometry(),
                &settings.reconfigure,
                rng,
                audit.as_mut(),
            )
        };
        placed_as_planned = cell.placed_as_planned(&result);
        reconfiguration = Some(result);
    }
    let retrained = match (settings.retrain_every, &settings.retrain) {
        (Some(every), Some(retrain_settings))
            if every > 0 && (round + 1).is_multiple_of(every) && !stop.load(Ordering::Relaxed) =>
        {
            retrain_now(cell, settings, retrain_settings, round, stop, in_use)
        }
        _ => None,
    };
    Ok(Some(RoundReport {
        round,
        scene,
        detections_per_view: labeled.views.iter().map(|v| v.2.len()).collect(),
        fused: labeled.fused,
        registered: labeled.registered,
        labeled_objects: labeled.labels.len(),
        grade,
        labeling_seconds,
        reconfiguration,
        placed_as_planned,
        retrained,
        detector,
    }))
}

/// Appends `round`'s labeled images to the BOP dataset at `out` (as the next scene of its
/// `train` split, exporting the library's models on first use), with the round's
/// provenance in `scene_meta.json`: the views, each label's confidence and views fused, and
/// the fields of `provenance` (round, seed, detector…).
///
/// # Errors
/// The folder or the library cannot be read or written.
pub fn append_round(
    cell: &Cell,
    out: &Path,
    round: &Round,
    provenance: Value,
) -> Result<PathBuf, SessionError> {
    let split = out.join("train");
    std::fs::create_dir_all(&split).map_err(|e| files(&split, &e))?;
    if !out.join("models").join("models_info.json").exists() {
        let library = crate::objects::ObjectLibrary::load(&cell.config.objects_dir)
            .map_err(|e| files(&cell.config.objects_dir, &e))?;
        library.export_bop(out).map_err(|e| files(out, &e))?;
    }
    let scene_id = finished_scenes(&split)
        .map_err(|e| files(&split, &e))?
        .last()
        .map_or(0, |s| s + 1);
    let mut meta: Value = json!({
        "self_labeled": true,
        "views": round.views.iter().map(|v| &v.0).collect::<Vec<_>>(),
        "labels": round.labels.iter().map(|l| json!({
            "obj_id": l.object_id.0, "confidence": l.confidence, "views_fused": l.views_fused,
        })).collect::<Vec<_>>(),
    });
    if let (Some(meta), Value::Object(extra)) = (meta.as_object_mut(), provenance) {
        meta.extend(extra);
    }
    write_scene(
        &split,
        scene_id,
        &cell.config.camera,
        &round.images,
        Some(&meta),
    )
    .map_err(|e| files(&split, &e))
}

/// Retrains, scores, and swaps the detector in when it scores higher; `None` (logged) when
/// there is nothing to compare with or retraining fails.
fn retrain_now(
    cell: &mut dyn SessionCell,
    settings: &SessionSettings,
    retrain_settings: &RetrainSettings,
    round: usize,
    stop: &AtomicBool,
    in_use: &mut Option<ModelScore>,
) -> Option<Retrained> {
    let Some(current) = cell.detector_model() else {
        tracing::warn!("retraining skipped: the detector in use is not an ONNX model");
        return None;
    };
    let previous = match in_use.clone() {
        Some(s) if s.model == current => s,
        _ => match score(&current, retrain_settings) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("scoring the detector in use: {e}");
                return None;
            }
        },
    };
    let dir = settings.out.join("detectors");
    if let Err(e) = std::fs::create_dir_all(&dir) {
        tracing::warn!("{}: {e}", dir.display());
        return None;
    }
    let model = dir.join(format!("round-{round:03}.onnx"));
    tracing::info!("retraining after round {round} → {}", model.display());
    let retrained = match retrain(
        retrain_settings,
        &settings.out,
        &model,
        previous.clone(),
        stop,
        &indicatif::ProgressBar::hidden(),
    ) {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!("retraining after round {round}: {e}");
            *in_use = Some(previous);
            return None;
        }
    };
    *in_use = Some(if retrained.swapped {
        match cell.swap_detector(&model) {
            Ok(()) => retrained.score.clone(),
            Err(e) => {
                tracing::warn!("swapping in {}: {e}", model.display());
                previous
            }
        }
    } else {
        previous
    });
    Some(retrained)
}
