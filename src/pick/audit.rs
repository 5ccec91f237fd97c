//! The simulated cell's audit of pick-and-place motions: each motion, just before it runs,
//! is checked against where the objects really are (the simulator's truth) — the objects
//! the planner did not know about included — so that "zero collisions" is measured, not
//! assumed from the plan.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::backend::GroundTruth;
use crate::cell::Cell;
use crate::objects::ObjectId;
use crate::physics::PhysicsBody;
use crate::pick::{MotionAudit, Phase, bounding_radius};
use crate::robot::collision::LinkShape;
use crate::robot::{CollisionChecker, JointTrajectory, Obstacle};

/// Resolution of the audit along a motion: no point of the robot moves farther between two
/// checked configurations, m.
const RESOLUTION: f64 = 0.005;

/// Audits motions against the ground truth of a simulated cell.
pub struct TruthAudit<'a> {
    cell: &'a Cell,
    truth: &'a dyn GroundTruth,
    bodies: &'a BTreeMap<ObjectId, PhysicsBody>,
}

impl<'a> TruthAudit<'a> {
    /// An audit of `cell`'s arm against `truth` (the objects' `bodies` by id).
    pub fn new(
        cell: &'a Cell,
        truth: &'a dyn GroundTruth,
        bodies: &'a BTreeMap<ObjectId, PhysicsBody>,
    ) -> Self {
        TruthAudit {
            cell,
            truth,
            bodies,
        }
    }
}

impl MotionAudit for TruthAudit<'_> {
    fn check(
        &mut self,
        phase: Phase,
        target: ObjectId,
        trajectory: &JointTrajectory,
    ) -> Option<String> {
        let scene = self.truth.scene();
        let held = scene.held;
        let start = self.cell.tool_pose(trajectory.position_samples().next()?);
        let mut obstacles = Vec::new();
        let mut attached = Vec::new();
        for (i, o) in scene.objects.iter().enumerate() {
            let Some(body) = self.bodies.get(&o.object_id) else {
                continue;
            };
            let radius = bounding_radius(&o.mesh);
            let is_target = o.object_id == target;
            if Some(i) == held {
                // Carried: part of the arm, except where it is meant to touch.
                if !phase.touches_target() {
                    attached.push(LinkShape {
                        link: self.cell.tool,
                        origin: start.inverse() * o.pose,
                        shape: body.shape.clone(),
                        radius,
                    });
                }
                continue;
            }
            if is_target && phase.touches_target() {
                continue;
            }
            obstacles.push(Obstacle::new(
                format!("object {} (instance {})", o.object_id.0, o.instance),
                o.pose,
                body.shape.clone(),
                radius,
            ));
        }
        let world = Arc::new(
            self.cell
                .collision
                .with(&self.cell.robot, obstacles, attached),
        );
        let mut checker = CollisionChecker::new(self.cell.robot.clone(), world);
        let path: Vec<Vec<f64>> = trajectory
            .position_samples()
            .map(|q| self.cell.full_configuration(q))
            .collect();
        checker
            .check_path(&path, RESOLUTION)
            .err()
            .map(|c| c.collision.to_string())
    }
}
