//! Writing a session to MCAP (see the module table in [`super`] for the topics).

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::Encode;
use foxglove::bytes::Bytes;
use foxglove::messages::{
    CameraCalibration, Color, FrameTransform, FrameTransforms, ImageAnnotations, Point2, Point3,
    PointsAnnotation, Pose, Quaternion, RawImage, SceneEntity, SceneUpdate, TextAnnotation,
    Timestamp, TriangleListPrimitive, Vector3,
};
use nalgebra::Isometry3;
use serde::Serialize;

use super::{
    EstimateRecord, FrameRecord, JointStatesRecord, PROFILE, PoseRecord, RecordError, SessionInfo,
    topic,
};
use crate::camera::RgbdFrame;
use crate::geometry::Mesh;

/// How the file is written.
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderOptions {
    /// Uncompressed bytes per chunk: what a crash can lose at most. Default 4 MiB (a couple
    /// of 640×480 frames).
    pub chunk_bytes: u64,
    /// zstd level. Default 1: 30 Hz RGB-D is ~45 MB/s, and level 1 keeps up on one core.
    pub zstd_level: u32,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            chunk_bytes: 4 << 20,
            zstd_level: 1,
        }
    }
}

/// Counts of what a recorder wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct RecordStats {
    /// Messages written.
    pub messages: u64,
    /// RGB-D frames written.
    pub frames: u64,
    /// Scene estimates written.
    pub estimates: u64,
    /// Joint-state samples written.
    pub joint_states: u64,
}

/// The name of the world frame in `/tf`.
pub const WORLD_FRAME: &str = "world";

/// The `/tf` frame of camera `camera`'s optical frame.
pub fn camera_frame(camera: &str) -> String {
    format!("camera_{camera}")
}

/// The `/tf` frame of an estimated object instance.
pub fn object_frame(object_id: u32, instance: u32) -> String {
    format!("object_{object_id}_{instance}")
}

/// Writes one recording.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    sequences: HashMap<u16, u32>,
    buffer: Vec<u8>,
    stats: RecordStats,
}

/// A Foxglove timestamp of `unix_ns`.
pub(crate) fn timestamp(unix_ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new(
        (unix_ns / 1_000_000_000) as u32,
        (unix_ns % 1_000_000_000) as u32,
    ))
}

fn foxglove_pose(p: &Isometry3<f64>) -> (Vector3, Quaternion) {
    let r = PoseRecord::from(p);
    let [x, y, z] = r.translation;
    let [qx, qy, qz, qw] = r.rotation_xyzw;
    (
        Vector3 { x, y, z },
        Quaternion {
            x: qx,
            y: qy,
            z: qz,
            w: qw,
        },
    )
}

/// A transform of `child` in `parent` for `/tf`.
pub fn frame_transform(
    unix_ns: u64,
    parent: &str,
    child: &str,
    pose: &Isometry3<f64>,
) -> FrameTransform {
    let (t, q) = foxglove_pose(pose);
    FrameTransform {
        timestamp: timestamp(unix_ns),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(t),
        rotation: Some(q),
    }
}

