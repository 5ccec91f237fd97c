//! Self-learning sessions in the daemon: `start self-learning` runs a session
//! ([`crate::selflearn::session`]) on a thread of its own, holding the motion lock, with each
//! round recorded to its own MCAP file; `stop self-learning` ends it at the next step and
//! answers with what was done. The status shows the session's progress.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use serde::Deserialize;
use serde_json::{Value, json};

use super::perception::Perception;
use super::{DaemonError, Shared, lock};
use crate::backend::{TrueScene, open_detector};
use crate::camera::Camera;
use crate::cell::Cell;
use crate::detect::Detector;
use crate::geometry::support_meshes;
use crate::objects::ObjectId;
use crate::pick::audit::TruthAudit;
use crate::pick::{AttemptOutcome, Hands, MotionAudit, ObjectGeometry, PickOptions, PlannedOnly};
use crate::pose::hypotheses::PoseModel;
use crate::selflearn::grade::{LabelGrade, grade_round};
use crate::selflearn::labeling::LabelingOptions;
use crate::selflearn::reconfigure::Reconfiguration;
use crate::selflearn::retrain::RetrainSettings;
use crate::selflearn::round::{Round, RoundAssets, labeling_models};
use crate::selflearn::session::{RoundReport, SessionCell, SessionSettings, run_session};
use crate::train::TrainOptions;

/// A placed object that settles farther than this from where it was released did not land
/// as planned, m.
const PLACEMENT_TOLERANCE: f64 = 0.03;

/// What `start self-learning` may say (JSON; every field optional).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionRequest {
    /// Rounds. Default 3.
    #[serde(default = "default_rounds")]
    pub rounds: usize,
    /// The session's folder. Default: `selflearn-<UTC time>` beside the recordings.
    pub out: Option<PathBuf>,
    /// Seed of the pick-and-place choices. Default: the cell's `[daemon] seed`.
    pub seed: Option<u64>,
    /// Retrain after every this many rounds (needs `synthetic` and `heldout`).
    pub retrain_every: Option<usize>,
    /// Synthetic BOP datasets retraining uses with the self-labeled images.
    #[serde(default)]
    pub synthetic: Vec<PathBuf>,
    /// The held-out `real`-domain BOP dataset models are scored on.
    pub heldout: Option<PathBuf>,
    /// Training epochs. Default 5.
    #[serde(default = "default_epochs")]
    pub epochs: usize,
    /// Retrain from the weights of the model in use rather than random ones. Default false.
    #[serde(default)]
    pub fine_tune: bool,
    /// Adam's initial learning rate. Default 2e-3, or 5e-4 with `fine_tune`.
    pub learning_rate: Option<f64>,
    /// Held-out images scored (all by default).
    pub max_eval_images: Option<usize>,
    /// The retrained model is swapped in only when its mAP@0.5 beats the one in use by more
    /// than this, in [-1, 1]. Default 0 (any rise).
    #[serde(default)]
    pub min_map_gain: f64,
    /// Record every round to `OUT/recordings/round-NNN.mcap`. Default true.
    #[serde(default = "default_true")]
    pub record: bool,
}

/// Adam's initial learning rate of a fine-tuning retraining: a quarter of a fresh
/// training's, so that the model in use is adapted rather than overwritten. Measured: it
/// gains no more from self-labels than from more synthetic steps (EXPERIMENTS.md, the
/// session-13 section), so sessions retrain from scratch unless asked.
const FINE_TUNE_LEARNING_RATE: f64 = 5e-4;

fn default_rounds() -> usize {
    3
}
fn default_epochs() -> usize {
    5
}
fn default_true() -> bool {
    true
}

/// A session in progress.
pub struct ActiveSession {
    stop: Arc<AtomicBool>,
    progress: Arc<Mutex<Progress>>,
    thread: std::thread::JoinHandle<()>,
}

/// What the status shows of a session.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Progress {
    /// The session's folder.
    pub out: PathBuf,
    /// Rounds asked for.
    pub rounds: usize,
    /// Rounds finished.
    pub finished: usize,
    /// Labels of the finished rounds (images × objects).
    pub labels: usize,
    /// Pick-and-places attempted (a grasp executed) and placed.
    pub picks_attempted: usize,
    /// See `picks_attempted`.
    pub picks_placed: usize,
    /// Collisions the audit found.
    pub collisions: usize,
    /// The detector in use.
    pub detector: String,
    /// Set when the session has ended: `"finished"`, `"stopped"` or the error.
    pub ended: Option<String>,
}

