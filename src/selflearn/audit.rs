//! The simulated cell's audit of pick-and-place motions: each motion, just before it runs,
//! is checked against where the objects really are (the simulator's truth) — the objects
//! the planner did not know about included — so that "zero collisions" is measured, not
//! assumed from the plan.

use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};

use super::reconfigure::{MotionAudit, Phase, bounding_radius};
use crate::cell::Cell;
use crate::objects::ObjectId;
use crate::physics::PhysicsBody;
use crate::robot::collision::LinkShape;
use crate::robot::{CollisionChecker, JointTrajectory, Obstacle};
use crate::sim::hand::SimHand;
use crate::sim::scene::SimScene;

/// Resolution of the audit along a motion: no point of the robot moves farther between two
/// checked configurations, m.
const RESOLUTION: f64 = 0.005;

/// Audits motions against a simulated world.
pub struct TruthAudit<'a> {
    cell: &'a Cell,
    scene: Arc<RwLock<SimScene>>,
    hand: Arc<SimHand>,
    bodies: &'a BTreeMap<ObjectId, PhysicsBody>,
}

impl<'a> TruthAudit<'a> {
    /// An audit of `cell`'s arm in `scene`, whose held object `hand` knows.
    pub fn new(
        cell: &'a Cell,
        scene: Arc<RwLock<SimScene>>,
        hand: Arc<SimHand>,
        bodies: &'a BTreeMap<ObjectId, PhysicsBody>,
    ) -> Self {
        TruthAudit {
            cell,
            scene,
            hand,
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
        let scene = self.scene.read().unwrap_or_else(|e| e.into_inner()).clone();
        let held = self.hand.held();
        let start = self.cell.tool_pose(trajectory.position_samples().next()?);
        let mut obstacles = Vec::new();
        let mut attached = Vec::new();
        for (i, o) in scene.objects.iter().enumerate() {
            let Some(body) = self.bodies.get(&ObjectId(o.object_id)) else {
                continue;
            };
            let radius = bounding_radius(&o.mesh);
            let is_target = o.object_id == target.0;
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
                format!("object {} (instance {})", o.object_id, o.instance),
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