impl Recorder {
    /// Creates `path` (replacing a file there) and writes the session description first.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn create(
        path: &Path,
        session: &SessionInfo,
        options: &RecorderOptions,
    ) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("physcell {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            .chunk_size(Some(options.chunk_bytes))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| mcap_error(path, e))?;
        let mut recorder = Recorder {
            path: path.to_path_buf(),
            writer,
            channels: HashMap::new(),
            sequences: HashMap::new(),
            buffer: Vec::new(),
            stats: RecordStats::default(),
        };
        recorder.write_json(
            topic::SESSION,
            "physcell.Session",
            session.start_unix_ns,
            session,
        )?;
        Ok(recorder)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What was written so far.
    pub fn stats(&self) -> RecordStats {
        self.stats
    }

    fn channel(
        &mut self,
        topic: &str,
        schema: (&str, &str, &[u8]),
        encoding: &str,
    ) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let (name, schema_encoding, data) = schema;
        let path = self.path.clone();
        let schema_id = self
            .writer
            .add_schema(name, schema_encoding, data)
            .map_err(|e| mcap_error(&path, e))?;
        let id = self
            .writer
            .add_channel(schema_id, topic, encoding, &Default::default())
            .map_err(|e| mcap_error(&path, e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write_message(&mut self, channel: u16, unix_ns: u64) -> Result<(), RecordError> {
        let sequence = self.sequences.entry(channel).or_insert(0);
        *sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *sequence,
            log_time: unix_ns,
            publish_time: unix_ns,
        };
        self.writer
            .write_to_known_channel(&header, &self.buffer)
            .map_err(|e| mcap_error(&self.path, e))?;
        self.stats.messages += 1;
        Ok(())
    }

    /// Writes a Foxglove message on `topic`.
    fn write_foxglove<T: Encode>(
        &mut self,
        topic: &str,
        unix_ns: u64,
        message: &T,
    ) -> Result<(), RecordError> {
        let schema = T::get_schema().expect("Foxglove messages have schemas");
        let channel = self.channel(
            topic,
            (&schema.name, &schema.encoding, &schema.data),
            &T::get_message_encoding(),
        )?;
        self.buffer.clear();
        message
            .encode(&mut self.buffer)
            .map_err(|e| mcap_error(&self.path, e))?;
        self.write_message(channel, unix_ns)
    }

    /// Writes a JSON message on `topic` with a JSON schema titled `schema_name`.
    fn write_json<T: Serialize>(
        &mut self,
        topic: &str,
        schema_name: &str,
        unix_ns: u64,
        message: &T,
    ) -> Result<(), RecordError> {
        let schema = format!(r#"{{"title":"{schema_name}","type":"object"}}"#);
        let channel = self.channel(
            topic,
            (schema_name, "jsonschema", schema.as_bytes()),
            "json",
        )?;
        self.buffer.clear();
        serde_json::to_writer(&mut self.buffer, message).map_err(|e| mcap_error(&self.path, e))?;
        self.write_message(channel, unix_ns)
    }

    /// Records a frame of camera `camera`: colour, depth, calibration, its pose on `/tf`
    /// and what replay needs on `/camera/<id>/frame`.
    ///
    /// # Errors
    /// Writing failed.
    pub fn frame(
        &mut self,
        camera: &str,
        unix_ns: u64,
        frame: &RgbdFrame,
    ) -> Result<(), RecordError> {
        let k = &frame.intrinsics;
        let optical = camera_frame(camera);
        let rgb = rgb_image(unix_ns, &optical, frame);
        self.write_foxglove(&topic::camera(camera, "rgb"), unix_ns, &rgb)?;
        let depth = depth_image(unix_ns, &optical, frame, |d| d);
        self.write_foxglove(&topic::camera(camera, "depth"), unix_ns, &depth)?;
        let calibration = camera_calibration(unix_ns, &optical, k);
        self.write_foxglove(&topic::camera(camera, "calibration"), unix_ns, &calibration)?;
        let tf = FrameTransforms {
            transforms: vec![frame_transform(
                unix_ns,
                WORLD_FRAME,
                &optical,
                &frame.camera_pose,
            )],
        };
        self.write_foxglove(topic::TF, unix_ns, &tf)?;
        let record = FrameRecord {
            frame_id: frame.frame_id,
            capture_ns: frame.timestamp_ns,
            camera_pose: PoseRecord::from(&frame.camera_pose),
            depth_scale_mm: k.depth_scale,
        };
        self.write_json(
            &topic::camera(camera, "frame"),
            "physcell.Frame",
            unix_ns,
            &record,
        )?;
        self.stats.frames += 1;
        Ok(())
    }

    /// Records the arm: its joints on `/joint_states` and its links' tree on `/tf`
    /// (`(parent, child, T_parent_child)`: the URDF's joints at their positions, the root's
    /// parent the world).
    ///
    /// # Errors
    /// Writing failed.
    pub fn joint_states(
        &mut self,
        unix_ns: u64,
        states: &JointStatesRecord,
        tree: &[(String, String, Isometry3<f64>)],
    ) -> Result<(), RecordError> {
        self.write_json(topic::JOINT_STATES, "physcell.JointStates", unix_ns, states)?;
        let tf = FrameTransforms {
            transforms: link_transforms(unix_ns, tree),
        };
        self.write_foxglove(topic::TF, unix_ns, &tf)?;
        self.stats.joint_states += 1;
        Ok(())
    }

    /// Records the robot's URDF on `/robot_description` (`{"data": URDF}`, the shape of ROS's
    /// `std_msgs/msg/String`, which Foxglove's 3D panel draws the arm from).
    ///
    /// # Errors
    /// Writing failed.
    pub fn robot_description(&mut self, unix_ns: u64, urdf: &str) -> Result<(), RecordError> {
        self.write_json(
            topic::ROBOT_DESCRIPTION,
            "std_msgs/msg/String",
            unix_ns,
            &serde_json::json!({ "data": urdf }),
        )
    }

    /// Records a pick's answer on `/physcell/pick` (the daemon's reply document, so that a
    /// recording says what its client was told).
    ///
    /// # Errors
    /// Writing failed.
    pub fn pick(&mut self, unix_ns: u64, pick: &serde_json::Value) -> Result<(), RecordError> {
        self.write_json(topic::PICK, "physcell.Pick", unix_ns, pick)
    }

    /// Records a scene estimate: `/poses`, the objects on `/tf` and `/scene` (with `mesh` of
    /// each object id), and the detections on the camera image.
    ///
    /// # Errors
    /// Writing failed.
    pub fn estimate<'m>(
        &mut self,
        unix_ns: u64,
        estimate: &EstimateRecord,
        mesh: impl Fn(u32) -> Option<&'m Mesh>,
    ) -> Result<(), RecordError> {
        self.write_json(topic::POSES, "physcell.PoseEstimates", unix_ns, estimate)?;
        let (tf, update, annotations) = estimate_messages(unix_ns, estimate, mesh);
        self.write_foxglove(topic::TF, unix_ns, &tf)?;
        self.write_foxglove(topic::SCENE, unix_ns, &update)?;
        self.write_foxglove(
            &topic::camera(&estimate.camera, "detections"),
            unix_ns,
            &annotations,
        )?;
        self.stats.estimates += 1;
        Ok(())
    }

    /// Writes the summary and closes the file.
    ///
    /// # Errors
    /// Writing failed.
    pub fn finish(mut self) -> Result<RecordStats, RecordError> {
        self.writer
            .finish()
            .map_err(|e| mcap_error(&self.path, e))?;
        Ok(self.stats)
    }
}

/// A scene estimate's Foxglove messages: the objects' frames on `/tf`, their meshes (`mesh`
/// of each object id) at the estimated poses, and the detections on the image.
pub(crate) fn estimate_messages<'m>(
    unix_ns: u64,
    estimate: &EstimateRecord,
    mesh: impl Fn(u32) -> Option<&'m Mesh>,
) -> (FrameTransforms, SceneUpdate, ImageAnnotations) {
    let poses: Vec<(String, Isometry3<f64>, u32)> = estimate
        .objects
        .iter()
        .map(|o| {
            (
                object_frame(o.object_id, o.instance),
                o.world.to_isometry(),
                o.object_id,
            )
        })
        .collect();
    let tf = FrameTransforms {
        transforms: poses
            .iter()
            .map(|(name, pose, _)| frame_transform(unix_ns, WORLD_FRAME, name, pose))
            .collect(),
    };
    let update = SceneUpdate {
        deletions: Vec::new(),
        entities: poses
            .iter()
            .filter_map(|(name, pose, id)| Some(scene_entity(unix_ns, name, pose, mesh(*id)?)))
            .collect(),
    };
    (tf, update, detection_annotations(unix_ns, estimate))
}

