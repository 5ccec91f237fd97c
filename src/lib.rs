//! physcell — a robot cell controller that finds the 6-DoF poses of known objects in clutter.
//!
//! One folder per capability, each usable and testable alone; `ARCHITECTURE.md` has the rules
//! between them (checked by `tests/architecture.rs`).
//!
//! | layer | modules |
//! |---|---|
//! | foundations | [`geometry`] (poses, meshes, mesh I/O, supports), [`config`] (the cell file, calibration, sensor domains), [`stamp`] (UTC stamps for file names) |
//! | the world's things | [`objects`] (the object library), [`physics`] (rapier world, convex decompositions), [`render`] (CPU renderer) |
//! | devices | [`robot`] (URDF, kinematics, IK, collision, motion, `Arm`/`Gripper`), [`camera`] (frames, `Camera`), [`cell`] (a loaded, checked cell), [`backend`] (the hardware seam) |
//! | perception | [`detect`] and [`onnx`] (detectors), [`pose`] (Alg. 2), [`search`] (Alg. 3–5), [`perception`] (the one frame → poses facade; [`perception::multiview`] for several views) |
//! | data | [`dataset`] (BOP I/O, generation, split estimates), [`eval`] (scoring poses and detectors), [`train`] (the segmenter) |
//! | the simulator | [`sim`] (world, arm, gripper, camera, sensor model, `SimBackend`) — nothing above it imports it but [`assembly`] |
//! | the cell at work | [`calib`] (the target, hand-eye, surface and drift check), [`pick`] (pick-and-place), [`selflearn`] (Alg. 6), [`ipc`] (shared memory), [`record`] (MCAP), [`daemon`] (physcelld) |
//! | assembly | [`assembly`]: the backend a cell file names, and the jobs on the simulated cell (the demo, one graded labeling round) |
//!
//! How a frame becomes poses: a [`camera::Camera`] delivers an [`camera::RgbdFrame`];
//! [`perception::Perceiver::perceive`] runs the detector and
//! [`perception::pipeline::estimate_image`] (surface, segments, hypotheses, scene search); the
//! caller publishes, records or writes the poses.
#![warn(missing_docs)]

pub mod assembly;
pub mod backend;
pub mod calib;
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
pub mod pick;
pub mod pose;
pub mod record;
pub mod render;
pub mod robot;
pub mod search;
pub mod selflearn;
pub mod sim;
pub mod stamp;
pub mod thread_priority;
pub mod train;
