//! Calibrating the running cell: a `calib` request runs the hand-eye, surface or drift-check
//! run of [`crate::calib`] on the daemon's own arm and camera, holding the motion lock like
//! every job that moves the arm; `stop` ends it at the motion in progress, with nothing
//! written.
//!
//! A run looks through the cell's calibration files as they are when it starts — so a
//! surface run sees through the hand-eye the previous request wrote — and writes its result
//! only where the request says (`out`). The daemon's estimates and frames keep the
//! calibration it started with: restart it to use a new file (the answer says so).

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::{DaemonError, Shared, lock};
use crate::calib::check::check_calibration;
use crate::calib::procedure::{HandEyeOptions, calibrate_hand_eye};
use crate::calib::report::{
    CheckReport, Distance, HandEyeReport, PoseReport, SurfaceReport, Written, answer,
};
use crate::calib::result_file::check_destination;
use crate::calib::surface::{SurfaceOptions, measure_surface};
use crate::calib::target::AprilGrid;
use crate::cell::Cell;
use crate::robot::{Arm, ArmError, ArmState, JointTrajectory, LoopStats};

/// Which run a request asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CalibrationRun {
    /// The camera on the flange.
    HandEye,
    /// The resting surface.
    Surface,
    /// How far apart the views put the board (drift).
    Check,
}

impl CalibrationRun {
    fn name(self) -> &'static str {
        match self {
            CalibrationRun::HandEye => "hand-eye",
            CalibrationRun::Surface => "surface",
            CalibrationRun::Check => "check",
        }
    }
}

/// What a `calib` request may say (JSON): `run` and, as the run takes them, the rest.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationRequest {
    /// `hand-eye`, `surface` or `check`.
    pub run: CalibrationRun,
    /// Hand-eye: views to capture. Default 15.
    #[serde(default = "default_poses")]
    pub poses: usize,
    /// The target's geometry file (absolute; the daemon may run in another folder): the
    /// board hand-eye and check look at, and surface leaves out of its fit. Default: the
    /// built-in board.
    pub target: Option<PathBuf>,
    /// Surface and check: the cell's views to look from. Default: every view.
    #[serde(default)]
    pub views: Vec<String>,
    /// Seeds the views' directions and the plane search. Default: the cell's `[daemon] seed`.
    pub seed: Option<u64>,
    /// Hand-eye and surface: where the result goes (absolute; an existing file is kept
    /// beside it, time-stamped). Default: nothing is written.
    pub out: Option<PathBuf>,
}

fn default_poses() -> usize {
    HandEyeOptions::default().poses
}

/// A run in progress, for the status.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationProgress {
    /// Which run.
    pub run: CalibrationRun,
    /// Views accepted so far (hand-eye).
    pub views_accepted: usize,
    /// Views wanted (hand-eye).
    pub views_wanted: usize,
}

