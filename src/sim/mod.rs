//! The simulator: everything that stands in for the real cell. Objects dropped, packed and
//! rearranged on resting surfaces ([`mod@drop`], [`packing`], [`arrangement`], [`dependency`]), the
//! scene they form ([`scene`]), the simulated arm, gripper and the hand that carries objects
//! ([`arm`], `gripper`, `hand`), the simulated camera with its sensor domains
//! (`camera`, `sensor`; the domain files it reads are [`crate::config::domain`]), the detector that reads the simulator's instance masks
//! ([`mask_detector`]), the backend that assembles them into a cell ([`backend`]), a cell's
//! dropped objects and one camera frame of them ([`snapshot`]), and the calibration board as
//! the world holds it ([`calibration_target`]).
//!
//! Nothing outside `sim/` depends on it but the places where a simulated cell is chosen: the
//! binaries, dataset generation and the tests.

pub mod arm;
pub mod arrangement;
pub mod backend;
pub mod calibration_target;
mod camera;
mod cell;
pub mod dependency;
pub mod drop;
mod gaussian;
mod gripper;
mod hand;
pub mod mask_detector;
pub mod packing;
pub mod scene;
mod sensor;
pub mod snapshot;

pub use arm::{SimArm, SimArmOptions};
pub use camera::SimCamera;
pub use cell::SimCell;
pub use gripper::{FingerContact, SimGripper};
pub use sensor::{
    CleanImages, SensorGeometry, apply_sensor_model, apply_sensor_model_with, object_of_instance,
};
