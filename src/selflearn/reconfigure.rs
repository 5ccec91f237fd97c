//! Reconfiguring the scene between labeling rounds (Alg. 6, step 6): pick one of the objects
//! the round labeled and put it down on a free placement of the cell, so that the next round
//! sees a new configuration.
//!
//! Everything is planned before the arm moves: the grasp (pre-grasp and grasp by IK), the
//! placement (pre-place and place, with the object in the gripper), and every motion between
//! them — collision-checked against the cell and the other labeled objects at their
//! estimated poses, with the held object checked as part of the arm while it is carried.
//! Only a complete plan is executed: approach, grasp, lift, transfer, place, release,
//! retreat, home. A grasp the gripper does not confirm (the fingers closed on nothing) backs
//! off and goes home; the next object is tried. Nothing waits without a timeout.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::grasp::{
    GraspOptions, GraspWorlds, PlannedGrasp, antipodal_grasps, backed_off, plan_grasps,
    reach_in_two,
};
use super::occupancy::Occupancy;
use crate::cell::Cell;
use crate::geometry::Mesh;
use crate::geometry::mesh_ops::MeshOps;
use crate::objects::ObjectId;
use crate::physics::PhysicsBody;
use crate::physics::separation;
use crate::robot::collision::LinkShape;
use crate::robot::{
    Arm, CollisionChecker, CollisionModel, Gripper, IkSolver, JointTrajectory, Obstacle,
};

/// How objects are picked and placed.
#[derive(Debug, Clone, PartialEq)]
pub struct ReconfigureOptions {
    /// Grasp generation.
    pub grasp: GraspOptions,
    /// How far the object is lifted straight up before it is carried, and how far the tool
    /// retreats after the release, m. Default 10 cm.
    pub lift: f64,
    /// Height of the object's lowest point above the surface when it is released, m.
    /// Default 5 mm.
    pub release_height: f64,
    /// Free space the placed object must keep from every other object, m. Default 2 cm.
    pub placement_clearance: f64,
    /// Clearance kept from objects known only by estimate (the labeled objects' poses, the
    /// observed voxels), m. Default 5 mm: pose errors of that size do not touch them.
    pub estimate_margin: f64,
    /// Observed points this close to the picked object's estimated box are its own, m.
    /// Default 8 mm: the estimate's error and the sensor's noise.
    pub target_margin: f64,
    /// Objects tried before the reconfiguration gives up (those without a reachable grasp
    /// and placement count too: a thin book lying flat cannot be grasped). Default 6.
    pub max_attempts: usize,
    /// Longest wait for the gripper to finish, s. Default 3 s.
    pub gripper_timeout: Duration,
}

impl ReconfigureOptions {
    /// Defaults for a gripper opening to `max_opening`.
    pub fn for_opening(max_opening: f64) -> Self {
        ReconfigureOptions {
            grasp: GraspOptions::for_opening(max_opening),
            lift: 0.10,
            release_height: 0.005,
            placement_clearance: 0.02,
            estimate_margin: 0.005,
            target_margin: 0.008,
            max_attempts: 6,
            gripper_timeout: Duration::from_secs(3),
        }
    }
}

/// An object the round labeled: where the cell believes it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownObject {
    /// Which object.
    pub object_id: ObjectId,
    /// Estimated `T_world_object`.
    pub pose: Isometry3<f64>,
}

/// The geometry of the library's objects: render meshes and physical bodies (convex
/// decompositions, used for collision checks).
pub struct ObjectGeometry<'a> {
    /// Meshes by object id.
    pub meshes: &'a BTreeMap<u32, Arc<Mesh>>,
    /// Bodies by object id.
    pub bodies: &'a BTreeMap<ObjectId, PhysicsBody>,
}

/// What the cell knows of the scene: the labeled objects at their estimated poses, and what
/// the camera saw of everything (unlabeled objects included).
pub struct KnownScene<'a> {
    /// The labeled objects.
    pub objects: &'a [KnownObject],
    /// The observed occupancy above the surface.
    pub occupancy: Option<&'a Occupancy>,
}

