//! Session recordings in MCAP, and reading them back, in two profiles: `physcell`
//! (Foxglove's protobuf schemas and JSON) and `ros2` (`ros2msg` schemas and CDR, which
//! `ros2 bag` and ROS 2 bag libraries read).
//!
//! | topic | `physcell` profile | `ros2` profile | what |
//! |---|---|---|---|
//! | `/physcell/session` | JSON `physcell.Session` | `std_msgs/msg/String` (the JSON) | once, first: cell, seed, detector, search settings |
//! | `/robot_description` | JSON `std_msgs/msg/String` | `std_msgs/msg/String` | once, after the session: the robot's URDF |
//! | `/camera/<id>/rgb` | `foxglove.RawImage` | `sensor_msgs/msg/Image` | `rgb8`, every frame (raw images) |
//! | `/camera/<id>/rgb/compressed` | `foxglove.CompressedImage` | `sensor_msgs/msg/CompressedImage` | PNG or JPEG, every frame (compressed images) |
//! | `/camera/<id>/depth` | `foxglove.RawImage` | `sensor_msgs/msg/Image` | `16UC1` mm or `32FC1` m (REP 118), every frame (raw images) |
//! | `/camera/<id>/depth/compressed` | `foxglove.CompressedImage` | `sensor_msgs/msg/CompressedImage` | 16-bit PNG, mm, every frame (compressed images) |
//! | `/camera/<id>/calibration` | `foxglove.CameraCalibration` | `sensor_msgs/msg/CameraInfo` | with every frame |
//! | `/camera/<id>/frame` | JSON `physcell.Frame` | `std_msgs/msg/String` (the JSON) | frame id, camera pose, depth scale (what replay needs) |
//! | `/tf` | `foxglove.FrameTransforms` | `tf2_msgs/msg/TFMessage` | the URDF's tree (world → root, each joint's parent → child); world → the camera at each frame; the camera → each object of the latest estimate, re-sent with every frame |
//! | `/joint_states` | JSON `physcell.JointStates` | `sensor_msgs/msg/JointState` (the gripper's opening as joint `gripper_width`) | the arm at the recorder's joint rate |
//! | `/camera/<id>/detections` | `foxglove.ImageAnnotations` | — | detector boxes on the estimated frame |
//! | `/poses` | JSON `physcell.PoseEstimates` | `geometry_msgs/msg/PoseArray` | each scene estimate (world frame) |
//! | `/physcell/estimates` | — | `std_msgs/msg/String` (JSON `physcell.PoseEstimates`) | each scene estimate, full precision |
//! | `/objects` | — | `vision_msgs/msg/Detection3DArray` | each estimate: object names, scores, poses and boxes |
//! | `/scene` | `foxglove.SceneUpdate` | — | object meshes at the estimated poses |
//! | `/physcell/pick` | JSON `physcell.Pick` | `std_msgs/msg/String` (the JSON) | each `pick` request's answer: phases, grasp, poses |
//!
//! Files are chunked and zstd-compressed: a recording cut short by a crash reads back up to
//! its last complete chunk ([`reader::Recording`] reports it as truncated). The MCAP header's
//! profile and the first message on `/physcell/session` are how replay tells a physcell
//! recording from another file.

mod cdr;
pub mod images;
pub mod reader;
pub mod ros2;
pub mod writer;

use std::collections::BTreeMap;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

pub use crate::config::recording::{ImageStorage, Profile};
pub use reader::{RecordedFrame, Recording};
pub use writer::{Recorder, RecorderOptions};

/// Topic names.
pub mod topic {
    /// Session description.
    pub const SESSION: &str = "/physcell/session";
    /// Transforms.
    pub const TF: &str = "/tf";
    /// Joint states.
    pub const JOINT_STATES: &str = "/joint_states";
    /// Scene estimates (`physcell`: the records; `ros2`: a pose array).
    pub const POSES: &str = "/poses";
    /// Scene estimate records in the `ros2` profile.
    pub const ESTIMATES: &str = "/physcell/estimates";
    /// Estimated objects as 3D detections (`ros2`).
    pub const OBJECTS: &str = "/objects";
    /// Object meshes at the estimates.
    pub const SCENE: &str = "/scene";
    /// The daemon's picks.
    pub const PICK: &str = "/physcell/pick";
    /// The robot's URDF.
    pub const ROBOT_DESCRIPTION: &str = "/robot_description";

    /// `/camera/<id>/<what>`.
    pub fn camera(camera: &str, what: &str) -> String {
        format!("/camera/{camera}/{what}")
    }
}

/// What went wrong writing or reading a recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// The file could not be created, written or read.
    #[error("{path}: {source}")]
    Io {
        /// The recording.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP library refused.
    #[error("{path}: {reason}")]
    Mcap {
        /// The recording.
        path: String,
        /// Why.
        reason: String,
    },
    /// The file is not a physcell recording (or not MCAP at all).
    #[error("{path}: not a physcell recording ({reason})")]
    NotPhyscell {
        /// The file.
        path: String,
        /// What is missing.
        reason: String,
    },
    /// A message of the recording could not be decoded.
    #[error("{path}: {topic} message {sequence}: {reason}")]
    BadMessage {
        /// The recording.
        path: String,
        /// Its topic.
        topic: String,
        /// Its sequence number.
        sequence: u32,
        /// Why.
        reason: String,
    },
}

