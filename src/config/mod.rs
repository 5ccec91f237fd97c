//! The cell description: `sim/cell.toml`, its calibration folder and the sensor domains it
//! names (`sim/domains/*.toml`).
//!
//! Loading is typed and validated: unknown keys are rejected, and every value that is out of
//! range is reported with the file, the field and the reason, e.g.
//! `calib/sim-cell/camera.toml: fx = -600: must be > 0`. Relative paths inside a file are
//! resolved against that file's folder.

mod calib;
mod cell;
pub mod domain;
pub(crate) mod error;
mod paths;
pub mod recording;
mod supports;

pub use calib::{CameraIntrinsics, Distortion, PoseFile, load_camera, load_pose_file};
pub use cell::{
    CellConfig, DaemonConfig, MotionConfig, ObstacleConfig, PerJoint, PickConfig, PlacementConfig,
    RobotConfig, SimBoard, SimConfig, SurfaceConfig, SurfaceKind, ViewpointConfig,
    load_cell_config,
};
pub use domain::Domain;
pub use error::ConfigError;
pub use paths::normalize_lexically;
