//! The payloads of the daemon's shared-memory services, as plain C structs.
//!
//! Every type is `#[repr(C)]`, little-endian, with explicit padding fields so that its layout
//! is the same in C, C++ and Python (`ctypes`). iceoryx2 matches the publisher's and the
//! subscriber's types by name, size and alignment only — not by field — so the tests at the
//! bottom pin every offset; the README's tables are written from them. Changing a layout
//! means changing its type name (`…V1` → `…V2`), so that old clients refuse to connect
//! instead of misreading.

use iceoryx2::prelude::ZeroCopySend;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// Most joints a [`JointStatesV1`] carries.
pub const MAX_JOINTS: usize = 16;
/// Most estimates a [`PoseArrayV1`] carries.
pub const MAX_POSES: usize = 64;
/// Bytes of the text field of a control request or response (UTF-8, NUL-padded).
pub const CONTROL_TEXT_BYTES: usize = 16384;

/// A rigid transform: translation (m) and unit quaternion in `x, y, z, w` order
/// (the order of ROS, Foxglove and Eigen's coefficients).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("physcell_TransformV1")]
#[repr(C)]
pub struct TransformV1 {
    /// Metres.
    pub translation: [f64; 3],
    /// `x, y, z, w`.
    pub rotation_xyzw: [f64; 4],
}

impl From<&Isometry3<f64>> for TransformV1 {
    fn from(pose: &Isometry3<f64>) -> Self {
        let q = pose.rotation.quaternion();
        let t = pose.translation.vector;
        TransformV1 {
            translation: [t.x, t.y, t.z],
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        }
    }
}

impl TransformV1 {
    /// The isometry (the quaternion is renormalised; `None` if it is zero or not finite).
    pub fn to_isometry(&self) -> Option<Isometry3<f64>> {
        let [x, y, z, w] = self.rotation_xyzw;
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        if !(norm.is_finite() && norm > 1e-9 && self.translation.iter().all(|v| v.is_finite())) {
            return None;
        }
        let [tx, ty, tz] = self.translation;
        Some(Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::from_quaternion(q),
        ))
    }
}

/// The user header of an RGB-D sample on `physcell/<cell>/camera/<id>/rgbd`.
///
/// The sample's payload is a byte slice: `rgb_bytes` of RGB8 (row-major, 3 bytes a pixel)
/// at `rgb_offset`, then `depth_bytes` of little-endian `u16` depth at `depth_offset`
/// (`depth_mm = value × depth_scale_mm`, 0 = no return). The payload is 8-byte aligned and
/// `depth_offset` is even, so the depth can be read in place as `u16`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("physcell_FrameHeaderV1")]
#[repr(C)]
pub struct FrameHeaderV1 {
    /// Increasing per camera, from 0.
    pub frame_id: u64,
    /// Capture time on the camera's clock (the simulated camera: simulated time), ns.
    pub capture_ns: u64,
    /// `CLOCK_REALTIME` when the sample was published, ns since the Unix epoch.
    pub publish_unix_ns: u64,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Pinhole intrinsics, OpenCV convention (pixel centres at integer coordinates).
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// See `fx`.
    pub cx: f64,
    /// See `fx`.
    pub cy: f64,
    /// Millimetres per depth unit.
    pub depth_scale_mm: f64,
    /// `T_world_camera` (optical frame: x right, y down, z forward) at capture.
    pub camera_pose: TransformV1,
    /// Byte offset of the RGB8 image in the payload (0).
    pub rgb_offset: u32,
    /// `width × height × 3`.
    pub rgb_bytes: u32,
    /// Byte offset of the depth image in the payload.
    pub depth_offset: u32,
    /// `width × height × 2`.
    pub depth_bytes: u32,
}

impl FrameHeaderV1 {
    /// Bytes of the payload a `width × height` frame needs.
    pub fn payload_bytes(width: u32, height: u32) -> usize {
        let (rgb, depth) = Self::plane_bytes(width, height);
        Self::depth_offset_after(rgb) + depth
    }

    fn plane_bytes(width: u32, height: u32) -> (usize, usize) {
        let n = width as usize * height as usize;
        (n * 3, n * 2)
    }

    /// Depth starts at the first 8-byte boundary after the colour.
    fn depth_offset_after(rgb_bytes: usize) -> usize {
        rgb_bytes.div_ceil(8) * 8
    }

