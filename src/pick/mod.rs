//! Pick-and-place of one estimated object, the cell's own job: everything is planned before
//! the arm moves ([`plan`]) — the grasp, a free placement, every motion collision-checked
//! against the cell and the other estimated objects — and then run with the checks a cell
//! needs ([`execute`]): the gripper's measured opening confirms the grasp and that the object
//! is still held, and a stop request ends it after the motion in progress.
//!
//! Self-learning's reconfiguration ([`crate::selflearn::reconfigure`]) and the daemon's
//! `pick` request ([`crate::daemon`]) both drive it.

pub mod audit;
pub mod execute;
pub mod grasp;
pub mod occupancy;
pub mod plan;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use nalgebra::{Isometry3, Point3};

use crate::geometry::Mesh;
use crate::objects::ObjectId;
use crate::physics::PhysicsBody;
use crate::robot::{Arm, Gripper, JointTrajectory};
use grasp::GraspOptions;
use occupancy::Occupancy;

pub use execute::{Executed, Execution, Step, execute};
pub use plan::{PickPlan, PlanInput, Spot, plan};

/// How objects are picked and placed.
#[derive(Debug, Clone, PartialEq)]
pub struct PickOptions {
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

impl PickOptions {
    /// Defaults for a gripper opening to `max_opening`.
    pub fn for_opening(max_opening: f64) -> Self {
        PickOptions {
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

/// An object the cell has estimated: where it believes it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownObject {
    /// Which object.
    pub object_id: ObjectId,
    /// Estimated `T_world_object`.
    pub pose: Isometry3<f64>,
}

impl KnownObject {
    /// Every object of `objects` but the one at `index`: what a pick of that one plans
    /// around.
    pub fn others(objects: &[KnownObject], index: usize) -> Vec<KnownObject> {
        objects
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != index)
            .map(|(_, o)| *o)
            .collect()
    }
}

/// The geometry of the library's objects: render meshes and physical bodies (convex
/// decompositions, used for collision checks).
pub struct ObjectGeometry<'a> {
    /// Meshes by object id.
    pub meshes: &'a BTreeMap<u32, Arc<Mesh>>,
    /// Bodies by object id.
    pub bodies: &'a BTreeMap<ObjectId, PhysicsBody>,
}

/// What the cell knows of the scene: the estimated objects at their poses, and what the
/// camera saw of everything (objects nobody estimated included).
pub struct KnownScene<'a> {
    /// The estimated objects.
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

    /// The name in replies, recordings and the status.
    pub fn name(self) -> &'static str {
        match self {
            Phase::ToPregrasp => "to_pregrasp",
            Phase::Approach => "approach",
            Phase::Lift => "lift",
            Phase::Transfer => "transfer",
            Phase::Place => "place",
            Phase::Retreat => "retreat",
            Phase::Home => "home",
        }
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

/// The audit of a cell without a ground truth (a real one): nothing to check a motion against
/// but the plan, which was collision-checked against what perception saw.
pub struct PlannedOnly;

impl MotionAudit for PlannedOnly {
    fn check(&mut self, _: Phase, _: ObjectId, _: &JointTrajectory) -> Option<String> {
        None
    }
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
    /// The gripper lost the object while carrying it (its measured opening closed past it).
    Dropped {
        /// The motion after which it was found empty.
        phase: Phase,
    },
    /// A stop request ended the pick after this motion; the gripper keeps what it holds.
    Stopped {
        /// The motion the stop interrupted.
        phase: Phase,
    },
    /// No grasp of the object is reachable without collision.
    NoGrasp,
    /// No free placement is reachable with the object in the gripper.
    NoPlacement,
    /// Every placement asked for is taken (another object, or something seen there).
    PlacementOccupied,
    /// Something rests on or over the object (seen above it): lifting it would drag or
    /// topple that too.
    Supporting,
    /// A motion could not be planned or executed.
    MotionFailed {
        /// Why.
        reason: String,
    },
}

/// The hardware a pick-and-place drives.
pub struct Hands<'a> {
    /// The arm.
    pub arm: &'a dyn Arm,
    /// The gripper.
    pub gripper: &'a dyn Gripper,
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