impl Progress {
    fn add(&mut self, report: &RoundReport) {
        self.finished = report.round + 1;
        self.labels += report.grade.as_ref().map_or(0, |g| g.labels);
        if let Some(r) = &report.reconfiguration {
            for a in &r.attempts {
                let executed = matches!(
                    a.outcome,
                    AttemptOutcome::Placed { .. } | AttemptOutcome::GraspMissed
                );
                self.picks_attempted += usize::from(executed);
                self.picks_placed +=
                    usize::from(matches!(a.outcome, AttemptOutcome::Placed { .. }));
                self.collisions += a.collisions.len();
            }
        }
        if let Some(r) = &report.retrained
            && r.swapped
        {
            self.detector = r.score.model.display().to_string();
        }
    }
}

/// Starts a session; `motion` (the daemon's motion lock, already held) is released when it
/// ends.
///
/// # Errors
/// A session already runs, the request is malformed, or the session cannot be prepared.
pub fn start(
    shared: &Arc<Shared>,
    perception: &Arc<Mutex<Perception>>,
    request: Option<&str>,
    motion: tokio::sync::OwnedMutexGuard<()>,
) -> Result<Value, DaemonError> {
    let mut slot = lock(&shared.selflearning);
    if let Some(s) = slot.as_ref()
        && !s.thread.is_finished()
    {
        return Err(DaemonError::Refused(format!(
            "a self-learning session already runs ({})",
            lock(&s.progress).out.display()
        )));
    }
    let request: SessionRequest = serde_json::from_str(request.unwrap_or("{}"))
        .map_err(|e| DaemonError::Refused(format!("self-learning request: {e}")))?;
    let settings = settings(shared, &request)?;
    let detector_spec = lock(perception).detector_spec().to_owned();
    let mut cell = DaemonSessionCell::new(
        shared.clone(),
        perception.clone(),
        &detector_spec,
        request.record,
        &settings.out,
    )?;
    let progress = Arc::new(Mutex::new(Progress {
        out: settings.out.clone(),
        rounds: settings.rounds,
        detector: detector_spec,
        ..Progress::default()
    }));
    let stop = Arc::new(AtomicBool::new(false));
    let reply = json!({"out": settings.out.display().to_string(), "rounds": settings.rounds});
    let thread = {
        let (stop, progress, shared) = (stop.clone(), progress.clone(), shared.clone());
        std::thread::Builder::new()
            .name("self-learning".into())
            .spawn(move || {
                let _motion = motion;
                shared.scene_changed();
                let mut camera = still_camera(&shared, settings.seed);
                let result = run_session(&mut cell, camera.as_mut(), &settings, &stop, &mut |r| {
                    lock(&progress).add(r);
                });
                let ended = match result {
                    Ok(report) if report.stopped => "stopped".to_owned(),
                    Ok(_) => "finished".to_owned(),
                    Err(e) => {
                        tracing::warn!("self-learning session: {e}");
                        e.to_string()
                    }
                };
                shared.scene_changed();
                tracing::info!("self-learning session {ended}");
                lock(&progress).ended = Some(ended);
            })
            .map_err(|e| DaemonError::Backend(format!("self-learning thread: {e}")))?
    };
    tracing::info!(out = %reply["out"], "self-learning session started");
    *slot = Some(ActiveSession {
        stop,
        progress,
        thread,
    });
    Ok(reply)
}

/// Asks the session to stop at its next step, waits for it and answers with its progress.
///
/// # Errors
/// No session runs.
pub fn stop(shared: &Shared) -> Result<Value, DaemonError> {
    let session = lock(&shared.selflearning)
        .take()
        .ok_or_else(|| DaemonError::Refused("no self-learning session runs".into()))?;
    session.stop.store(true, Ordering::Relaxed);
    session
        .thread
        .join()
        .map_err(|_| DaemonError::Backend("the self-learning session panicked".into()))?;
    let progress = lock(&session.progress).clone();
    serde_json::to_value(progress).map_err(|e| DaemonError::Backend(e.to_string()))
}

/// Asks the session in progress to stop at its next step, without waiting; whether one ran.
pub fn request_stop(shared: &Shared) -> bool {
    match lock(&shared.selflearning).as_ref() {
        Some(s) if !s.thread.is_finished() => {
            s.stop.store(true, Ordering::Relaxed);
            true
        }
        _ => false,
    }
}