    /// Sets the size fields for a `width × height` frame.
    pub fn set_size(&mut self, width: u32, height: u32) {
        let (rgb, depth) = Self::plane_bytes(width, height);
        self.width = width;
        self.height = height;
        self.rgb_offset = 0;
        self.rgb_bytes = rgb as u32;
        self.depth_offset = Self::depth_offset_after(rgb) as u32;
        self.depth_bytes = depth as u32;
    }
}

/// A sample on `physcell/<cell>/joint_states`: the arm at one control tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("physcell_JointStatesV1")]
#[repr(C)]
pub struct JointStatesV1 {
    /// Increasing per daemon run, from 0.
    pub sequence: u64,
    /// `CLOCK_REALTIME`, ns since the Unix epoch.
    pub unix_ns: u64,
    /// Joints used in `positions` / `velocities` (the arm's, root first).
    pub count: u32,
    /// The arm's status: 0 idle, 1 executing, 2 servoing, 3 stopping, 4 stopped.
    pub status: u32,
    /// rad (revolute) or m (prismatic).
    pub positions: [f64; MAX_JOINTS],
    /// rad/s or m/s.
    pub velocities: [f64; MAX_JOINTS],
    /// Gripper opening, m.
    pub gripper_width: f64,
}

impl Default for JointStatesV1 {
    fn default() -> Self {
        JointStatesV1 {
            sequence: 0,
            unix_ns: 0,
            count: 0,
            status: 0,
            positions: [0.0; MAX_JOINTS],
            velocities: [0.0; MAX_JOINTS],
            gripper_width: 0.0,
        }
    }
}

/// What an estimate's `status` says.
pub mod pose_status {
    /// The scene search placed the object and it is physically settled.
    pub const OK: u32 = 0;
    /// Estimated, with a render agreement below the daemon's confidence threshold.
    pub const LOW_CONFIDENCE: u32 = 1;
    /// Estimated, from a detection scored below the detector's calibrated threshold
    /// (`physcell.confidence` in the model): as likely a false object as a real one.
    pub const UNCERTAIN_DETECTION: u32 = 2;
}

/// One object instance's pose.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("physcell_PoseEstimateV1")]
#[repr(C)]
pub struct PoseEstimateV1 {
    /// The object's id in the cell's library (BOP `obj_id`).
    pub object_id: u32,
    /// Instance of that object in this estimate, from 0 (several of one object are separate).
    pub instance: u32,
    /// See [`pose_status`].
    pub status: u32,
    /// Padding; 0.
    pub reserved: u32,
    /// Confidence in [0, 1]: rendered and observed depth agree over the object's pixels.
    pub score: f64,
    /// The frame the estimate was computed on.
    pub frame_id: u64,
    /// `T_world_object`.
    pub world: TransformV1,
    /// `T_camera_object` (optical frame of that frame's camera).
    pub camera: TransformV1,
}

/// A sample on `physcell/<cell>/poses`: the latest scene estimate.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("physcell_PoseArrayV1")]
#[repr(C)]
pub struct PoseArrayV1 {
    /// Increasing per daemon run, from 1.
    pub estimate_id: u64,
    /// The frame estimated.
    pub frame_id: u64,
    /// `CLOCK_REALTIME` when the estimate finished, ns since the Unix epoch.
    pub unix_ns: u64,
    /// Wall-clock seconds of the estimate (detection + hypotheses + search).
    pub seconds: f64,
    /// Entries used in `poses`.
    pub count: u32,
    /// Padding; 0.
    pub reserved: u32,
    /// The estimates, `count` of them.
    pub poses: [PoseEstimateV1; MAX_POSES],
}

impl Default for PoseArrayV1 {
    fn default() -> Self {
        PoseArrayV1 {
            estimate_id: 0,
            frame_id: 0,
            unix_ns: 0,
            seconds: 0.0,
            count: 0,
            reserved: 0,
            poses: [PoseEstimateV1::default(); MAX_POSES],
        }
    }
}

impl PoseArrayV1 {
    /// The used entries.
    pub fn used(&self) -> &[PoseEstimateV1] {
        &self.poses[..(self.count as usize).min(MAX_POSES)]
    }
}

/// A request on `physcell/<cell>/control`. `kind` says what; `text` carries the argument
/// (view name, recording path) as UTF-8, NUL-padded; see [`super::control::Command`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("physcell_ControlRequestV1")]
#[repr(C)]
pub struct ControlRequestV1 {
    /// See [`super::control::kind`].
    pub kind: u32,
    /// Bytes used in `text`.
    pub text_len: u32,
    /// A numeric argument (e.g. the gripper opening in m); NaN when unused.
    pub value: f64,
    /// UTF-8 argument.
    pub text: [u8; CONTROL_TEXT_BYTES],
}

