//! RGB-D frames and the camera interface every backend implements.

use nalgebra::Isometry3;

use crate::config::CameraIntrinsics;

/// One RGB-D capture, registered (depth and colour share the pixel grid and intrinsics).
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdFrame {
    /// Increasing per camera, from 0.
    pub frame_id: u64,
    /// Capture time, ns (the simulated camera uses simulated time since its start).
    pub timestamp_ns: u64,
    /// Intrinsics and depth encoding.
    pub intrinsics: CameraIntrinsics,
    /// `T_world_camera` (optical frame) at capture.
    pub camera_pose: Isometry3<f64>,
    /// RGB8, row-major, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
    /// Raw depth, row-major: depth_mm = value × `intrinsics.depth_scale`; 0 = no return.
    pub depth: Vec<u16>,
}

impl RgbdFrame {
    /// Depth of pixel `(x, y)` in metres, `None` where there is no return.
    pub fn depth_m(&self, x: u32, y: u32) -> Option<f64> {
        let v = self.depth[(y * self.intrinsics.width + x) as usize];
        (v > 0).then(|| v as f64 * self.intrinsics.depth_scale / 1000.0)
    }
}

/// Why a capture failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// The camera's pose could not be read (e.g. the arm backend is gone).
    #[error("camera pose unavailable: {0}")]
    PoseUnavailable(String),
    /// Rendering (simulated camera) or the device failed.
    #[error("capture failed: {0}")]
    Capture(String),
}

/// An RGB-D camera.
pub trait Camera: Send {
    /// Intrinsics of the frames it delivers.
    fn intrinsics(&self) -> &CameraIntrinsics;
    /// Captures one frame.
    fn capture(&mut self) -> Result<RgbdFrame, CameraError>;
}