/// Refuses a request that would move the arm or the gripper while a session runs (the
/// session holds the motion lock; waiting for it could take hours).
///
/// # Errors
/// A session runs.
pub fn refuse_while_running(shared: &Shared, what: &str) -> Result<(), DaemonError> {
    match lock(&shared.selflearning).as_ref() {
        Some(s) if !s.thread.is_finished() => Err(DaemonError::Refused(format!(
            "{what}: a self-learning session is using the arm (stop self-learning first)"
        ))),
        _ => Ok(()),
    }
}

/// The session's progress for the status (`null` when none ran).
pub fn status(shared: &Shared) -> Value {
    lock(&shared.selflearning)
        .as_ref()
        .map_or(Value::Null, |s| {
            serde_json::to_value(&*lock(&s.progress)).unwrap_or(Value::Null)
        })
}

fn settings(shared: &Shared, request: &SessionRequest) -> Result<SessionSettings, DaemonError> {
    let out = request.out.clone().unwrap_or_else(|| {
        shared.recordings_dir.join(format!(
            "selflearn-{}",
            crate::stamp::utc_stamp(crate::ipc::frames::unix_ns() / 1_000_000_000)
        ))
    });
    let out = std::path::absolute(&out).unwrap_or(out);
    let retrain = match (request.retrain_every, &request.heldout) {
        (None, _) => None,
        (Some(_), None) => {
            return Err(DaemonError::Refused(
                "retrain_every needs heldout (a real-domain BOP dataset to score models on)".into(),
            ));
        }
        (Some(_), Some(_)) if !(-1.0..=1.0).contains(&request.min_map_gain) => {
            return Err(DaemonError::Refused(format!(
                "min_map_gain {} is outside [-1, 1]",
                request.min_map_gain
            )));
        }
        (Some(_), Some(heldout)) => Some(RetrainSettings {
            synthetic: request.synthetic.clone(),
            heldout: heldout.clone(),
            max_eval_images: request.max_eval_images,
            train: TrainOptions {
                epochs: request.epochs,
                seed: request.seed.unwrap_or(shared.cell.config.daemon.seed),
                learning_rate: request.learning_rate.unwrap_or(if request.fine_tune {
                    FINE_TUNE_LEARNING_RATE
                } else {
                    TrainOptions::default().learning_rate
                }),
                ..TrainOptions::default()
            },
            fine_tune: request.fine_tune,
            min_map_gain: request.min_map_gain,
        }),
    };
    let opening = shared.backend.gripper.max_width();
    Ok(SessionSettings {
        rounds: request.rounds,
        out,
        seed: request.seed.unwrap_or(shared.cell.config.daemon.seed),
        labeling: LabelingOptions::default(),
        reconfigure: PickOptions::for_opening(opening),
        retrain_every: request.retrain_every,
        retrain,
    })
}

/// The session's own view of the wrist camera: on a simulated cell, the world seen from the
/// arm's live pose, its noise drawn from the session's seed and its own frame count.
///
/// Not the daemon's stream: which stream frame follows a capture request depends on the
/// wall clock, and with it the frame's noise, so a session reading the stream would label
/// differently on a slower machine. The stream and its recording go on meanwhile.
fn still_camera(shared: &Shared, seed: u64) -> Box<dyn Camera> {
    shared
        .backend
        .cameras
        .open(shared.cell.config.daemon.frame_rate_hz, seed)
}

/// The daemon's cell as a session sees it.
struct DaemonSessionCell {
    shared: Arc<Shared>,
    perception: Arc<Mutex<Perception>>,
    detector: Box<dyn Detector>,
    detector_model: Option<PathBuf>,
    models: BTreeMap<ObjectId, PoseModel>,
    supports: Vec<(Arc<crate::geometry::Mesh>, nalgebra::Isometry3<f64>)>,
    /// The world as the current round started (to grade its labels), on a simulated cell.
    round_world: Option<TrueScene>,
    recordings: Option<PathBuf>,
}