/// `frame`'s colour as an `rgb8` image of frame `frame_id`.
pub(crate) fn rgb_image(unix_ns: u64, frame_id: &str, frame: &RgbdFrame) -> RawImage {
    let k = &frame.intrinsics;
    RawImage {
        timestamp: timestamp(unix_ns),
        frame_id: frame_id.to_owned(),
        width: k.width,
        height: k.height,
        encoding: "rgb8".into(),
        step: k.width * 3,
        data: Bytes::copy_from_slice(&frame.rgb),
    }
}

/// `frame`'s depth as a `16UC1` image of frame `frame_id`, each value mapped by `unit` from
/// the camera's units (the recording keeps them, for replay; the live view gives
/// millimetres).
pub(crate) fn depth_image(
    unix_ns: u64,
    frame_id: &str,
    frame: &RgbdFrame,
    unit: impl Fn(u16) -> u16,
) -> RawImage {
    let k = &frame.intrinsics;
    RawImage {
        timestamp: timestamp(unix_ns),
        frame_id: frame_id.to_owned(),
        width: k.width,
        height: k.height,
        encoding: "16UC1".into(),
        step: k.width * 2,
        data: frame
            .depth
            .iter()
            .flat_map(|&d| unit(d).to_le_bytes())
            .collect(),
    }
}

