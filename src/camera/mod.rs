//! RGB-D cameras: the frame type and the `Camera` trait every camera (simulated or real)
//! implements.

pub mod frame;

pub use frame::{
    Camera, CameraError, CaptureInfo, FrameBuffers, PoseSource, RgbdFrame, check_buffers,
};
