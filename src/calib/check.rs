//! Has the cell drifted? The target seen from a few views, each view's corners put in the
//! world frame through the arm's FK, the current hand-eye and the board's pose in that view:
//! with a right calibration every view puts each corner in the same place, so how far a
//! view's corners land from their mean over all views (mm) is how wrong the calibration is
//! where it matters — at the objects.

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};

use super::board::ViewRejected;
use super::procedure::{HandEyeOptions, RunError, move_and_capture, move_to, named_views};
use super::target::AprilGrid;
use crate::camera::Camera;
use crate::cell::Cell;
use crate::robot::Arm;

/// One view of the check.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckView {
    /// The cell's view.
    pub name: String,
    /// Tags seen, or why the view was refused.
    pub seen: Result<usize, ViewRejected>,
    /// RMS distance of its corners from their mean over the views, m.
    pub rms: f64,
    /// The largest, m.
    pub max: f64,
}

/// The check's result.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckRun {
    /// Per view.
    pub views: Vec<CheckView>,
    /// RMS over every corner of every accepted view, m.
    pub rms: f64,
    /// The largest, m.
    pub max: f64,
}

/// Sees the board from `views` (the cell's views by name; all of them when empty) and
/// reports how far apart the views put its corners.
///
/// # Errors
/// Moving or capturing fails, or fewer than two views see the board.
pub fn check_calibration(
    cell: &Cell,
    arm: &dyn Arm,
    camera: &mut dyn Camera,
    grid: &AprilGrid,
    views: &[String],
) -> Result<CheckRun, RunError> {
    let options = HandEyeOptions::default();
    let chosen = named_views(cell, views)?;
    // Each view's corners in the world frame, keyed by (tag, corner).
    let mut seen = Vec::new();
    for view in &chosen {
        let capture = move_and_capture(cell, arm, camera, grid, &view.joints, &options)?;
        let world_corners: BTreeMap<(usize, usize), Point3<f64>> = match &capture.view {
            Ok(board) => {
                let to_world = capture.base_flange * cell.config.hand_eye * board.camera_target;
                board
                    .tags
                    .iter()
                    .flat_map(|t| {
                        let corners = grid.corners(t.id).expect("the board's own id");
                        (0..4).map(move |c| ((t.id, c), to_world * corners[c]))
                    })
                    .collect()
            }
            Err(_) => BTreeMap::new(),
        };
        seen.push((
            view.name.clone(),
            capture.view.map(|b| b.tags.len()),
            world_corners,
        ));
    }
    move_to(cell, arm, &cell.home)?;
    let accepted = seen.iter().filter(|(_, s, _)| s.is_ok()).count();
    if accepted < 2 {
        let why: Vec<String> = seen
            .iter()
            .map(|(n, s, _)| match s {
                Ok(_) => format!("{n}: seen"),
                Err(e) => format!("{n}: {e}"),
            })
            .collect();
        return Err(RunError::BoardNotFound(why.join("; ")));
    }
    let mut sums: BTreeMap<(usize, usize), (Vector3<f64>, usize)> = BTreeMap::new();
    for (_, _, corners) in &seen {
        for (key, p) in corners {
            let e = sums.entry(*key).or_insert((Vector3::zeros(), 0));
            e.0 += p.coords;
            e.1 += 1;
        }
    }
    let (mut total2, mut count, mut worst) = (0.0, 0usize, 0.0f64);
    let views = seen
        .into_iter()
        .map(|(name, seen, corners)| {
            let distances: Vec<f64> = corners
                .iter()
                .filter_map(|(key, p)| {
                    let (sum, n) = sums[key];
                    // A corner only one view saw says nothing about agreement.
                    (n >= 2).then(|| (p.coords - sum / n as f64).norm())
                })
                .collect();
            let sum2: f64 = distances.iter().map(|d| d * d).sum();
            total2 += sum2;
            count += distances.len();
            let max = distances.iter().copied().fold(0.0, f64::max);
            worst = worst.max(max);
            CheckView {
                name,
                seen,
                rms: if distances.is_empty() {
                    0.0
                } else {
                    (sum2 / distances.len() as f64).sqrt()
                },
                max,
            }
        })
        .collect();
    Ok(CheckRun {
        views,
        rms: (total2 / count.max(1) as f64).sqrt(),
        max: worst,
    })
}
