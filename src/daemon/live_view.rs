//! The live view: a Foxglove WebSocket server (the `foxglove` crate's, protocol
//! `foxglove.websocket.v1`) serving what a recording holds while the cell runs — colour,
//! depth, camera calibration, the TF tree, the robot description, joint states, detections,
//! estimated objects with their meshes, picks and the daemon's status.
//!
//! Nothing waits for a viewer: the daemon offers each item it would record
//! ([`RecordItem`]) to a small queue that drops when full; one thread turns items into
//! Foxglove messages, and the server — on a runtime of its own, apart from the control
//! plane — keeps a bounded backlog per viewer, dropping a slow viewer's oldest messages. Items
//! are made only while a viewer is connected.
//!
//! ROS conventions: depth is `16UC1` in millimetres (REP 118); `/tf` is the URDF's tree
//! (world → root, each joint's parent → child at the current joint positions, flange →
//! camera by the hand-eye, world → each estimated object), frame ids the URDF's link names.

use std::net::SocketAddr;
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use foxglove::messages::{
    CameraCalibration, CompressedImage, FrameTransforms, ImageAnnotations, RawImage, SceneUpdate,
};
use foxglove::{Channel, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use serde::Serialize;

use super::recording::RecordItem;
use super::{DaemonError, Shared, lock, status};
use crate::record::writer::{
    ObjectFrames, camera_calibration, camera_frame, compressed_image, estimate_messages,
    foxglove_image, foxglove_transforms,
};
use crate::record::{EstimateRecord, ImageStorage, images, topic};

/// Items waiting for the live thread: a few frames' worth. A full queue drops the item.
const QUEUE: usize = 16;

/// Messages a viewer may fall behind by before its oldest are dropped: about a second of
/// this cell's channels, a few tens of megabytes of images at most.
const BACKLOG: usize = 64;

/// How often the robot description and the status are sent again, for viewers that
/// subscribed since (the protocol has no latched topics).
const REPEAT: Duration = Duration::from_secs(1);

/// The daemon's status topic.
pub const STATUS: &str = "/physcell/status";

/// The live view of a running daemon.
pub struct LiveView {
    /// The channels' context: the server holds it weakly, so it lives here.
    _context: Arc<Context>,
    server: WebSocketServerHandle,
    channels: Arc<Channels>,
    sender: SyncSender<RecordItem>,
    receiver: Mutex<Option<Receiver<RecordItem>>>,
    runtime: Option<tokio::runtime::Runtime>,
}

/// The channels viewers subscribe to.
struct Channels {
    rgb: Channel<RawImage>,
    depth: Channel<RawImage>,
    /// JPEG colour and millimetre PNG depth, for viewers on another host (a 640×480 pair is
    /// ~0.26 MB instead of 1.5 MB); encoded only while one is subscribed.
    rgb_compressed: Channel<CompressedImage>,
    depth_compressed: Channel<CompressedImage>,
    calibration: Channel<CameraCalibration>,
    tf: Channel<FrameTransforms>,
    detections: Channel<ImageAnnotations>,
    scene: Channel<SceneUpdate>,
    joint_states: Arc<RawChannel>,
    poses: Arc<RawChannel>,
    pick: Arc<RawChannel>,
    description: Arc<RawChannel>,
    status: Arc<RawChannel>,
}

impl LiveView {
    /// Starts the server on `address` for camera `camera` of cell `cell`.
    ///
    /// # Errors
    /// The runtime or the server does not start (the address is taken, not local, …).
    pub fn start(address: SocketAddr, cell: &str, camera: &str) -> Result<Self, DaemonError> {
        let fail = |e: &dyn std::fmt::Display| {
            DaemonError::Backend(format!("live view on {address}: {e}"))
        };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("live-view")
            .enable_all()
            .build()
            .map_err(|e| fail(&e))?;
        let context = Context::new();
        let json = |topic: &str, schema: &str| {
            let body = format!(r#"{{"title":"{schema}","type":"object"}}"#);
            context
                .channel_builder(topic)
                .message_encoding("json")
                .schema(Schema::new(schema, "jsonschema", body.into_bytes()))
                .build_raw()
                .map_err(|e| fail(&e))
        };
        let typed = |what: &str| context.channel_builder(topic::camera(camera, what));
        let channels = Channels {
            rgb: typed("rgb").build(),
            depth: typed("depth").build(),
            rgb_compressed: typed("rgb/compressed").build(),
            depth_compressed: typed("depth/compressed").build(),
            calibration: typed("calibration").build(),
            detections: typed("detections").build(),
            tf: context.channel_builder(topic::TF).build(),
            scene: context.channel_builder(topic::SCENE).build(),
            joint_states: json(topic::JOINT_STATES, "physcell.JointStates")?,
            poses: json(topic::POSES, "physcell.PoseEstimates")?,
            pick: json(topic::PICK, "physcell.Pick")?,
            // Foxglove's 3D panel reads a URDF from a `std_msgs/String`-shaped message.
            description: json(topic::ROBOT_DESCRIPTION, "std_msgs/msg/String")?,
            status: json(STATUS, "physcell.Status")?,
        };
        let server = WebSocketServer::new()
            .name(format!("physcell {cell}"))
            .bind(address.ip().to_string(), address.port())
            .context(&context)
            .message_backlog_size(BACKLOG)
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|e| fail(&e))?;
        let (sender, receiver) = sync_channel(QUEUE);
        Ok(LiveView {
            _context: context,
            server,
            channels: Arc::new(channels),
            sender,
            receiver: Mutex::new(Some(receiver)),
            runtime: Some(runtime),
        })
    }

    /// Where viewers connect.
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    /// Whether a viewer is connected (the daemon makes items only then).
    pub fn has_viewers(&self) -> bool {
        self.server.client_count() > 0
    }

    /// Viewers connected.
    pub fn viewers(&self) -> usize {
        self.server.client_count()
    }

    /// Queues `item` for the viewers, or drops it when the queue is full.
    pub fn offer(&self, item: &RecordItem) {
        if let Err(TrySendError::Full(_)) = self.sender.try_send(item.clone()) {
            tracing::trace!("live view: queue full, item dropped");
        }
    }
}

impl Drop for LiveView {
    /// The server's runtime goes without waiting: a daemon shutting down does not wait
    /// for its viewers.
    fn drop(&mut self) {
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_background();
        }
    }
}