/// Which part of a pick-and-place a motion is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// From where the arm is to the pre-grasp.
    ToPregrasp,
    /// Straight along the approach to the grasp.
    Approach,
    /// Straight up with the object.
    Lift,
    /// Carrying the object to above the placement.
    Transfer,
    /// Straight down to the release pose.
    Place,
    /// Straight back out after the release (or after a missed grasp).
    Retreat,
    /// Back to home.
    Home,
}

impl Phase {
    /// Whether the fingers are expected to touch the picked object in this motion (its
    /// contacts are not collisions).
    pub fn touches_target(self) -> bool {
        matches!(
            self,
            Phase::Approach | Phase::Lift | Phase::Place | Phase::Retreat
        )
    }
}

/// Checks a motion against what is really there just before it runs (the simulator's truth,
/// on a simulated cell) and says what it would hit.
pub trait MotionAudit {
    /// What `trajectory` collides with in phase `phase` of picking `target`, if anything.
    fn check(
        &mut self,
        phase: Phase,
        target: ObjectId,
        trajectory: &JointTrajectory,
    ) -> Option<String>;
}

/// How one attempt ended.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum AttemptOutcome {
    /// The object was carried and released over `placement`.
    Placed {
        /// The placement's name.
        placement: String,
        /// Where the object was released, `T_world_object` as planned.
        #[serde(skip)]
        release_pose: Isometry3<f64>,
    },
    /// The fingers closed without holding anything.
    GraspMissed,
    /// No grasp of the object is reachable without collision.
    NoGrasp,
    /// No free placement is reachable with the object in the gripper.
    NoPlacement,
    /// Something rests on or over the object (seen above it): lifting it would drag or
    /// topple that too.
    Supporting,
    /// A motion could not be planned or executed.
    MotionFailed {
        /// Why.
        reason: String,
    },
}

/// One object tried.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Attempt {
    /// The object.
    pub object_id: u32,
    /// What happened.
    #[serde(flatten)]
    pub outcome: AttemptOutcome,
    /// Collisions the audit found in the executed motions (phase and what).
    pub collisions: Vec<(Phase, String)>,
    /// Time planning (IK, grasps, placements, every motion), s.
    pub planning_seconds: f64,
    /// Time planning and moving, s.
    pub seconds: f64,
}

/// One reconfiguration: the attempts, in order, the last one placed when any was.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Reconfiguration {
    /// Every object tried.
    pub attempts: Vec<Attempt>,
    /// Wall time, s.
    pub seconds: f64,
}

impl Reconfiguration {
    /// The attempt that placed an object.
    pub fn placed(&self) -> Option<&Attempt> {
        self.attempts
            .iter()
            .find(|a| matches!(a.outcome, AttemptOutcome::Placed { .. }))
    }
}

/// A planned pick-and-place.
struct Plan {
    placement: String,
    release_pose: Isometry3<f64>,
    motions: Motions,
}

/// The motions of a pick-and-place, in the order they run.
struct Motions {
    to_pregrasp: JointTrajectory,
    approach: JointTrajectory,
    lift: JointTrajectory,
    transfer: JointTrajectory,
    place: JointTrajectory,
    retreat: JointTrajectory,
    home: JointTrajectory,
    /// After a missed grasp: back to the pre-grasp, then home.
    abort: (JointTrajectory, JointTrajectory),
}

/// The hardware a pick-and-place drives.
pub struct Hands<'a> {
    /// The arm.
    pub arm: &'a dyn Arm,
    /// The gripper.
    pub gripper: &'a dyn Gripper,
}