/// The recording's first message: what replay needs to re-run perception as it ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionInfo {
    /// physcell version that recorded.
    pub physcell_version: String,
    /// Cell name.
    pub cell: String,
    /// The cell file, as the daemon was given it.
    pub cell_file: String,
    /// Detector spec (`onnx:PATH`, `sim-mask`).
    pub detector: String,
    /// `mcts`, `heuristic` or `single`.
    pub method: String,
    /// Expansions per tree.
    pub budget_expansions: usize,
    /// Search seed.
    pub seed: u64,
    /// The anytime mode's budget per estimate, s (`[daemon] estimate_budget_s`); `None` for
    /// the deterministic mode, the only one replay reproduces.
    #[serde(default)]
    pub estimate_budget_s: Option<f64>,
    /// Camera ids recorded.
    pub cameras: Vec<String>,
    /// Wall clock at the start, ns since the Unix epoch.
    pub start_unix_ns: u64,
}

/// A pose as recorded: translation (m) and quaternion `x, y, z, w`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Metres.
    pub translation: [f64; 3],
    /// `x, y, z, w`.
    pub rotation_xyzw: [f64; 4],
}

impl From<&Isometry3<f64>> for PoseRecord {
    fn from(p: &Isometry3<f64>) -> Self {
        let t = p.translation.vector;
        let q = p.rotation.quaternion();
        PoseRecord {
            translation: [t.x, t.y, t.z],
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        }
    }
}

impl PoseRecord {
    /// The isometry (quaternion renormalised).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.rotation_xyzw;
        let [tx, ty, tz] = self.translation;
        Isometry3::from_parts(
            nalgebra::Translation3::new(tx, ty, tz),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
        )
    }
}

/// One object instance of a recorded estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPoseRecord {
    /// Library id.
    pub object_id: u32,
    /// Object name.
    pub name: String,
    /// Instance of that object in the estimate, from 0.
    pub instance: u32,
    /// Confidence in [0, 1].
    pub score: f64,
    /// The detector's score of the detection it answers (absent in recordings before it
    /// existed: 0).
    #[serde(default)]
    pub detection_score: f64,
    /// Published as confident: the render agreement and the detector's calibrated threshold
    /// both passed (absent in recordings before it existed: false).
    #[serde(default)]
    pub confident: bool,
    /// `T_world_object`.
    pub world: PoseRecord,
    /// `T_camera_object`.
    pub camera: PoseRecord,
}

/// A detection as recorded (the detector's box on the estimated frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionRecord {
    /// Library id.
    pub object_id: u32,
    /// Detector score.
    pub score: f64,
    /// `[x, y, w, h]`, pixels.
    pub bbox: [u32; 4],
}

/// A scene estimate as recorded on `/poses`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateRecord {
    /// Increasing per daemon run, from 1.
    pub estimate_id: u64,
    /// The camera.
    pub camera: String,
    /// The frame estimated.
    pub frame_id: u64,
    /// Seconds the estimate took.
    pub seconds: f64,
    /// What the detector found.
    pub detections: Vec<DetectionRecord>,
    /// The estimates.
    pub objects: Vec<ObjectPoseRecord>,
    /// Detections without an estimate and why (absent in recordings before it existed).
    #[serde(default)]
    pub dropped: Vec<DroppedRecord>,
    /// Seconds per stage by name (`detect`, `surface`, `segments`, `hypotheses`, `search`,
    /// `polish`; empty in recordings before it existed). A map, not the pipeline's type: the
    /// recording's format does not change when the pipeline gains a stage.
    #[serde(default)]
    pub stages: BTreeMap<String, f64>,
    /// What the anytime mode's budget cut short (nothing in the deterministic mode and in
    /// recordings before it existed).
    #[serde(default)]
    pub budget_cuts: BudgetCutsRecord,
}

/// What an anytime estimate's budget cut short.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BudgetCutsRecord {
    /// Detections whose matching stopped on time, with the candidates it had.
    pub matching: usize,
    /// The scene search or its polish stopped on time, with the best scene it had.
    pub search: bool,
}

/// A detection the estimate left out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroppedRecord {
    /// Its index in the estimate's `detections`.
    pub detection: usize,
    /// Its object.
    pub object_id: u32,
    /// Why, as `estimate --json` names it (`no segment`, `no candidate`, `outside the frame`,
    /// `rejected by search`).
    pub reason: String,
    /// What the stage said.
    pub detail: String,
}

/// Per-frame facts on `/camera/<id>/frame` that the images do not carry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// The camera's frame id.
    pub frame_id: u64,
    /// The camera's capture time, ns.
    pub capture_ns: u64,
    /// `T_world_camera`.
    pub camera_pose: PoseRecord,
    /// Millimetres per depth unit.
    pub depth_scale_mm: f64,
    /// The depth image holds ROS units (REP 118: `16UC1` mm, `32FC1` m, PNG mm); absent in
    /// recordings from before them, whose `16UC1` held the camera's units.
    #[serde(default)]
    pub depth_in_ros_units: bool,
}

/// A joint-state sample on `/joint_states`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointStatesRecord {
    /// Joint names, root first.
    pub names: Vec<String>,
    /// rad or m.
    pub positions: Vec<f64>,
    /// rad/s or m/s.
    pub velocities: Vec<f64>,
    /// Gripper opening, m.
    pub gripper_width: f64,
}