/// Starts the thread that turns the daemon's items into the live view's messages.
///
/// # Errors
/// The thread cannot be spawned, or it runs already.
pub fn spawn(shared: Arc<Shared>) -> Result<Option<JoinHandle<()>>, DaemonError> {
    let Some(live) = shared.live.as_ref() else {
        return Ok(None);
    };
    let receiver = lock(&live.receiver)
        .take()
        .ok_or_else(|| DaemonError::Backend("the live view's thread runs already".into()))?;
    let channels = live.channels.clone();
    let thread = std::thread::Builder::new()
        .name("live-view".into())
        .spawn(move || {
            let mut publisher = Publisher {
                shared: &shared,
                channels: &channels,
                object_frames: ObjectFrames::default(),
            };
            let mut repeated = Instant::now() - REPEAT;
            while !shared.stop.load(std::sync::atomic::Ordering::Acquire) {
                if repeated.elapsed() >= REPEAT {
                    publisher.repeat();
                    repeated = Instant::now();
                }
                match receiver.recv_timeout(Duration::from_millis(100)) {
                    Ok(item) => publisher.item(item),
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            }
        })
        .map_err(|e| DaemonError::Backend(format!("live-view thread: {e}")))?;
    Ok(Some(thread))
}

/// Logs items to the channels.
struct Publisher<'a> {
    shared: &'a Shared,
    channels: &'a Channels,
    /// The latest estimate's objects, hung from the camera at each frame.
    object_frames: ObjectFrames,
}

#[derive(Serialize)]
struct RosString<'a> {
    data: &'a str,
}

impl Publisher<'_> {
    fn json(channel: &RawChannel, value: &impl Serialize) {
        if channel.has_sinks()
            && let Ok(bytes) = serde_json::to_vec(value)
        {
            channel.log(&bytes);
        }
    }

    /// What a viewer that subscribed since the last time needs at once.
    fn repeat(&mut self) {
        let c = self.channels;
        Self::json(
            &c.description,
            &RosString {
                data: &self.shared.robot_description,
            },
        );
        Self::json(&c.status, &status::status(self.shared));
    }

    fn item(&mut self, item: RecordItem) {
        let c = self.channels;
        let cell = &self.shared.cell;
        match item {
            RecordItem::Frame(t, frame) => {
                let k = &frame.intrinsics;
                let optical = camera_frame(&self.shared.camera_id);
                if c.rgb.has_sinks() {
                    c.rgb
                        .log(&foxglove_image(t, &optical, images::colour_raw(&frame)));
                }
                if c.depth.has_sinks() {
                    let depth = images::depth_millimetres(&frame);
                    c.depth.log(&foxglove_image(t, &optical, depth));
                }
                let quality = cell.config.daemon.recording_jpeg_quality;
                if c.rgb_compressed.has_sinks()
                    && let Ok((format, data)) =
                        images::colour_compressed(&frame, ImageStorage::Jpeg, quality)
                {
                    c.rgb_compressed
                        .log(&compressed_image(t, &optical, format, data));
                }
                if c.depth_compressed.has_sinks()
                    && let Ok(data) = images::depth_png(&frame)
                {
                    c.depth_compressed
                        .log(&compressed_image(t, &optical, "png", data));
                }
                c.calibration.log(&camera_calibration(t, &optical, k));
                // The camera on the flange, as the cell's hand-eye puts it.
                let flange = &cell.robot.links[cell.flange.0 as usize].name;
                let mut tf = vec![(flange.clone(), optical, cell.config.hand_eye)];
                let camera = &self.shared.camera_id;
                tf.extend(self.object_frames.camera_moved(camera, frame.camera_pose));
                c.tf.log(&FrameTransforms {
                    transforms: foxglove_transforms(t, &tf),
                });
            }
            RecordItem::Joints(t, joints, links) => {
                Self::json(&c.joint_states, &joints);
                if c.tf.has_sinks() {
                    c.tf.log(&FrameTransforms {
                        transforms: foxglove_transforms(t, &links),
                    });
                }
            }
            RecordItem::Estimate(t, estimate) => self.estimate(t, &estimate),
            RecordItem::Pick(_, pick) => Self::json(&c.pick, &pick),
        }
    }

    fn estimate(&mut self, t: u64, estimate: &EstimateRecord) {
        let c = self.channels;
        Self::json(&c.poses, estimate);
        let tf = self.object_frames.estimated(estimate);
        c.tf.log(&FrameTransforms {
            transforms: foxglove_transforms(t, &tf),
        });
        let (scene, detections) = estimate_messages(t, estimate, |id| {
            self.shared.meshes.get(&id).map(AsRef::as_ref)
        });
        c.scene.log(&scene);
        c.detections.log(&detections);
    }
}
