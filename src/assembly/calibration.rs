//! Calibrating the simulated cell: the board laid on the simulated surface, the simulated arm
//! and camera driven through the same run a real cell gets ([`crate::calib::procedure`]),
//! and the result compared with the simulator's truth — the camera's real mount and the
//! board's real pose, which `[sim] calibration_error` moves away from the cell's files.

use std::sync::Arc;

use nalgebra::Isometry3;

use super::{JobError, at};
use crate::calib::procedure::{HandEyeOptions, HandEyeRun, calibrate_hand_eye};
use crate::calib::target::AprilGrid;
use crate::cell::Cell;
use crate::sim::SimCell;
use crate::sim::backend::SimBackend;
use crate::sim::calibration_target::{board_mesh, board_on_surface};

/// How far a calibration is from the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// Translation, m.
    pub translation: f64,
    /// Rotation, rad.
    pub rotation: f64,
}

impl PoseError {
    /// The error of `estimate` against `truth`.
    pub fn between(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> Self {
        let d = truth.inverse() * estimate;
        PoseError {
            translation: d.translation.vector.norm(),
            rotation: d.rotation.angle(),
        }
    }
}

/// A calibration of the simulated cell with its truth.
#[derive(Debug, Clone)]
pub struct SimHandEye {
    /// The run.
    pub run: HandEyeRun,
    /// The simulated camera's real `T_flange_camera`.
    pub true_hand_eye: Isometry3<f64>,
    /// The cell's calibration file against the truth, before.
    pub before: PoseError,
    /// The refined result against the truth.
    pub after: PoseError,
    /// The board's real `T_world_target`.
    pub true_target: Isometry3<f64>,
    /// The refined board pose against the truth.
    pub target_error: PoseError,
}

/// Calibrates `cell`'s hand-eye on its simulated hardware: an empty surface with the board
/// `printed` lying at its centre turned by `yaw` (rad), described to the calibration by
/// `grid` (the target file: the same board, unless a test hands it a wrong one); camera noise
/// from `seed`.
///
/// # Errors
/// The simulated cell does not start, or the run fails ([`crate::calib::procedure::RunError`]).
pub fn sim_hand_eye(
    cell: &Cell,
    grid: &AprilGrid,
    printed: &AprilGrid,
    yaw: f64,
    options: &HandEyeOptions,
    seed: u64,
    progress: impl FnMut(usize, usize),
) -> Result<SimHandEye, JobError> {
    let backend = SimBackend::start(cell, 0, seed).map_err(at("the simulated cell"))?;
    let hardware = cell.hardware();
    let true_target = board_on_surface(printed, &hardware.config.surface_pose, yaw);
    backend
        .scene
        .write()
        .unwrap_or_else(|e| e.into_inner())
        .supports
        .push((Arc::new(board_mesh(printed)), true_target));
    let mut camera = backend.camera(cell.config.daemon.frame_rate_hz, seed);
    let run = calibrate_hand_eye(
        cell,
        backend.arm.as_ref(),
        camera.as_mut(),
        grid,
        options,
        progress,
    )
    .map_err(at("hand-eye calibration"))?;
    let true_hand_eye = hardware.config.hand_eye;
    Ok(SimHandEye {
        before: PoseError::between(&cell.config.hand_eye, &true_hand_eye),
        after: PoseError::between(&run.refined.flange_camera, &true_hand_eye),
        target_error: PoseError::between(&run.refined.base_target, &true_target),
        true_hand_eye,
        true_target,
        run,
    })
}
