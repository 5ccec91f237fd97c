//! The expansion of a search state (the paper's Alg. 4): the next object's segment loses the
//! points that objects already placed explain, its hypothesis is refined by trimmed ICP
//! against what is left (trimmed to the hypothesis' overlap with it), and it is settled by
//! physics against the fixed earlier objects and the resting surface — unless the settle
//! carries it away, which means it lacked a support the search does not know about (see
//! [`SearchOptions::max_settle_shift`]), or moves it off its points ([`SETTLE_FIT_SLACK`]).
//!
//! Everything an expansion needs lives in a [`Workspace`] (one per thread), so repeated
//! expansions allocate nothing in this crate once the buffers have grown; the settle runs in
//! rapier, which allocates inside its own world.

use nalgebra::{Isometry3, Point3};

use super::problem::{Observation, SearchObject};
use super::{SearchError, SearchOptions};
use crate::physics::{PhysicsBody, PhysicsWorld};
use crate::pose::icp::{IcpOptions, IcpWorkspace, trimmed_icp};
use crate::render::{Instance, Renderer};

/// Fewest points left after removing the explained ones for ICP to run; below it the
/// hypothesis is kept as it is (too little of the object is left unexplained to move it).
pub const MIN_ICP_POINTS: usize = 30;

/// Lowest trim ratio of an expansion's ICP: below it too few points hold the pose.
pub const MIN_TRIM_RATIO: f64 = 0.3;

/// The settled pose is kept only if the fraction of the unexplained points it explains
/// (within the options' `explained_distance`) is at most this much below that of ICP's pose:
/// the settle is there to make the scene physically consistent, not to move an object off
/// its data. A support the search lacks (an undetected slab under a box) or one placed a
/// little wrong tilts or drops the object by millimetres, which this shows and the settle
/// limits (`max_settle_shift`, `max_settle_turn`) do not. Measured on the 84-image Table-4
/// set with ground-truth boxes (EXPERIMENTS.md): MCTS 4.13° → 3.12° mean rotation error;
/// slack 0 and 0.02 gave 3.45° and 3.17°.
pub const SETTLE_FIT_SLACK: f64 = 0.05;

/// An object placed in a state: its index in the search's objects and `T_camera_model`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placed {
    /// Index into the search's objects.
    pub object: usize,
    /// `T_camera_model`.
    pub pose: Isometry3<f64>,
}

/// What the search shares between threads: the observation, the objects and the options.
#[derive(Clone, Copy)]
pub struct SearchContext<'a> {
    /// The observed image and its world.
    pub observation: &'a Observation,
    /// Every detected object of the image.
    pub objects: &'a [SearchObject<'a>],
    /// Search options.
    pub options: &'a SearchOptions,
}

/// One thread's buffers: ICP, physics world, renderer and scratch vectors.
pub struct Workspace<'a> {
    pub(super) icp: IcpWorkspace,
    pub(super) physics: PhysicsWorld,
    pub(super) renderer: Renderer,
    pub(super) points: Vec<Point3<f64>>,
    pub(super) inverse: Vec<(usize, Isometry3<f64>)>,
    pub(super) fixed: Vec<(&'a PhysicsBody, Isometry3<f64>)>,
    pub(super) instances: Vec<Instance<'a>>,
    /// Expansions performed with this workspace.
    pub(super) expansions: usize,
}

impl<'a> Workspace<'a> {
    /// Buffers for searches in `context`.
    pub fn new(context: &SearchContext<'a>) -> Self {
        Workspace {
            icp: IcpWorkspace::new(),
            physics: PhysicsWorld::new(
                &context.observation.supports,
                context.options.physics.clone().unwrap_or_default(),
            ),
            renderer: Renderer::new(),
            points: Vec::new(),
            inverse: Vec::new(),
            fixed: Vec::new(),
            instances: Vec::new(),
            expansions: 0,
        }
    }
}

