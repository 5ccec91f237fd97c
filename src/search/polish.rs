//! A local polish of the best scene a tree search found, judged by the same render score.
//!
//! The search chooses among the hypotheses it was given, each refined by ICP; it never makes
//! a pose no hypothesis led to. On the Table-4 set the true scene scored higher than the one
//! found in every large error examined (EXPERIMENTS.md, session 16), and two kinds of pose
//! were missing from the choice:
//!
//! - **a box turned by a quarter or half turn** about one of its axes — near-cubes, and boxes
//!   seen through a gap — whose visible faces fit the points almost as well, so ICP keeps it;
//! - **a flat face that ICP cannot slide**: point-to-plane ICP leaves shifts within a face
//!   unconstrained, and a 16 mm DVD case lying flat (its sides return no depth) stopped
//!   1.8 cm from its outline.
//!
//! So, object by object in placement order, the polish tries (1) each quarter and half turn
//! about the model's box axes through its centre, re-expanded (Alg. 4: ICP and settle on the
//! objects before it), with the objects after it re-expanded on top from their own poses; and
//! (2) a pattern search of shifts along the resting surface and turns about gravity, the step
//! halved when no move gains. A move is kept only when the tree's render score rises, so the
//! polish never lowers the search's reward. It is deterministic.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::time::Instant;

use super::SearchError;
use super::expand::{Placed, SearchContext, Workspace, expand};
use super::score::{TreePixels, render_score};
use crate::geometry::mesh_ops::MeshOps;

/// Steps of the pattern search: shift along the surface (m) and turn about gravity (rad),
/// coarse to fine. The coarsest reaches a 1.8 cm in-plane error in three moves.
const STEPS: [(f64, f64); 4] = [
    (0.008, 0.14), // 8 mm, 8°
    (0.004, 0.07),
    (0.002, 0.035),
    (0.001, 0.017),
];

/// Most moves kept at one step size before going finer (bounds the polish's cost).
const MOVES_PER_STEP: usize = 6;

/// A move must raise the score by more than this (a fraction of the tree's pixels, about one
/// pixel in 10 000) to be kept: ties are not moves.
const MIN_GAIN: f64 = 1e-4;

/// The polished scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Polished {
    /// The scene, in the same placement order.
    pub placed: Vec<Placed>,
    /// Its render score (at least the reward it started from).
    pub reward: f64,
    /// Moves kept.
    pub moves: usize,
    /// The deadline stopped it before it had tried every move.
    pub out_of_time: bool,
}

/// Polishes the complete tree state `placed`, whose render score is `reward` (see the module
/// doc). Expansions are counted in the `workspaces`.
///
/// The trials run on the workspaces in parallel, trial `k` of a round on workspace `k`, and
/// are judged in the order the one-at-a-time polish would judge them: a turn kept ends its
/// round, and the turns after it are tried again from the new pose. So the result is the
/// sequential polish's, whatever the number of workspaces or threads (every expansion starts
/// from a fresh physics world, see [`crate::physics::PhysicsWorld`]); only the expansion count
/// grows by the turns tried after a kept one.
///
/// With a `deadline`, no new round of trials starts after it (the scene so far is returned).
///
/// # Errors
/// Expansion and scoring errors.
pub fn polish_scene<'a>(
    context: &SearchContext<'a>,
    workspaces: &mut [Workspace<'a>],
    pixels: &TreePixels,
    placed: &[Placed],
    reward: f64,
    deadline: Option<Instant>,
) -> Result<Polished, SearchError> {
    let mut best = Polished {
        placed: placed.to_vec(),
        reward,
        moves: 0,
        out_of_time: false,
    };
    let late = || deadline.is_some_and(|d| Instant::now() >= d);
    let width = workspaces.len().max(1);
    let turns: Vec<UnitQuaternion<f64>> = box_turns().collect();
    for n in 0..placed.len() {
        // The mesh's bounds scan every vertex: once per object, not once per move.
        let centre = model_centre(context, placed[n].object);
        let mut next = 0;
        while next < turns.len() {
            if late() {
                best.out_of_time = true;
                return Ok(best);
            }
            let round = &turns[next..(next + width).min(turns.len())];
            let trials = score_trials(workspaces, round, |workspace, turn| {
                let hypothesis = best.placed[n].pose
                    * Translation3::from(centre.coords)
                    * turn
                    * Translation3::from(-centre.coords);
                let mut trial = best.placed[..n].to_vec();
                reexpand(
                    context,
                    workspace,
                    &mut trial,
                    &best.placed[n..],
                    hypothesis,
                )?;
                let score = render_score(context, workspace, pixels, &trial)?;
                Ok((trial, score))
            })?;
            match trials.iter().position(|(_, s)| *s > best.reward + MIN_GAIN) {
                Some(k) => {
                    let (trial, score) = &trials[k];
                    best.keep(trial, *score);
                    next += k + 1;
                }
                None => next += round.len(),
            }
        }
        for &(shift, angle) in &STEPS {
            for _ in 0..MOVES_PER_STEP {
                if late() {
                    best.out_of_time = true;
                    return Ok(best);
                }
                let steps = surface_moves(shift, angle);
                let trials = score_trials(workspaces, &steps, |workspace, step| {
                    let mut trial = best.placed.clone();
                    trial[n].pose = moved(context, &trial[n].pose, &centre, step);
                    let score = render_score(context, workspace, pixels, &trial)?;
                    Ok((trial, score))
                })?;
                // The first of the largest gains, as the one-at-a-time scan kept it.
                let mut gained: Option<&(Vec<Placed>, f64)> = None;
                for t in &trials {
                    if t.1 > gained.map_or(best.reward + MIN_GAIN, |g| g.1) {
                        gained = Some(t);
                    }
                }
                let Some((trial, score)) = gained else { break };
                best.keep(trial, *score);
            }
        }
    }
    Ok(best)
}

