//! Tests of the robot: URDF, kinematics, IK, motion, collision and the arm/gripper conformance
//! suite (`src/robot`).

mod backend_conformance;
mod cartesian;
mod collision;
mod description;
mod ik;
mod kinematics;
mod motion;
mod urdf;