/// Alg. 4: places object `next` at `hypothesis` after `placed`; returns its refined pose.
///
/// # Errors
/// ICP or physics refusing their input (a non-finite hypothesis).
pub fn expand<'a>(
    context: &SearchContext<'a>,
    workspace: &mut Workspace<'a>,
    placed: &[Placed],
    next: usize,
    hypothesis: &Isometry3<f64>,
) -> Result<Isometry3<f64>, SearchError> {
    workspace.expansions += 1;
    let options = context.options;
    let object = &context.objects[next];
    unexplained_points(context, workspace, placed, &object.segment);
    let mut pose = *hypothesis;
    if workspace.points.len() >= MIN_ICP_POINTS {
        let icp = IcpOptions {
            // Trimmed to the hypothesis' overlap with the points, the fraction Chetverikov's
            // trimmed ICP should keep. A box segment holds other objects' points — half or
            // more around a stacked object — and trimming a fixed 20 % let them pull ICP off
            // the object (measured on 42 generated scenes with ground-truth boxes: trimming to
            // this overlap took the MCTS mean translation error from 1.20 to 0.82 cm, 2.60 to
            // 1.43 cm on three-object stacks).
            trim_ratio: explained_fraction(
                object,
                &workspace.points,
                hypothesis,
                options.icp.max_correspondence_distance,
            )
            .clamp(MIN_TRIM_RATIO, options.icp.trim_ratio),
            ..options.icp.clone()
        };
        let refined = trimmed_icp(
            &object.model.index,
            &workspace.points,
            &pose,
            &icp,
            &mut workspace.icp,
        )?
        .transform;
        // ICP can run off along a direction no point constrains (a shift within one face,
        // which its solve's damping answers): metres away for 3 of 758 estimates of a
        // packed-bin set (2026-12-24). A refinement farther than the object's diameter from
        // its hypothesis is not one.
        let moved = (refined.translation.vector - pose.translation.vector).norm();
        if moved <= object.model.index.diameter() {
            pose = refined;
        }
    }
    if options.physics.is_some() {
        let world_from_camera = context.observation.world_from_camera;
        workspace.fixed.clear();
        workspace.fixed.extend(
            placed
                .iter()
                .map(|p| (context.objects[p.object].body, world_from_camera * p.pose)),
        );
        let settled =
            workspace
                .physics
                .settle(object.body, &(world_from_camera * pose), &workspace.fixed)?;
        let before = world_from_camera * pose;
        let shift = (settled.pose.translation.vector - before.translation.vector).norm();
        let turn = settled.pose.rotation.angle_to(&before.rotation);
        if shift <= options.max_settle_shift && turn <= options.max_settle_turn {
            let settled = world_from_camera.inverse() * settled.pose;
            let radius = options.explained_distance;
            if explained_fraction(object, &workspace.points, &settled, radius)
                >= explained_fraction(object, &workspace.points, &pose, radius) - SETTLE_FIT_SLACK
            {
                pose = settled;
            }
        }
    }
    Ok(pose)
}

/// Fraction of `points` within `radius` of the model's surface at `pose`.
fn explained_fraction(
    object: &SearchObject<'_>,
    points: &[Point3<f64>],
    pose: &Isometry3<f64>,
    radius: f64,
) -> f64 {
    let model_from_camera = pose.inverse();
    let near = points
        .iter()
        .filter(|p| {
            object
                .model
                .index
                .nearest_within(&(model_from_camera * *p), radius)
                .is_some()
        })
        .count();
    near as f64 / points.len().max(1) as f64
}

/// Fills `workspace.points` with the points of `segment` that no placed object explains (no
/// model point within the options' `explained_distance` of it).
fn unexplained_points<'a>(
    context: &SearchContext<'a>,
    workspace: &mut Workspace<'a>,
    placed: &[Placed],
    segment: &[Point3<f64>],
) {
    let radius = context.options.explained_distance;
    workspace.inverse.clear();
    workspace
        .inverse
        .extend(placed.iter().map(|p| (p.object, p.pose.inverse())));
    workspace.points.clear();
    let inverse = &workspace.inverse;
    workspace.points.extend(segment.iter().filter(|point| {
        !inverse.iter().any(|(object, model_from_camera)| {
            context.objects[*object]
                .model
                .index
                .nearest_within(&(model_from_camera * *point), radius)
                .is_some()
        })
    }));
}