/// A links' tree `(parent, child, T_parent_child)` as `/tf` transforms.
pub(crate) fn link_transforms(
    unix_ns: u64,
    tree: &[(String, String, Isometry3<f64>)],
) -> Vec<FrameTransform> {
    tree.iter()
        .map(|(parent, child, pose)| frame_transform(unix_ns, parent, child, pose))
        .collect()
}

/// `k` as Foxglove's camera calibration of frame `frame_id`.
pub(crate) fn camera_calibration(
    unix_ns: u64,
    frame_id: &str,
    k: &crate::config::CameraIntrinsics,
) -> CameraCalibration {
    CameraCalibration {
        timestamp: timestamp(unix_ns),
        frame_id: frame_id.to_owned(),
        width: k.width,
        height: k.height,
        distortion_model: "plumb_bob".into(),
        d: k.distortion.coefficients.to_vec(),
        k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

/// The mesh as a triangle list at `pose` in the world frame, coloured by its base colour.
fn scene_entity(unix_ns: u64, id: &str, pose: &Isometry3<f64>, mesh: &Mesh) -> SceneEntity {
    let (position, orientation) = foxglove_pose(pose);
    let [r, g, b] = mesh.base_color.map(|c| f64::from(c) / 255.0);
    SceneEntity {
        timestamp: timestamp(unix_ns),
        frame_id: WORLD_FRAME.into(),
        id: id.into(),
        triangles: vec![TriangleListPrimitive {
            pose: Some(Pose {
                position: Some(position),
                orientation: Some(orientation),
            }),
            points: mesh
                .positions
                .iter()
                .map(|p| Point3 {
                    x: f64::from(p[0]),
                    y: f64::from(p[1]),
                    z: f64::from(p[2]),
                })
                .collect(),
            color: Some(Color { r, g, b, a: 0.8 }),
            colors: Vec::new(),
            indices: mesh.triangles.iter().flatten().copied().collect(),
        }],
        ..SceneEntity::default()
    }
}

/// Each detection's box as a closed outline with its object id and score.
fn detection_annotations(unix_ns: u64, estimate: &EstimateRecord) -> ImageAnnotations {
    let green = Color {
        r: 0.1,
        g: 0.9,
        b: 0.2,
        a: 1.0,
    };
    let mut annotations = ImageAnnotations {
        timestamp: timestamp(unix_ns),
        ..ImageAnnotations::default()
    };
    for d in &estimate.detections {
        let [x, y, w, h] = d.bbox.map(f64::from);
        annotations.points.push(PointsAnnotation {
            timestamp: timestamp(unix_ns),
            r#type: foxglove::messages::points_annotation::Type::LineLoop as i32,
            points: [(x, y), (x + w, y), (x + w, y + h), (x, y + h)]
                .map(|(x, y)| Point2 { x, y })
                .to_vec(),
            outline_color: Some(green),
            thickness: 2.0,
            ..PointsAnnotation::default()
        });
        annotations.texts.push(TextAnnotation {
            timestamp: timestamp(unix_ns),
            position: Some(Point2 { x, y: y - 4.0 }),
            text: format!("obj {} ({:.2})", d.object_id, d.score),
            font_size: 14.0,
            text_color: Some(green),
            ..TextAnnotation::default()
        });
    }
    annotations
}

fn mcap_error(path: &Path, e: impl std::fmt::Display) -> RecordError {
    RecordError::Mcap {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}
