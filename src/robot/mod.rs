//! The arm: URDF loading, kinematics, collision, motion and the backends that move it.

pub mod backend;
pub mod collision;
pub mod conformance;
mod ik;
mod model;
pub mod motion;
mod packages;
mod plan;
mod urdf;

pub use backend::{
    Arm, ArmError, ArmState, ArmStatus, Gripper, GripperStatus, LoopStats, StopReason,
};
pub use collision::{Collision, CollisionChecker, CollisionModel, Obstacle};
pub use ik::{IkOptions, IkSolution, IkSolver};
pub use model::{LinkId, RobotModel};
pub use motion::{JointTrajectory, MotionError, MotionLimits, TrajectoryGenerator};
pub use packages::PackageResolver;
pub use plan::{MotionPlanner, PlanError, PlanOptions};
pub use urdf::{
    CollisionMesh, UrdfError, UrdfWarning, ValidatedUrdf, load_urdf, load_urdf_with, parse_urdf,
    parse_urdf_with,
};
