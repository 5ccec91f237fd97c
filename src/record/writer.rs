//! Writing a session to MCAP (see the module table in [`super`] for the topics).

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::Encode;
use foxglove::bytes::Bytes;
use foxglove::messages::{
    CameraCalibration, Color, CompressedImage, FrameTransform, FrameTransforms, ImageAnnotations,
    Point2, Point3, PointsAnnotation, Pose, Quaternion, RawImage, SceneEntity, SceneUpdate,
    TextAnnotation, Timestamp, TriangleListPrimitive, Vector3,
};
use nalgebra::Isometry3;
use serde::Serialize;

use super::ImageStorage;
use super::images::{self, RawPixels};
use super::{
    EstimateRecord, FrameRecord, JointStatesRecord, PoseRecord, Profile, RecordError, SessionInfo,
    ros2, topic,
};
use crate::camera::RgbdFrame;
use crate::geometry::Mesh;
use crate::geometry::mesh_ops::MeshOps;

/// How the file is written.
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderOptions {
    /// Uncompressed bytes per chunk: what a crash can lose at most. Default 4 MiB (a couple
    /// of 640×480 frames).
    pub chunk_bytes: u64,
    /// zstd level. Default 1: 30 Hz RGB-D is ~45 MB/s, and level 1 keeps up on one core.
    pub zstd_level: u32,
    /// How messages are encoded.
    pub profile: Profile,
    /// How images are stored.
    pub images: ImageStorage,
    /// JPEG quality (1–100) of `jpeg` images.
    pub jpeg_quality: u8,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            chunk_bytes: 4 << 20,
            zstd_level: 1,
            profile: Profile::Physcell,
            images: ImageStorage::Raw,
            jpeg_quality: 85,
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

/// A `/tf` transform: `(parent, child, T_parent_child)`.
pub type Transform = (String, String, Isometry3<f64>);

/// The latest estimate's objects on `/tf`, as ROS hangs detections: each object's frame under
/// the camera that saw it (camera → object), re-published with every frame of that camera
/// so that the object stays where it was estimated while the camera moves on.
#[derive(Debug, Default)]
pub struct ObjectFrames {
    /// `T_world_camera` of each camera's latest frame.
    cameras: HashMap<String, Isometry3<f64>>,
    /// The latest estimate's objects: camera id, frame, `T_world_object`.
    objects: Vec<(String, String, Isometry3<f64>)>,
}

impl ObjectFrames {
    /// A frame of `camera` at `T_world_camera` `pose`: its objects' transforms from there.
    pub fn camera_moved(&mut self, camera: &str, pose: Isometry3<f64>) -> Vec<Transform> {
        self.cameras.insert(camera.to_owned(), pose);
        self.objects
            .iter()
            .filter(|(c, _, _)| c == camera)
            .map(|(_, object, world)| {
                (camera_frame(camera), object.clone(), pose.inverse() * world)
            })
            .collect()
    }

    /// A new estimate replaces the objects: their transforms from their camera's latest
    /// frame (the estimate's own `T_camera_object` before any frame).
    pub fn estimated(&mut self, estimate: &EstimateRecord) -> Vec<Transform> {
        let camera = &estimate.camera;
        let at = self.cameras.get(camera).copied();
        self.objects = estimate
            .objects
            .iter()
            .map(|o| {
                let frame = object_frame(o.object_id, o.instance);
                (camera.clone(), frame, o.world.to_isometry())
            })
            .collect();
        estimate
            .objects
            .iter()
            .zip(&self.objects)
            .map(|(o, (_, frame, world))| {
                let t = at.map_or_else(|| o.camera.to_isometry(), |c| c.inverse() * world);
                (camera_frame(camera), frame.clone(), t)
            })
            .collect()
    }
}

/// Writes one recording.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    options: RecorderOptions,
    object_frames: ObjectFrames,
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

/// A channel's schema: name, encoding and text.
type Schema = (String, &'static str, Vec<u8>);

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
            .profile(options.profile.name())
            .library(format!("physcell {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            .chunk_size(Some(options.chunk_bytes))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| mcap_error(path, e))?;
        let mut recorder = Recorder {
            path: path.to_path_buf(),
            writer,
            options: options.clone(),
            object_frames: ObjectFrames::default(),
            channels: HashMap::new(),
            sequences: HashMap::new(),
            buffer: Vec::new(),
            stats: RecordStats::default(),
        };
        recorder.write_document(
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

    /// The channel of `topic`, added with `schema()` and `encoding` the first time.
    fn channel(
        &mut self,
        topic: &str,
        schema: impl FnOnce() -> Schema,
        encoding: &str,
    ) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let (name, schema_encoding, data) = schema();
        let path = self.path.clone();
        let schema_id = self
            .writer
            .add_schema(&name, schema_encoding, &data)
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
        let channel = self.channel(
            topic,
            || {
                let schema = T::get_schema().expect("Foxglove messages have schemas");
                (schema.name, "protobuf", schema.data.into_owned())
            },
            &T::get_message_encoding(),
        )?;
        self.buffer.clear();
        message
            .encode(&mut self.buffer)
            .map_err(|e| mcap_error(&self.path, e))?;
        self.write_message(channel, unix_ns)
    }

    /// Writes a ROS 2 message (`bytes`, CDR) of type `ty` on `topic`.
    fn write_ros2(
        &mut self,
        topic: &str,
        ty: fn() -> ros2::Ros2Type,
        unix_ns: u64,
        bytes: Vec<u8>,
    ) -> Result<(), RecordError> {
        let channel = self.channel(
            topic,
            || {
                let t = ty();
                (t.name.to_string(), "ros2msg", t.definition.into_bytes())
            },
            "cdr",
        )?;
        self.buffer = bytes;
        self.write_message(channel, unix_ns)
    }

    /// Writes one of physcell's own records on `topic`: JSON with a JSON schema titled
    /// `schema_name`, or in the `ros2` profile that JSON as a `std_msgs/msg/String`.
    fn write_document<T: Serialize>(
        &mut self,
        topic: &str,
        schema_name: &str,
        unix_ns: u64,
        message: &T,
    ) -> Result<(), RecordError> {
        let json = serde_json::to_string(message).map_err(|e| mcap_error(&self.path, e))?;
        if self.options.profile == Profile::Ros2 {
            return self.write_ros2(topic, ros2::string_type, unix_ns, ros2::string(&json));
        }
        let channel = self.channel(
            topic,
            || {
                let schema = format!(r#"{{"title":"{schema_name}","type":"object"}}"#);
                (schema_name.to_string(), "jsonschema", schema.into_bytes())
            },
            "json",
        )?;
        self.buffer = json.into_bytes();
        self.write_message(channel, unix_ns)
    }

    /// Writes an uncompressed image on `topic`.
    fn write_image(
        &mut self,
        topic: &str,
        unix_ns: u64,
        frame_id: &str,
        pixels: RawPixels<'_>,
    ) -> Result<(), RecordError> {
        match self.options.profile {
            Profile::Physcell => {
                self.write_foxglove(topic, unix_ns, &foxglove_image(unix_ns, frame_id, pixels))
            }
            Profile::Ros2 => {
                let bytes = ros2::image(unix_ns, frame_id, &pixels);
                self.write_ros2(topic, ros2::image_type, unix_ns, bytes)
            }
        }
    }

    /// Writes a compressed image (`format`: `png`, `jpeg`) on `topic`.
    fn write_compressed(
        &mut self,
        topic: &str,
        unix_ns: u64,
        frame_id: &str,
        (format, data): (&str, Vec<u8>),
    ) -> Result<(), RecordError> {
        match self.options.profile {
            Profile::Physcell => {
                let image = compressed_image(unix_ns, frame_id, format, data);
                self.write_foxglove(topic, unix_ns, &image)
            }
            Profile::Ros2 => {
                let bytes = ros2::compressed_image(unix_ns, frame_id, format, &data);
                self.write_ros2(topic, ros2::compressed_image_type, unix_ns, bytes)
            }
        }
    }

    /// Writes transforms on `/tf`.
    fn write_tf(&mut self, unix_ns: u64, transforms: &[Transform]) -> Result<(), RecordError> {
        match self.options.profile {
            Profile::Physcell => {
                let tf = FrameTransforms {
                    transforms: foxglove_transforms(unix_ns, transforms),
                };
                self.write_foxglove(topic::TF, unix_ns, &tf)
            }
            Profile::Ros2 => {
                let bytes = ros2::tf_message(unix_ns, transforms);
                self.write_ros2(topic::TF, ros2::tf_message_type, unix_ns, bytes)
            }
        }
    }

    /// Records a frame of camera `camera`: colour, depth, calibration, its pose on `/tf`
    /// and what replay needs on `/camera/<id>/frame`.
    ///
    /// # Errors
    /// Writing or compressing failed.
    pub fn frame(
        &mut self,
        camera: &str,
        unix_ns: u64,
        frame: &RgbdFrame,
    ) -> Result<(), RecordError> {
        let k = &frame.intrinsics;
        let optical = camera_frame(camera);
        let (rgb, depth) = (topic::camera(camera, "rgb"), topic::camera(camera, "depth"));
        match self.options.images {
            ImageStorage::Raw => {
                self.write_image(&rgb, unix_ns, &optical, images::colour_raw(frame))?;
                self.write_image(&depth, unix_ns, &optical, images::depth_raw(frame))?;
            }
            storage => {
                let compress_error = |reason| mcap_error(&self.path, reason);
                let colour = images::colour_compressed(frame, storage, self.options.jpeg_quality)
                    .map_err(compress_error)?;
                let depth_png = images::depth_png(frame).map_err(compress_error)?;
                self.write_compressed(&format!("{rgb}/compressed"), unix_ns, &optical, colour)?;
                let depth_topic = format!("{depth}/compressed");
                self.write_compressed(&depth_topic, unix_ns, &optical, ("png", depth_png))?;
            }
        }
        let calibration_topic = topic::camera(camera, "calibration");
        match self.options.profile {
            Profile::Physcell => {
                let calibration = camera_calibration(unix_ns, &optical, k);
                self.write_foxglove(&calibration_topic, unix_ns, &calibration)?;
            }
            Profile::Ros2 => {
                let info = ros2::camera_info(unix_ns, &optical, k);
                self.write_ros2(&calibration_topic, ros2::camera_info_type, unix_ns, info)?;
            }
        }
        let mut tf = vec![(WORLD_FRAME.to_owned(), optical, frame.camera_pose)];
        tf.extend(self.object_frames.camera_moved(camera, frame.camera_pose));
        self.write_tf(unix_ns, &tf)?;
        let record = FrameRecord {
            frame_id: frame.frame_id,
            capture_ns: frame.timestamp_ns,
            camera_pose: PoseRecord::from(&frame.camera_pose),
            depth_scale_mm: k.depth_scale,
            depth_in_ros_units: true,
        };
        self.write_document(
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
        tree: &[Transform],
    ) -> Result<(), RecordError> {
        match self.options.profile {
            Profile::Physcell => {
                self.write_document(topic::JOINT_STATES, "physcell.JointStates", unix_ns, states)?
            }
            Profile::Ros2 => {
                let mut names = states.names.clone();
                names.push("gripper_width".into());
                let mut positions = states.positions.clone();
                positions.push(states.gripper_width);
                let mut velocities = states.velocities.clone();
                velocities.push(0.0);
                let bytes = ros2::joint_state(unix_ns, &names, &positions, &velocities);
                self.write_ros2(topic::JOINT_STATES, ros2::joint_state_type, unix_ns, bytes)?
            }
        }
        self.write_tf(unix_ns, tree)?;
        self.stats.joint_states += 1;
        Ok(())
    }

    /// Records the robot's URDF on `/robot_description` (ROS's `std_msgs/msg/String`, as
    /// JSON `{"data": URDF}` in the `physcell` profile), which Foxglove's 3D panel draws the
    /// arm from.
    ///
    /// # Errors
    /// Writing failed.
    pub fn robot_description(&mut self, unix_ns: u64, urdf: &str) -> Result<(), RecordError> {
        match self.options.profile {
            Profile::Physcell => self.write_document(
                topic::ROBOT_DESCRIPTION,
                "std_msgs/msg/String",
                unix_ns,
                &serde_json::json!({ "data": urdf }),
            ),
            Profile::Ros2 => {
                let bytes = ros2::string(urdf);
                self.write_ros2(topic::ROBOT_DESCRIPTION, ros2::string_type, unix_ns, bytes)
            }
        }
    }

    /// Records a pick's answer on `/physcell/pick` (the daemon's reply document, so that a
    /// recording says what its client was told).
    ///
    /// # Errors
    /// Writing failed.
    pub fn pick(&mut self, unix_ns: u64, pick: &serde_json::Value) -> Result<(), RecordError> {
        self.write_document(topic::PICK, "physcell.Pick", unix_ns, pick)
    }

    /// Records a scene estimate: the record, the objects on `/tf` (camera → object, see
    /// [`ObjectFrames`]), and (`physcell`) their
    /// meshes on `/scene` (`mesh` of each object id) and the detections on the camera image,
    /// or (`ros2`) a pose array and 3D detections with the meshes' boxes.
    ///
    /// # Errors
    /// Writing failed.
    pub fn estimate<'m>(
        &mut self,
        unix_ns: u64,
        estimate: &EstimateRecord,
        mesh: impl Fn(u32) -> Option<&'m Mesh>,
    ) -> Result<(), RecordError> {
        let tf = self.object_frames.estimated(estimate);
        match self.options.profile {
            Profile::Physcell => {
                self.write_document(topic::POSES, "physcell.PoseEstimates", unix_ns, estimate)?;
                self.write_tf(unix_ns, &tf)?;
                let (update, annotations) = estimate_messages(unix_ns, estimate, mesh);
                self.write_foxglove(topic::SCENE, unix_ns, &update)?;
                self.write_foxglove(
                    &topic::camera(&estimate.camera, "detections"),
                    unix_ns,
                    &annotations,
                )?;
            }
            Profile::Ros2 => {
                self.write_document(
                    topic::ESTIMATES,
                    "physcell.PoseEstimates",
                    unix_ns,
                    estimate,
                )?;
                let objects: Vec<(String, Isometry3<f64>)> = estimate
                    .objects
                    .iter()
                    .map(|o| (object_frame(o.object_id, o.instance), o.world.to_isometry()))
                    .collect();
                self.write_tf(unix_ns, &tf)?;
                let poses: Vec<Isometry3<f64>> = objects.iter().map(|(_, p)| *p).collect();
                let bytes = ros2::pose_array(unix_ns, WORLD_FRAME, &poses);
                self.write_ros2(topic::POSES, ros2::pose_array_type, unix_ns, bytes)?;
                let detections: Vec<ros2::Detection3D> = estimate
                    .objects
                    .iter()
                    .zip(objects)
                    .map(|(o, (id, pose))| {
                        let bounds = mesh(o.object_id).and_then(|m| m.bounds());
                        let (center, size) = bounds
                            .map_or((nalgebra::Vector3::zeros(), [0.0; 3]), |b| {
                                (b.center().coords, b.extents().into())
                            });
                        ros2::Detection3D {
                            class_id: o.name.clone(),
                            score: o.score,
                            pose,
                            box_center: pose * nalgebra::Translation3::from(center),
                            size,
                            id,
                        }
                    })
                    .collect();
                let bytes = ros2::detection_3d_array(unix_ns, WORLD_FRAME, &detections);
                self.write_ros2(
                    topic::OBJECTS,
                    ros2::detection_3d_array_type,
                    unix_ns,
                    bytes,
                )?;
            }
        }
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

/// A scene estimate's Foxglove messages: the objects' meshes (`mesh` of each object id) at
/// the estimated poses in the world, and the detections on the image.
pub(crate) fn estimate_messages<'m>(
    unix_ns: u64,
    estimate: &EstimateRecord,
    mesh: impl Fn(u32) -> Option<&'m Mesh>,
) -> (SceneUpdate, ImageAnnotations) {
    let update = SceneUpdate {
        deletions: Vec::new(),
        entities: estimate
            .objects
            .iter()
            .filter_map(|o| {
                let name = object_frame(o.object_id, o.instance);
                Some(scene_entity(
                    unix_ns,
                    &name,
                    &o.world.to_isometry(),
                    mesh(o.object_id)?,
                ))
            })
            .collect(),
    };
    (update, detection_annotations(unix_ns, estimate))
}

/// A compressed file (`format`: `png`, `jpeg`) as a Foxglove image of frame `frame_id`.
pub(crate) fn compressed_image(
    unix_ns: u64,
    frame_id: &str,
    format: &str,
    data: Vec<u8>,
) -> CompressedImage {
    CompressedImage {
        timestamp: timestamp(unix_ns),
        frame_id: frame_id.to_owned(),
        data: Bytes::from(data),
        format: format.to_owned(),
    }
}

/// `pixels` as a Foxglove raw image of frame `frame_id`.
pub(crate) fn foxglove_image(unix_ns: u64, frame_id: &str, pixels: RawPixels<'_>) -> RawImage {
    RawImage {
        timestamp: timestamp(unix_ns),
        frame_id: frame_id.to_owned(),
        width: pixels.width,
        height: pixels.height,
        encoding: pixels.encoding.into(),
        step: pixels.step,
        data: Bytes::from(pixels.data.into_owned()),
    }
}

/// `/tf` transforms as Foxglove's.
pub(crate) fn foxglove_transforms(unix_ns: u64, tree: &[Transform]) -> Vec<FrameTransform> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::ObjectPoseRecord;
    use nalgebra::Vector3 as V;

    #[test]
    fn objects_hang_from_the_camera_and_stay_put_in_the_world_as_it_moves() {
        let world_object = Isometry3::new(V::new(0.6, 0.1, 0.02), V::new(0.0, 0.0, 0.7));
        let seen_from = Isometry3::new(V::new(0.5, 0.0, 0.6), V::new(3.0, 0.1, 0.0));
        let estimate = EstimateRecord {
            estimate_id: 1,
            camera: "wrist".into(),
            frame_id: 4,
            seconds: 0.5,
            detections: Vec::new(),
            objects: vec![ObjectPoseRecord {
                object_id: 3,
                name: "box".into(),
                instance: 1,
                score: 0.9,
                detection_score: 0.9,
                confident: true,
                world: PoseRecord::from(&world_object),
                camera: PoseRecord::from(&(seen_from.inverse() * world_object)),
            }],
            dropped: Vec::new(),
            stages: Default::default(),
            budget_cuts: Default::default(),
        };
        let mut frames = ObjectFrames::default();
        // Before any frame: the estimate's own camera → object.
        let first = frames.estimated(&estimate);
        assert_eq!(first[0].0, "camera_wrist");
        assert_eq!(first[0].1, "object_3_1");
        assert!(
            (seen_from * first[0].2)
                .translation
                .vector
                .metric_distance(&world_object.translation.vector)
                < 1e-12
        );
        // The camera moves: the object's frame under it keeps the object where it was.
        let moved = Isometry3::new(V::new(0.2, -0.3, 0.5), V::new(2.5, 0.0, 0.4));
        let after = frames.camera_moved("wrist", moved);
        let world = moved * after[0].2;
        assert!(
            world
                .translation
                .vector
                .metric_distance(&world_object.translation.vector)
                < 1e-12
        );
        assert!(world.rotation.angle_to(&world_object.rotation) < 1e-12);
        assert!(
            frames.camera_moved("other", moved).is_empty(),
            "another camera saw nothing"
        );
        // A later estimate from the moved camera uses its pose.
        let again = frames.estimated(&estimate);
        assert!(
            (moved * again[0].2)
                .translation
                .vector
                .metric_distance(&world_object.translation.vector)
                < 1e-12
        );
    }
}
