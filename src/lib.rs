//! physcell — a robot cell controller that finds the 6-DoF poses of known objects in clutter.
//!
//! The crate is organised one module per stage; each is usable and testable alone:
//! - [`geometry`]: poses, rotations and the conversions every other module shares.
//! - [`config`]: the cell description (`sim/cell.toml`) and its calibration folder, with typed,
//!   validated loading.
//! - [`robot`]: URDF loading, kinematics (FK, IK), collision checking, jerk-limited motion and
//!   the `Arm`/`Gripper` backends with their simulated implementation.
//! - [`cell`]: a loaded, checked cell: configuration + robot + collision world + solved views.
//! - [`eval`]: scoring pose estimates (BOP results) against a dataset's ground truth.
#![warn(missing_docs)]

pub mod assembly;
pub mod backend;
pub mod camera;
pub mod cell;
pub mod config;
pub mod daemon;
pub mod dataset;
pub mod detect;
pub mod eval;
pub mod geometry;
pub mod ipc;
pub mod objects;
pub mod onnx;
pub mod perception;
pub mod physics;
pub mod pose;
pub mod record;
pub mod render;
pub mod robot;
pub mod search;
pub mod selflearn;
pub mod sim;
pub mod thread_priority;
pub mod train;