/// A trial scene and its render score.
type Trial = (Vec<Placed>, f64);

/// Scores every item on the workspaces in parallel, item `k` on workspace `k % len` (a fixed
/// assignment, so the work does not depend on the thread count); the trials in item order.
fn score_trials<'a, T: Sync>(
    workspaces: &mut [Workspace<'a>],
    items: &[T],
    score: impl Fn(&mut Workspace<'a>, &T) -> Result<Trial, SearchError> + Sync,
) -> Result<Vec<Trial>, SearchError> {
    let width = workspaces.len();
    let per_workspace: Vec<Vec<(usize, Result<Trial, SearchError>)>> = workspaces
        .par_iter_mut()
        .enumerate()
        .map(|(w, workspace)| {
            (w..items.len())
                .step_by(width)
                .map(|k| (k, score(workspace, &items[k])))
                .collect()
        })
        .collect();
    let mut trials: Vec<(usize, Result<Trial, SearchError>)> =
        per_workspace.into_iter().flatten().collect();
    trials.sort_by_key(|(k, _)| *k);
    trials.into_iter().map(|(_, t)| t).collect()
}

impl Polished {
    fn keep(&mut self, trial: &[Placed], score: f64) {
        self.placed.clear();
        self.placed.extend_from_slice(trial);
        self.reward = score;
        self.moves += 1;
    }
}

/// Expands the first of `rest` at `hypothesis` after `placed`, then each following object of
/// `rest` from its own pose, appending all of them to `placed`.
fn reexpand<'a>(
    context: &SearchContext<'a>,
    workspace: &mut Workspace<'a>,
    placed: &mut Vec<Placed>,
    rest: &[Placed],
    hypothesis: Isometry3<f64>,
) -> Result<(), SearchError> {
    for (k, p) in rest.iter().enumerate() {
        let start = if k == 0 { hypothesis } else { p.pose };
        let pose = expand(context, workspace, placed, p.object, &start)?;
        placed.push(Placed {
            object: p.object,
            pose,
        });
    }
    Ok(())
}

/// The nine quarter and half turns about the model's x, y and z axes.
fn box_turns() -> impl Iterator<Item = UnitQuaternion<f64>> {
    [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()]
        .into_iter()
        .flat_map(|axis| {
            (1..4).map(move |q| {
                UnitQuaternion::from_axis_angle(&axis, f64::from(q) * 0.5 * std::f64::consts::PI)
            })
        })
}

/// One pattern-search move in the gravity frame: a shift and a turn about world z.
struct SurfaceMove {
    shift: Vector3<f64>,
    turn: f64,
}

/// The six moves of one step: ± `shift` along world x and y, ± `angle` about world z.
fn surface_moves(shift: f64, angle: f64) -> [SurfaceMove; 6] {
    let along = |x: f64, y: f64| SurfaceMove {
        shift: Vector3::new(x, y, 0.0),
        turn: 0.0,
    };
    let turn = |a: f64| SurfaceMove {
        shift: Vector3::zeros(),
        turn: a,
    };
    [
        along(shift, 0.0),
        along(-shift, 0.0),
        along(0.0, shift),
        along(0.0, -shift),
        turn(angle),
        turn(-angle),
    ]
}

/// `pose` after `step`, the turn about the vertical through `centre` (model frame).
fn moved(
    context: &SearchContext<'_>,
    pose: &Isometry3<f64>,
    centre: &Point3<f64>,
    step: &SurfaceMove,
) -> Isometry3<f64> {
    let world_from_camera = context.observation.world_from_camera;
    let world = world_from_camera * pose;
    let centre = world * centre;
    let turned = Translation3::from(centre.coords + step.shift)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), step.turn)
        * Translation3::from(-centre.coords)
        * world;
    world_from_camera.inverse() * turned
}

/// The centre of the object's mesh bounds, model frame.
fn model_centre(context: &SearchContext<'_>, object: usize) -> Point3<f64> {
    context.objects[object]
        .mesh
        .bounds()
        .map_or(Point3::origin(), |b| b.center())
}