/// Picks one of the scene's labeled objects (in an order drawn from `rng`) and places it on
/// a free placement of the cell; tries up to `options.max_attempts` objects.
pub fn reconfigure(
    cell: &Cell,
    hands: &Hands<'_>,
    scene: &KnownScene<'_>,
    geometry: &ObjectGeometry<'_>,
    options: &ReconfigureOptions,
    rng: &mut ChaCha8Rng,
    audit: &mut dyn MotionAudit,
) -> Reconfiguration {
    let started = Instant::now();
    let objects = scene.objects;
    let mut order: Vec<usize> = (0..objects.len()).collect();
    order.shuffle(rng);
    let mut attempts = Vec::new();
    for &i in order.iter().take(options.max_attempts) {
        let attempt_started = Instant::now();
        let target = objects[i];
        let others: Vec<KnownObject> = objects
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != i)
            .map(|(_, o)| *o)
            .collect();
        let mut collisions = Vec::new();
        let start = hands.arm.state().positions().to_vec();
        let planned = plan(
            cell,
            &start,
            &target,
            &others,
            scene.occupancy,
            geometry,
            options,
            rng,
        );
        let planning_seconds = attempt_started.elapsed().as_secs_f64();
        let outcome = match planned {
            Err(outcome) => outcome,
            Ok(plan) => execute(hands, &target, &plan, options, audit, &mut collisions),
        };
        let placed = matches!(outcome, AttemptOutcome::Placed { .. });
        tracing::info!(
            "pick-and-place of object {}: {outcome:?} in {:.1} s",
            target.object_id.0,
            attempt_started.elapsed().as_secs_f64()
        );
        attempts.push(Attempt {
            object_id: target.object_id.0,
            outcome,
            collisions,
            planning_seconds,
            seconds: attempt_started.elapsed().as_secs_f64(),
        });
        if placed {
            break;
        }
    }
    Reconfiguration {
        attempts,
        seconds: started.elapsed().as_secs_f64(),
    }
}

/// An obstacle for `object` at its estimated pose, kept `estimate_margin` clear of.
fn obstacle(
    object: &KnownObject,
    geometry: &ObjectGeometry<'_>,
    options: &ReconfigureOptions,
) -> Option<Obstacle> {
    let body = geometry.bodies.get(&object.object_id)?;
    let mesh = geometry.meshes.get(&object.object_id.0)?;
    Some(
        Obstacle::new(
            format!("object {}", object.object_id.0),
            object.pose,
            body.shape.clone(),
            bounding_radius(mesh),
        )
        .with_margin(options.estimate_margin),
    )
}