/// Runs `request` (the text of the control request) on the daemon's cell; the caller holds
/// the motion lock.
///
/// # Errors
/// A malformed request, a calibration file that no longer loads, or the run failing (its
/// reason; a stop request reads `stopped`). Nothing is written then.
pub fn calibrate(shared: &Arc<Shared>, request: &str) -> Result<Value, DaemonError> {
    let request: CalibrationRequest = serde_json::from_str(request)
        .map_err(|e| DaemonError::Refused(format!("calib request: {e}")))?;
    for (what, path) in [("target", &request.target), ("out", &request.out)] {
        if let Some(p) = path
            && !p.is_absolute()
        {
            return Err(DaemonError::Refused(format!(
                "calib request: {what} {} is relative; give an absolute path (the daemon runs in another folder)",
                p.display()
            )));
        }
    }
    if request.run == CalibrationRun::HandEye && request.poses < 3 {
        return Err(DaemonError::Refused(format!(
            "calib request: poses {}: at least 3 views are needed (two motions)",
            request.poses
        )));
    }
    if let Some(out) = &request.out {
        check_destination(out)
            .map_err(|e| DaemonError::Refused(format!("calib request: out {e}")))?;
    }
    let grid = match &request.target {
        Some(path) => AprilGrid::load(path).map_err(|e| DaemonError::Refused(e.to_string()))?,
        None => AprilGrid::default(),
    };
    // The calibration as the files say now, not as the daemon loaded it.
    let cell_path = shared.cell.config.path.clone();
    let cell = Cell::load(&cell_path).map_err(|e| {
        DaemonError::Refused(format!(
            "calib: the cell's calibration does not load now: {e}"
        ))
    })?;
    let seed = request.seed.unwrap_or(shared.cell.config.daemon.seed);
    let arm = UntilStopped::new(shared.backend.arm.as_ref(), &shared.stops);
    let mut camera = shared
        .backend
        .cameras
        .open(shared.cell.config.daemon.frame_rate_hz, seed);
    let progress = Arc::new(Mutex::new(CalibrationProgress {
        run: request.run,
        views_accepted: 0,
        views_wanted: if request.run == CalibrationRun::HandEye {
            request.poses
        } else {
            0
        },
    }));
    *lock(&shared.calibration) = Some(progress.clone());
    // The arm moves: what was estimated before is no longer what the camera sees.
    shared.scene_changed();
    let failed = |e: &dyn std::fmt::Display| {
        let reason = if arm.stopped() { "stopped" } else { "failed" };
        DaemonError::Failed {
            message: format!("calib {}: {e}; nothing written", request.run.name()),
            details: json!({"reason": reason, "run": request.run}),
        }
    };
    let truth = shared
        .backend
        .truth
        .is_some()
        .then_some(shared.cell.config.sim_hardware);
    let command = format!("physcell client calib {}", request.run.name());
    let out = request.out.as_deref();
    let refused = |e: crate::calib::result_file::WriteError| DaemonError::Refused(e.to_string());
    let result = match request.run {
        CalibrationRun::HandEye => {
            let options = HandEyeOptions {
                poses: request.poses,
                seed,
                ..HandEyeOptions::default()
            };
            calibrate_hand_eye(&cell, &arm, camera.as_mut(), &grid, &options, |done, _| {
                lock(&progress).views_accepted = done;
            })
            .map_err(|e| failed(&e))
            .and_then(|run| {
                let report = HandEyeReport::of(&run);
                let pose = run.refined.flange_camera;
                let written = report
                    .write(out, &pose, &command, &cell_path)
                    .map_err(refused)?;
                let truth = truth.map(|t| {
                    json!({
                        "flange_camera": PoseReport::from(&t.hand_eye),
                        "before": Distance::between(&cell.config.hand_eye, &t.hand_eye),
                        "after": Distance::between(&pose, &t.hand_eye),
                    })
                });
                Ok(in_use(answer(&report, truth, &written), &written))
            })
        }
        CalibrationRun::Surface => {
            let mut options = SurfaceOptions::default();
            options.plane.seed = seed;
            measure_surface(
                &cell,
                &arm,
                camera.as_mut(),
                &grid,
                &request.views,
                &options,
            )
            .map_err(|e| failed(&e))
            .and_then(|run| {
                let report = SurfaceReport::of(&run);
                let pose = run.surface_pose;
                let written = report
                    .write(out, &pose, &command, &cell_path)
                    .map_err(refused)?;
                let truth = truth.map(|t| {
                    let was = &cell.config.surface_pose;
                    json!({
                        "surface": PoseReport::from(&t.surface_pose),
                        "before": Distance::between_surfaces(was, &t.surface_pose),
                        "after": Distance::between_surfaces(&pose, &t.surface_pose),
                    })
                });
                Ok(in_use(answer(&report, truth, &written), &written))
            })
        }
        CalibrationRun::Check => {
            check_calibration(&cell, &arm, camera.as_mut(), &grid, &request.views)
                .map_err(|e| failed(&e))
                .map(|run| json!(CheckReport::of(&run)))
        }
    };
    *lock(&shared.calibration) = None;
    result
}

/// The run in progress, for the status (`null` when none runs).
pub fn status(shared: &Shared) -> Value {
    lock(&shared.calibration)
        .as_ref()
        .map_or(Value::Null, |p| json!(&*lock(p)))
}

/// `answer` with, when a file was written, the note that the daemon does not use it yet.
fn in_use(mut answer: Value, written: &Written) -> Value {
    if written.written.is_some() {
        answer["in_use"] = json!(
            "physcelld estimates with the calibration it started with: restart it to use this file"
        );
    }
    answer
}

/// The daemon's arm as a calibration run drives it: once a `stop` request has come (the
/// daemon's stop count moved), no motion starts and the one under way ends in
/// [`ArmError::Interrupted`] — a plain arm that is stopped comes to rest and reports it, and
/// a run would take its next view from wherever it stopped.
struct UntilStopped<'a> {
    arm: &'a dyn Arm,
    stops: &'a AtomicU64,
    at_start: u64,
}

impl<'a> UntilStopped<'a> {
    fn new(arm: &'a dyn Arm, stops: &'a AtomicU64) -> Self {
        UntilStopped {
            arm,
            stops,
            at_start: stops.load(Ordering::Acquire),
        }
    }

    fn stopped(&self) -> bool {
        self.stops.load(Ordering::Acquire) != self.at_start
    }
}

impl Arm for UntilStopped<'_> {
    fn dof(&self) -> usize {
        self.arm.dof()
    }

    fn state(&self) -> ArmState {
        self.arm.state()
    }

    fn execute(&self, trajectory: JointTrajectory) -> Result<(), ArmError> {
        if self.stopped() {
            return Err(ArmError::Interrupted);
        }
        self.arm.execute(trajectory)
    }

    fn servo(&self, target: &[f64]) -> Result<(), ArmError> {
        if self.stopped() {
            return Err(ArmError::Interrupted);
        }
        self.arm.servo(target)
    }

    fn stop(&self) {
        self.arm.stop();
    }

    fn control_loop(&self) -> Option<LoopStats> {
        self.arm.control_loop()
    }

    fn wait_until_at_rest(&self, timeout: std::time::Duration) -> Result<ArmState, ArmError> {
        let state = self.arm.wait_until_at_rest(timeout)?;
        if self.stopped() {
            return Err(ArmError::Interrupted);
        }
        Ok(state)
    }
}
