//! The simulated devices of a loaded cell: its arm at home, its gripper, the objects dropped
//! on its resting surface, and the tool pose the simulated hand follows.

use std::borrow::Cow;
use std::sync::Arc;

use crate::cell::Cell;
use crate::physics::{CellPhysics, ObjectSet, PhysicsWorld};
use crate::robot::Arm;

use super::drop::{DropSpec, Placement, ReleaseError, random_drop};
use super::gripper::SimGripper;
use super::hand::ToolPose;
use super::{SimArm, SimArmOptions};

/// A cell's simulated devices.
pub trait SimCell {
    /// Starts the simulated arm at home.
    ///
    /// # Errors
    /// The control loop does not start.
    fn spawn_sim_arm(&self) -> Result<SimArm, crate::robot::ArmError>;
    /// The simulated gripper (stroke and speed from the URDF finger joint; two fingers).
    fn sim_gripper(&self) -> SimGripper;
    /// Drops `count` objects of `set` (a random subset, seeded by `seed`) from 15 cm above
    /// the resting surface and lets them settle: the simulated world the cell's daemon, demo
    /// and `sim` commands start from. Objects that roll off stay where they fell.
    ///
    /// # Errors
    /// The physics refuses a release.
    fn drop_objects(
        &self,
        set: &ObjectSet,
        count: usize,
        seed: u64,
    ) -> Result<Vec<Placement>, ReleaseError>;
    /// Where the tool centre point is, read live from `arm` (FK of the tool link).
    fn tool_pose_source(&self, arm: Arc<dyn Arm>) -> ToolPose;
    /// The cell the simulator builds its hardware from: the camera mounted and the surface
    /// placed where `[sim] hardware_calibration` and `calibration_error` say (this cell
    /// itself when they say nothing).
    fn hardware(&self) -> Cow<'_, Cell>;
}

impl SimCell for Cell {
    fn spawn_sim_arm(&self) -> Result<SimArm, crate::robot::ArmError> {
        let options = SimArmOptions {
            rate_hz: self.config.motion.control_rate_hz,
            watchdog_timeout: std::time::Duration::from_secs_f64(
                self.config.motion.watchdog_timeout_s,
            ),
            ..SimArmOptions::default()
        };
        SimArm::spawn(self.limits.clone(), &self.home, options)
    }

    fn sim_gripper(&self) -> SimGripper {
        let v = &self.robot.variables[self.gripper_variable];
        SimGripper::new(2.0 * v.upper, 2.0 * v.max_velocity)
    }

    fn drop_objects(
        &self,
        set: &ObjectSet,
        count: usize,
        seed: u64,
    ) -> Result<Vec<Placement>, ReleaseError> {
        use rand::SeedableRng;
        let mut physics = PhysicsWorld::new(&self.supports(), self.physics_options());
        let spec = DropSpec {
            surface_pose: self.config.surface_pose,
            extent: self.config.surface.extent,
            drop_height: 0.15,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        random_drop(set, &mut physics, &spec, count, &mut rng)
    }

    fn hardware(&self) -> Cow<'_, Cell> {
        let truth = self.config.sim_hardware;
        if truth.hand_eye == self.config.hand_eye && truth.surface_pose == self.config.surface_pose
        {
            return Cow::Borrowed(self);
        }
        let mut cell = self.clone();
        cell.config.hand_eye = truth.hand_eye;
        cell.config.surface_pose = truth.surface_pose;
        Cow::Owned(cell)
    }

    fn tool_pose_source(&self, arm: Arc<dyn Arm>) -> ToolPose {
        let robot = self.robot.clone();
        let tool = self.tool;
        let base = self.full_configuration(&self.home);
        let variables = self.arm_variables.clone();
        Box::new(move || {
            let mut q = base.clone();
            for (&v, &x) in variables.iter().zip(arm.state().positions()) {
                q[v] = x;
            }
            robot.link_pose(&q, tool)
        })
    }
}
