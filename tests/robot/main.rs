//! Tests of the robot: URDF, kinematics, IK, motion, collision and the arm/gripper conformance
//! suite (`src/robot`), in one binary: a test binary links the whole crate (~240 MB each), so
//! one per area keeps CI's link time and disk down.

#[path = "../common/mod.rs"]
mod common;

mod backend_conformance;
mod cartesian;
mod collision;
mod description;
mod ik;
mod kinematics;
mod motion;
mod urdf;