impl DaemonSessionCell {
    fn new(
        shared: Arc<Shared>,
        perception: Arc<Mutex<Perception>>,
        detector_spec: &str,
        record: bool,
        out: &Path,
    ) -> Result<Self, DaemonError> {
        let detector = open_detector(detector_spec, shared.backend.truth.as_deref())
            .map_err(|e| DaemonError::Perception(format!("detector {detector_spec:?}: {e}")))?;
        let models = labeling_models(&shared.library)
            .map_err(|e| DaemonError::Perception(format!("object models: {e}")))?;
        let supports = support_meshes(&shared.cell.supports());
        Ok(DaemonSessionCell {
            detector,
            detector_model: detector_spec.strip_prefix("onnx:").map(PathBuf::from),
            models,
            supports,
            round_world: None,
            recordings: record.then(|| out.join("recordings")),
            perception,
            shared,
        })
    }
}

impl DaemonSessionCell {
    /// Where the objects are now, on a simulated cell.
    fn true_scene(&self) -> Option<TrueScene> {
        self.shared.backend.truth.as_ref().map(|t| t.scene())
    }
}

impl SessionCell for DaemonSessionCell {
    fn cell(&self) -> &Cell {
        &self.shared.cell
    }

    fn hands(&self) -> Hands<'_> {
        Hands {
            arm: self.shared.backend.arm.as_ref(),
            gripper: self.shared.backend.gripper.as_ref(),
        }
    }

    fn detector(&self) -> &dyn Detector {
        self.detector.as_ref()
    }

    fn detector_model(&self) -> Option<PathBuf> {
        self.detector_model.clone()
    }

    fn swap_detector(&mut self, model: &Path) -> Result<(), String> {
        let spec = format!("onnx:{}", model.display());
        let for_session = open_detector(&spec, None).map_err(|e| e.to_string())?;
        let for_estimates = open_detector(&spec, None).map_err(|e| e.to_string())?;
        lock(&self.perception).replace_detector(&spec, for_estimates);
        self.detector = for_session;
        self.detector_model = Some(model.to_path_buf());
        tracing::info!("detector swapped in: {}", model.display());
        Ok(())
    }

    fn assets(&self) -> RoundAssets<'_> {
        RoundAssets {
            meshes: &self.shared.meshes,
            models: &self.models,
            supports: &self.supports,
        }
    }

    fn geometry(&self) -> ObjectGeometry<'_> {
        ObjectGeometry {
            meshes: &self.shared.meshes,
            bodies: &self.shared.bodies,
        }
    }

    fn audit(&self) -> Box<dyn MotionAudit + '_> {
        match &self.shared.backend.truth {
            Some(truth) => Box::new(TruthAudit::new(
                &self.shared.cell,
                truth.as_ref(),
                &self.shared.bodies,
            )),
            None => Box::new(PlannedOnly),
        }
    }

    fn grade(&self, round: &Round, labeling: &LabelingOptions) -> Option<LabelGrade> {
        let world = self.round_world.as_ref()?;
        grade_round(round, world, &self.assets(), labeling.unexplained_margin)
            .map_err(|e| tracing::warn!("grading the round's labels: {e}"))
            .ok()
    }

    fn placed_as_planned(&self, reconfiguration: &Reconfiguration) -> Option<bool> {
        let placed = reconfiguration.placed()?;
        let AttemptOutcome::Placed { release_pose, .. } = &placed.outcome else {
            return None;
        };
        let world = self.true_scene()?;
        // The object of that id nearest to the release point (ids may repeat).
        let offset = world
            .objects
            .iter()
            .filter(|o| o.object_id.0 == placed.object_id)
            .map(|o| {
                (o.pose.translation.vector - release_pose.translation.vector)
                    .xy()
                    .norm()
            })
            .fold(f64::INFINITY, f64::min);
        Some(offset <= PLACEMENT_TOLERANCE)
    }

    fn round_started(&mut self, round: usize) {
        self.round_world = self.true_scene();
        if let Some(dir) = &self.recordings {
            let path = dir.join(format!("round-{round:03}.mcap"));
            if let Err(e) = std::fs::create_dir_all(dir)
                .map_err(|e| DaemonError::Backend(format!("{}: {e}", dir.display())))
                .and_then(|()| {
                    super::recording::start_recording(
                        &self.shared,
                        super::recording::RecordRequest {
                            path: Some(path),
                            ..Default::default()
                        },
                    )
                })
            {
                tracing::warn!("recording round {round}: {e}");
            }
        }
    }

    fn round_finished(&mut self, round: usize) {
        if self.recordings.is_some()
            && let Err(e) = super::recording::stop_recording(&self.shared)
        {
            tracing::warn!("finishing the recording of round {round}: {e}");
        }
    }
}