/// The response to a [`ControlRequestV1`]: `ok` is 1 on success; `text` is a JSON document
/// (the result, or `{"error": "…"}`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("physcell_ControlResponseV1")]
#[repr(C)]
pub struct ControlResponseV1 {
    /// The request's kind.
    pub kind: u32,
    /// 1 success, 0 failure.
    pub ok: u32,
    /// Bytes used in `text`.
    pub text_len: u32,
    /// Padding; 0.
    pub reserved: u32,
    /// UTF-8 JSON.
    pub text: [u8; CONTROL_TEXT_BYTES],
}

#[cfg(test)]
mod tests {
    use std::mem::{align_of, offset_of, size_of};

    use super::*;

    #[test]
    fn frame_header_layout_is_pinned() {
        assert_eq!(size_of::<TransformV1>(), 56);
        assert_eq!(offset_of!(TransformV1, rotation_xyzw), 24);
        assert_eq!(size_of::<FrameHeaderV1>(), 144);
        assert_eq!(align_of::<FrameHeaderV1>(), 8);
        let offsets = [
            offset_of!(FrameHeaderV1, frame_id),
            offset_of!(FrameHeaderV1, capture_ns),
            offset_of!(FrameHeaderV1, publish_unix_ns),
            offset_of!(FrameHeaderV1, width),
            offset_of!(FrameHeaderV1, height),
            offset_of!(FrameHeaderV1, fx),
            offset_of!(FrameHeaderV1, depth_scale_mm),
            offset_of!(FrameHeaderV1, camera_pose),
            offset_of!(FrameHeaderV1, rgb_offset),
            offset_of!(FrameHeaderV1, depth_bytes),
        ];
        assert_eq!(offsets, [0, 8, 16, 24, 28, 32, 64, 72, 128, 140]);
    }

    #[test]
    fn joint_and_pose_layouts_are_pinned() {
        assert_eq!(size_of::<JointStatesV1>(), 24 + 2 * 8 * MAX_JOINTS + 8);
        assert_eq!(offset_of!(JointStatesV1, positions), 24);
        assert_eq!(offset_of!(JointStatesV1, velocities), 24 + 8 * MAX_JOINTS);
        assert_eq!(size_of::<PoseEstimateV1>(), 144);
        assert_eq!(offset_of!(PoseEstimateV1, score), 16);
        assert_eq!(offset_of!(PoseEstimateV1, world), 32);
        assert_eq!(offset_of!(PoseEstimateV1, camera), 88);
        assert_eq!(offset_of!(PoseArrayV1, count), 32);
        assert_eq!(offset_of!(PoseArrayV1, poses), 40);
        assert_eq!(size_of::<PoseArrayV1>(), 40 + 144 * MAX_POSES);
    }

    #[test]
    fn control_layouts_are_pinned() {
        assert_eq!(offset_of!(ControlRequestV1, value), 8);
        assert_eq!(offset_of!(ControlRequestV1, text), 16);
        assert_eq!(size_of::<ControlRequestV1>(), 16 + CONTROL_TEXT_BYTES);
        assert_eq!(offset_of!(ControlResponseV1, text), 16);
        assert_eq!(size_of::<ControlResponseV1>(), 16 + CONTROL_TEXT_BYTES);
    }

    #[test]
    fn depth_starts_aligned_after_the_colour() {
        let mut h = FrameHeaderV1::default();
        h.set_size(5, 3);
        assert_eq!((h.rgb_bytes, h.depth_offset, h.depth_bytes), (45, 48, 30));
        assert_eq!(FrameHeaderV1::payload_bytes(5, 3), 78);
        h.set_size(640, 480);
        assert_eq!(h.depth_offset, 921_600);
    }

    #[test]
    fn transforms_round_trip_and_refuse_nonsense() {
        let pose = Isometry3::new(
            nalgebra::Vector3::new(0.1, -0.2, 0.3),
            nalgebra::Vector3::new(0.4, 0.5, -0.6),
        );
        let back = TransformV1::from(&pose).to_isometry().unwrap();
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-15);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-12);
        let zero = TransformV1::default();
        assert!(zero.to_isometry().is_none());
        let nan = TransformV1 {
            translation: [f64::NAN, 0.0, 0.0],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        assert!(nan.to_isometry().is_none());
    }
}
