//! Calibrating the simulated cell: the board laid on the simulated surface (or the surface
//! left empty), the simulated arm and camera driven through the same runs a real cell gets
//! (hand-eye, surface, check: [`crate::calib`]), and the results compared with the
//! simulator's truth — the camera's real mount, the surface's and the board's real poses,
//! which `[sim] calibration_error` moves away from the cell's files.

use std::borrow::Cow;

use nalgebra::Isometry3;

use super::{JobError, at};
use crate::calib::check::{CheckRun, check_calibration};
use crate::calib::procedure::{HandEyeOptions, HandEyeRun, calibrate_hand_eye};
use crate::calib::report::Distance;
use crate::calib::surface::{SurfaceOptions, SurfaceRun, measure_surface};
use crate::calib::target::AprilGrid;
use crate::camera::Camera;
use crate::cell::Cell;
use crate::sim::SimCell;
use crate::sim::backend::SimBackend;

/// A calibration of the simulated cell with its truth.
#[derive(Debug, Clone)]
pub struct SimHandEye {
    /// The run.
    pub run: HandEyeRun,
    /// The simulated camera's real `T_flange_camera`.
    pub true_hand_eye: Isometry3<f64>,
    /// The cell's calibration file against the truth, before.
    pub before: Distance,
    /// The refined result against the truth.
    pub after: Distance,
    /// The board's real `T_world_target`.
    pub true_target: Isometry3<f64>,
    /// The refined board pose against the truth.
    pub target_error: Distance,
}

/// A simulated cell with the board on its surface.
struct WithBoard {
    backend: SimBackend,
    /// Its wrist camera.
    camera: Box<dyn Camera>,
    /// The board's true `T_world_target`.
    board: Isometry3<f64>,
}

/// The simulated cell with nothing on its surface but `grid`'s board lying at its centre
/// turned by `yaw` (in place of any the cell file lays), camera noise from `seed`.
fn start_with_board(
    cell: &Cell,
    grid: &AprilGrid,
    yaw: f64,
    seed: u64,
) -> Result<WithBoard, JobError> {
    let mut cell = Cow::Borrowed(cell);
    if cell.config.sim.calibration_board.is_some() {
        cell.to_mut().config.sim.calibration_board = None;
    }
    let backend = SimBackend::start(&cell, 0, seed).map_err(at("the simulated cell"))?;
    let board = backend.lay_board(grid, yaw);
    let camera = backend.camera(cell.config.daemon.frame_rate_hz, seed);
    Ok(WithBoard {
        backend,
        camera,
        board,
    })
}

/// Measures `cell`'s resting surface from `views` on its simulated hardware, with `grid`'s
/// board still lying at its centre as a hand-eye run leaves it (the run leaves it out of the
/// fit); with the result's error against the simulated surface, before and after.
///
/// # Errors
/// The simulated cell does not start, or the measurement fails.
pub fn sim_surface(
    cell: &Cell,
    grid: &AprilGrid,
    views: &[String],
    options: &SurfaceOptions,
    seed: u64,
) -> Result<SimSurface, JobError> {
    let WithBoard {
        backend,
        mut camera,
        ..
    } = start_with_board(cell, grid, 0.0, seed)?;
    let run = measure_surface(
        cell,
        backend.arm.as_ref(),
        camera.as_mut(),
        grid,
        views,
        options,
    )
    .map_err(at("surface calibration"))?;
    let truth = cell.hardware().config.surface_pose;
    Ok(SimSurface {
        before: Distance::between_surfaces(&cell.config.surface_pose, &truth),
        after: Distance::between_surfaces(&run.surface_pose, &truth),
        truth,
        run,
    })
}

/// A surface measurement of the simulated cell with its truth.
#[derive(Debug, Clone)]
pub struct SimSurface {
    /// The run.
    pub run: SurfaceRun,
    /// The cell's surface file against the simulated surface.
    pub before: Distance,
    /// The result against it.
    pub after: Distance,
    /// The simulated surface's `T_world_surface`.
    pub truth: Isometry3<f64>,
}

/// Checks `cell`'s calibration from `views` with `grid`'s board on its simulated surface.
///
/// # Errors
/// The simulated cell does not start, or the check fails.
pub fn sim_check(
    cell: &Cell,
    grid: &AprilGrid,
    views: &[String],
    seed: u64,
) -> Result<CheckRun, JobError> {
    let WithBoard {
        backend,
        mut camera,
        ..
    } = start_with_board(cell, grid, 0.0, seed)?;
    check_calibration(cell, backend.arm.as_ref(), camera.as_mut(), grid, views)
        .map_err(at("calibration check"))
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
    let WithBoard {
        backend,
        mut camera,
        board: true_target,
    } = start_with_board(cell, printed, yaw, seed)?;
    let hardware = cell.hardware();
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
        before: Distance::between(&cell.config.hand_eye, &true_hand_eye),
        after: Distance::between(&run.refined.flange_camera, &true_hand_eye),
        target_error: Distance::between(&run.refined.base_target, &true_target),
        true_hand_eye,
        true_target,
        run,
    })
}
