//! RGB-D cameras: the frame type and the `Camera` trait every camera (simulated or real)
//! implements. Their intrinsics are the calibration's one type, [`CameraIntrinsics`] (OpenCV's
//! pixel convention), re-exported here.

pub mod frame;

pub use crate::config::CameraIntrinsics;
pub use frame::{
    Camera, CameraError, CaptureInfo, FrameBuffers, PoseSource, RgbdFrame, check_buffers,
};