fn vertex(p: &[f32; 3]) -> Point3<f64> {
    Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// The radius of the sphere about the model origin that holds `mesh`, m.
pub fn bounding_radius(mesh: &Mesh) -> f64 {
    mesh.positions
        .iter()
        .map(|p| vertex(p).coords.norm())
        .fold(0.0, f64::max)
}

/// Plans the whole pick-and-place of `target`, or says why there is none.
#[allow(clippy::too_many_arguments)]
fn plan(
    cell: &Cell,
    start: &[f64],
    target: &KnownObject,
    others: &[KnownObject],
    occupancy: Option<&Occupancy>,
    geometry: &ObjectGeometry<'_>,
    options: &ReconfigureOptions,
    rng: &mut ChaCha8Rng,
) -> Result<Plan, AttemptOutcome> {
    let (Some(mesh), Some(body)) = (
        geometry.meshes.get(&target.object_id.0),
        geometry.bodies.get(&target.object_id),
    ) else {
        return Err(AttemptOutcome::NoGrasp);
    };
    // Everything seen but the target itself (the points within `target_margin` of its
    // estimated box): the others at their poses, and the clutter nobody labeled.
    let to_target = target.pose.inverse();
    let target_box = mesh.bounds();
    let m = options.target_margin;
    let clutter = occupancy
        .and_then(|o| {
            o.obstacle(|c| {
                let p = to_target * c;
                target_box
                    .as_ref()
                    .is_some_and(|b| (0..3).all(|k| p[k] >= b.min[k] - m && p[k] <= b.max[k] + m))
            })
        })
        .map(|o| o.with_margin(options.estimate_margin));
    let around: Vec<Obstacle> = others
        .iter()
        .filter_map(|o| obstacle(o, geometry, options))
        .chain(clutter)
        .collect();
    let with_target = obstacle(target, geometry, options).into_iter();
    let worlds = GraspWorlds {
        clear: Arc::new(cell.collision.with(
            &cell.robot,
            around.iter().cloned().chain(with_target),
            [],
        )),
        touching: Arc::new(cell.collision.with(&cell.robot, around.iter().cloned(), [])),
    };
    if let Some(o) = occupancy
        && supports_something(o, mesh, &target.pose, options)
    {
        return Err(AttemptOutcome::Supporting);
    }
    let grasps = antipodal_grasps(mesh, &options.grasp);
    let mut placements: Vec<&crate::config::PlacementConfig> =
        cell.config.placements.iter().collect();
    placements.shuffle(rng);
    let mut any_grasp = false;
    let mut failure = None;
    for grasp in plan_grasps(cell, &worlds, &target.pose, &grasps, &options.grasp).take(4) {
        any_grasp = true;
        // Carrying: the object moves with the tool, checked against the cell and the others.
        let attached = LinkShape {
            link: cell.tool,
            origin: grasp.grasp.tool_in_object.inverse(),
            shape: body.shape.clone(),
            radius: bounding_radius(mesh),
        };
        let carrying = Arc::new(cell.collision.with(
            &cell.robot,
            around.iter().cloned(),
            [attached],
        ));
        for placement in &placements {
            let Some((release_pose, preplace, place)) = placement_joints(
                cell, &carrying, target, &grasp, placement, mesh, body, others, geometry, options,
            ) else {
                continue;
            };
            let poses = (&grasp, preplace.as_slice(), place.as_slice());
            match motions(cell, start, &worlds, &carrying, poses, options) {
                Ok(motions) => {
                    return Ok(Plan {
                        placement: placement.name.clone(),
                        release_pose,
                        motions,
                    });
                }
                Err(reason) => failure = Some(reason),
            }
        }
    }
    Err(match (any_grasp, failure) {
        (false, _) => AttemptOutcome::NoGrasp,
        (true, Some(reason)) => AttemptOutcome::MotionFailed { reason },
        (true, None) => AttemptOutcome::NoPlacement,
    })
}

/// Whether the camera saw something above the object at `pose` (over its footprint, from
/// `target_margin` above its top to 30 cm): at least a voxel's worth of points.
fn supports_something(
    occupancy: &Occupancy,
    mesh: &Mesh,
    pose: &Isometry3<f64>,
    options: &ReconfigureOptions,
) -> bool {
    let world: Vec<Point3<f64>> = mesh.positions.iter().map(|p| pose * vertex(p)).collect();
    let (mut lo, mut hi) = (
        Point3::from(Vector3::repeat(f64::INFINITY)),
        Point3::from(Vector3::repeat(f64::NEG_INFINITY)),
    );
    for p in &world {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let above = occupancy
        .points
        .iter()
        .filter(|p| {
            p.x >= lo.x
                && p.x <= hi.x
                && p.y >= lo.y
                && p.y <= hi.y
                && p.z > hi.z + options.target_margin
                && p.z < hi.z + 0.3
        })
        .count();
    above >= occupancy.min_points
}

/// The release pose of `target` over `placement` and the arm joints at the pre-place and
/// place poses, trying four turns about the vertical; `None` when the placement is taken or
/// out of reach.
#[allow(clippy::too_many_arguments)]
fn placement_joints(
    cell: &Cell,
    carrying: &Arc<CollisionModel>,
    target: &KnownObject,
    grasp: &PlannedGrasp,
    placement: &crate::config::PlacementConfig,
    mesh: &Mesh,
    body: &PhysicsBody,
    others: &[KnownObject],
    geometry: &ObjectGeometry<'_>,
    options: &ReconfigureOptions,
) -> Option<(Isometry3<f64>, Vec<f64>, Vec<f64>)> {
    let surface = cell.config.surface_pose;
    let spot = surface * Point3::new(placement.position[0], placement.position[1], 0.0);
    let bounds = mesh.bounds()?;
    let centre = Point3::from((bounds.min.coords + bounds.max.coords) / 2.0);
    let ik = IkSolver::new(&cell.robot, cell.tool);
    let mut checker = CollisionChecker::new(cell.robot.clone(), carrying.clone());
    for (k, turn) in [0.0, 0.5, -0.5, 1.0].iter().enumerate() {
        let rotation =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn * std::f64::consts::PI)
                * target.pose.rotation;
        // The object's lowest point `release_height` above the surface, its bounding-box
        // centre over the spot.
        let lowest = mesh
            .positions
            .iter()
            .map(|p| (rotation * vertex(p)).z)
            .fold(f64::INFINITY, f64::min);
        let offset = rotation * centre;
        let translation = Vector3::new(
            spot.x - offset.x,
            spot.y - offset.y,
            spot.z + options.release_height - lowest,
        );
        let release = Isometry3::from_parts(Translation3::from(translation), rotation);
        if (release.translation.vector.xy() - target.pose.translation.vector.xy()).norm() < 0.05 {
            return None; // already there
        }
        let free = others.iter().all(|o| {
            let Some(other) = geometry.bodies.get(&o.object_id) else {
                return true;
            };
            separation(body, &release, other, &o.pose)
                .is_some_and(|d| d >= options.placement_clearance)
        });
        if !free {
            return None;
        }
        let tool = release * grasp.grasp.tool_in_object;
        let above = Isometry3::from_parts(
            Translation3::from(tool.translation.vector + Vector3::z() * options.lift),
            tool.rotation,
        );
        // The same checker for both: the object is in the gripper all the way down.
        let mut second = checker.clone();
        if let Some((pre, at)) = reach_in_two(
            cell,
            &ik,
            (&above, &mut checker),
            (&tool, &mut second),
            100 + k as u64,
        ) {
            return Some((release, pre, at));
        }
    }
    None
}

/// Every motion of the pick-and-place, planned from arm joints `start`, collision-checked.
fn motions(
    cell: &Cell,
    start: &[f64],
    worlds: &GraspWorlds,
    carrying: &Arc<CollisionModel>,
    (grasp, preplace, place): (&PlannedGrasp, &[f64], &[f64]),
    options: &ReconfigureOptions,
) -> Result<Motions, String> {
    let ik = IkSolver::new(&cell.robot, cell.tool);
    let mut clear = cell.planner_in(worlds.clear.clone());
    let mut touching = cell.planner_in(worlds.touching.clone());
    let mut carry = cell.planner_in(carrying.clone());
    let step = |what: &str, r: Result<JointTrajectory, crate::robot::PlanError>| {
        r.map_err(|e| format!("{what}: {e}"))
    };
    let to_pregrasp = step(
        "to the pre-grasp",
        cell.plan_move(&mut clear, start, &grasp.pregrasp_joints),
    )?;
    let approach = step(
        "approach",
        touching.plan_cartesian(&ik, &grasp.pregrasp_joints, &grasp.tool_pose),
    )?;
    let lifted = Isometry3::from_parts(
        Translation3::from(grasp.tool_pose.translation.vector + Vector3::z() * options.lift),
        grasp.tool_pose.rotation,
    );
    // Straight up: the object leaves its contacts, so the lift is checked without it.
    let lift = step(
        "lift",
        touching.plan_cartesian(&ik, &grasp.grasp_joints, &lifted),
    )?;
    let transfer = step(
        "transfer",
        cell.plan_move(&mut carry, lift.last_position(), preplace),
    )?;
    let place_pose = cell.tool_pose(place);
    let placing = step("place", carry.plan_cartesian(&ik, preplace, &place_pose))?;
    let retreat = step(
        "retreat",
        touching.plan_cartesian(
            &ik,
            placing.last_position(),
            &backed_off(&place_pose, options.lift),
        ),
    )?;
    let home = step(
        "home",
        cell.plan_move(&mut touching, retreat.last_position(), &cell.home),
    )?;
    let abort_back = step(
        "back off a missed grasp",
        touching.plan_cartesian(
            &ik,
            &grasp.grasp_joints,
            &backed_off(&grasp.tool_pose, options.grasp.pregrasp_distance),
        ),
    )?;
    let abort_home = step(
        "home after a missed grasp",
        cell.plan_move(&mut clear, abort_back.last_position(), &cell.home),
    )?;
    Ok(Motions {
        to_pregrasp,
        approach,
        lift,
        transfer,
        place: placing,
        retreat,
        home,
        abort: (abort_back, abort_home),
    })
}

/// Runs a planned pick-and-place.
fn execute(
    hands: &Hands<'_>,
    target: &KnownObject,
    plan: &Plan,
    options: &ReconfigureOptions,
    audit: &mut dyn MotionAudit,
    collisions: &mut Vec<(Phase, String)>,
) -> AttemptOutcome {
    let mut run = |phase: Phase, t: &JointTrajectory| -> Result<(), AttemptOutcome> {
        if let Some(hit) = audit.check(phase, target.object_id, t) {
            collisions.push((phase, hit));
        }
        move_along(hands.arm, t).map_err(|reason| AttemptOutcome::MotionFailed {
            reason: format!("{phase:?}: {reason}"),
        })
    };
    let gripper = |width: f64| -> Result<bool, AttemptOutcome> {
        hands
            .gripper
            .move_to(width)
            .map_err(|e| AttemptOutcome::MotionFailed {
                reason: format!("gripper: {e}"),
            })?;
        let deadline = Instant::now() + options.gripper_timeout;
        loop {
            let status = hands.gripper.status();
            if !status.moving {
                return Ok(status.holding);
            }
            if Instant::now() > deadline {
                return Err(AttemptOutcome::MotionFailed {
                    reason: "gripper did not finish in time".into(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    let m = &plan.motions;
    let result = (|| {
        gripper(hands.gripper.max_width())?;
        run(Phase::ToPregrasp, &m.to_pregrasp)?;
        run(Phase::Approach, &m.approach)?;
        if !gripper(0.0)? {
            gripper(hands.gripper.max_width())?;
            run(Phase::Retreat, &m.abort.0)?;
            run(Phase::Home, &m.abort.1)?;
            return Err(AttemptOutcome::GraspMissed);
        }
        run(Phase::Lift, &m.lift)?;
        run(Phase::Transfer, &m.transfer)?;
        run(Phase::Place, &m.place)?;
        gripper(hands.gripper.max_width())?;
        run(Phase::Retreat, &m.retreat)?;
        run(Phase::Home, &m.home)?;
        Ok(())
    })();
    match result {
        Ok(()) => AttemptOutcome::Placed {
            placement: plan.placement.clone(),
            release_pose: plan.release_pose,
        },
        Err(outcome) => outcome,
    }
}

/// Executes `trajectory` and waits until the arm is at rest (twice its duration at most).
fn move_along(arm: &dyn Arm, trajectory: &JointTrajectory) -> Result<(), String> {
    let duration = trajectory.duration();
    arm.execute(trajectory.clone()).map_err(|e| e.to_string())?;
    arm.wait_until_at_rest(Duration::from_secs_f64(duration * 2.0 + 2.0))
        .map_err(|e| e.to_string())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::box_mesh;

    fn occupancy(points: Vec<Point3<f64>>) -> Occupancy {
        Occupancy {
            voxel: 0.02,
            min_points: 3,
            points,
        }
    }

    #[test]
    fn an_object_with_something_seen_above_it_supports_it() {
        // A 10 × 6 × 4 cm box resting on the table at (0.5, 0, 0.02).
        let mesh = box_mesh([0.10, 0.06, 0.04], [0, 0, 0]);
        let pose = Isometry3::translation(0.5, 0.0, 0.02);
        let options = ReconfigureOptions::for_opening(0.14);
        let grid = |x: f64, y: f64, z: f64| -> Vec<Point3<f64>> {
            (0..4)
                .map(|i| Point3::new(x + 0.005 * f64::from(i), y, z))
                .collect()
        };
        // Its own top face does not count, nor what lies beside it.
        let own = grid(0.49, 0.0, 0.04);
        let beside = grid(0.60, 0.0, 0.08);
        assert!(!supports_something(
            &occupancy([own.clone(), beside.clone()].concat()),
            &mesh,
            &pose,
            &options
        ));
        // Something resting on it does.
        let on_top = grid(0.49, 0.01, 0.07);
        assert!(supports_something(
            &occupancy([own, beside, on_top].concat()),
            &mesh,
            &pose,
            &options
        ));
    }
}
