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

/// Caller-owned planes a capture writes into (e.g. a loaned shared-memory sample), each
/// `width × height` pixels of the camera's intrinsics.
pub struct FrameBuffers<'a> {
    /// RGB8, `width * height * 3` bytes.
    pub rgb: &'a mut [u8],
    /// Raw depth, `width * height` values.
    pub depth: &'a mut [u16],
}

/// What a capture into [`FrameBuffers`] reports besides the pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaptureInfo {
    /// See [`RgbdFrame::frame_id`].
    pub frame_id: u64,
    /// See [`RgbdFrame::timestamp_ns`].
    pub timestamp_ns: u64,
    /// See [`RgbdFrame::camera_pose`].
    pub camera_pose: Isometry3<f64>,
}

/// An RGB-D camera.
pub trait Camera: Send {
    /// Intrinsics of the frames it delivers.
    fn intrinsics(&self) -> &CameraIntrinsics;

    /// Captures one frame into `out`. The default captures a frame and copies it; cameras
    /// that can write in place (the simulated one) override it.
    ///
    /// # Errors
    /// The capture failed, or `out` is not the camera's size.
    fn capture_into(&mut self, out: FrameBuffers<'_>) -> Result<CaptureInfo, CameraError> {
        let frame = self.capture()?;
        check_buffers(&frame.intrinsics, &out)?;
        out.rgb.copy_from_slice(&frame.rgb);
        out.depth.copy_from_slice(&frame.depth);
        Ok(CaptureInfo {
            frame_id: frame.frame_id,
            timestamp_ns: frame.timestamp_ns,
            camera_pose: frame.camera_pose,
        })
    }

    /// Captures one frame.
    ///
    /// # Errors
    /// The capture failed.
    fn capture(&mut self) -> Result<RgbdFrame, CameraError>;
}

/// Refuses buffers that are not `intrinsics`' size.
///
/// # Errors
/// [`CameraError::Capture`] naming the sizes.
pub fn check_buffers(
    intrinsics: &CameraIntrinsics,
    out: &FrameBuffers<'_>,
) -> Result<(), CameraError> {
    let n = intrinsics.width as usize * intrinsics.height as usize;
    if out.rgb.len() != n * 3 || out.depth.len() != n {
        return Err(CameraError::Capture(format!(
            "buffers of {} colour bytes and {} depth values for a {}×{} camera",
            out.rgb.len(),
            out.depth.len(),
            intrinsics.width,
            intrinsics.height
        )));
    }
    Ok(())
}

/// Where the camera is when a frame is captured, `T_world_camera` (for a wrist camera: the
/// arm's forward kinematics and the hand-eye calibration, see
/// [`crate::cell::Cell::camera_pose_source`]).
pub type PoseSource = Box<dyn FnMut() -> Result<nalgebra::Isometry3<f64>, CameraError> + Send>;
