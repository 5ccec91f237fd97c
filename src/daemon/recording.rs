//! A recording in progress: a bounded queue into a thread that owns the MCAP writer.
//!
//! Producers never wait: when the queue is full the item is dropped and counted, so a slow
//! disk shows up as dropped frames in the status and the summary, never as a stalled camera
//! or control loop.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Instant;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::{DaemonError, Shared, lock};
use crate::camera::RgbdFrame;
use crate::geometry::Mesh;
use crate::ipc::frames::unix_ns;
use crate::record::writer::RecordStats;
use crate::record::{
    EstimateRecord, ImageStorage, JointStatesRecord, Profile, RecordError, Recorder,
    RecorderOptions, SessionInfo,
};

/// Items queued: about 2 s of 30 Hz frames, with joint states and estimates between them.
const QUEUE: usize = 256;

/// What the recording thread writes (and the live view shows).
#[derive(Clone)]
pub enum RecordItem {
    /// A captured frame and when (ns since the Unix epoch).
    Frame(u64, Arc<RgbdFrame>),
    /// Joint states and the links' tree: `(parent, child, T_parent_child)`.
    Joints(
        u64,
        JointStatesRecord,
        Vec<(String, String, Isometry3<f64>)>,
    ),
    /// A scene estimate.
    Estimate(u64, EstimateRecord),
    /// A pick's answer.
    Pick(u64, serde_json::Value),
}

#[derive(Default)]
struct Dropped {
    frames: AtomicU64,
    other: AtomicU64,
}

/// A recording being written.
pub struct ActiveRecording {
    path: PathBuf,
    sender: SyncSender<RecordItem>,
    thread: JoinHandle<Result<RecordStats, RecordError>>,
    dropped: Arc<Dropped>,
    queued_frames: AtomicU64,
    started: Instant,
}

/// What a finished recording reports.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingSummary {
    /// The file.
    pub path: PathBuf,
    /// What was written.
    pub stats: RecordStats,
    /// Frames offered but not queued (the writer fell behind).
    pub dropped_frames: u64,
    /// Other items not queued.
    pub dropped_other: u64,
    /// Seconds recorded.
    pub seconds: f64,
    /// File size, bytes.
    pub bytes: u64,
}

impl ActiveRecording {
    /// Creates `path` and starts the writer thread; `meshes` are drawn at estimated poses.
    ///
    /// # Errors
    /// The file cannot be created.
    pub fn start(
        path: &Path,
        session: &SessionInfo,
        meshes: BTreeMap<u32, Arc<Mesh>>,
        robot_description: &str,
        options: &RecorderOptions,
    ) -> Result<Self, DaemonError> {
        Self::start_with_queue(path, session, meshes, robot_description, options, QUEUE)
    }

    /// [`ActiveRecording::start`] with a queue of `queue` items (at least 1) instead of the
    /// daemon's ~2 s: a short queue shows what a writer that falls behind does.
    ///
    /// # Errors
    /// The file cannot be created.
    pub fn start_with_queue(
        path: &Path,
        session: &SessionInfo,
        meshes: BTreeMap<u32, Arc<Mesh>>,
        robot_description: &str,
        options: &RecorderOptions,
        queue: usize,
    ) -> Result<Self, DaemonError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| DaemonError::Io {
                path: dir.display().to_string(),
                source,
            })?;
        }
        let mut recorder = Recorder::create(path, session, options)?;
        if !robot_description.is_empty() {
            recorder.robot_description(unix_ns(), robot_description)?;
        }
        let camera = session.cameras.first().cloned().unwrap_or_default();
        let (sender, receiver) = sync_channel::<RecordItem>(queue.max(1));
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                for item in receiver {
                    match item {
                        RecordItem::Frame(t, frame) => recorder.frame(&camera, t, &frame)?,
                        RecordItem::Joints(t, joints, links) => {
                            recorder.joint_states(t, &joints, &links)?
                        }
                        RecordItem::Estimate(t, estimate) => {
                            recorder
                                .estimate(t, &estimate, |id| meshes.get(&id).map(|m| m.as_ref()))?
                        }
                        RecordItem::Pick(t, pick) => recorder.pick(t, &pick)?,
                    }
                }
                recorder.finish()
            })
            .map_err(|e| DaemonError::Backend(format!("recorder thread: {e}")))?;
        Ok(ActiveRecording {
            path: path.to_path_buf(),
            sender,
            thread,
            dropped: Arc::default(),
            queued_frames: AtomicU64::new(0),
            started: Instant::now(),
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Queues `item`, or drops and counts it when the writer is behind (or failed).
    pub fn offer(&self, item: RecordItem) {
        let is_frame = matches!(item, RecordItem::Frame(..));
        match self.sender.try_send(item) {
            Ok(()) => {
                if is_frame {
                    self.queued_frames.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                let counter = if is_frame {
                    &self.dropped.frames
                } else {
                    &self.dropped.other
                };
                counter.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Where the recording stands, for the status.
    pub fn progress(&self) -> Value {
        json!({
            "path": self.path.display().to_string(),
            "seconds": self.started.elapsed().as_secs_f64(),
            "frames_queued": self.queued_frames.load(Ordering::Relaxed),
            "dropped_frames": self.dropped.frames.load(Ordering::Relaxed),
            "dropped_other": self.dropped.other.load(Ordering::Relaxed),
            "writer_running": !self.thread.is_finished(),
        })
    }

    /// Writes what is queued, finishes the file and reports.
    ///
    /// # Errors
    /// The writer failed (what it wrote up to then stays readable).
    pub fn stop(self) -> Result<RecordingSummary, DaemonError> {
        let seconds = self.started.elapsed().as_secs_f64();
        drop(self.sender);
        let stats = self
            .thread
            .join()
            .map_err(|_| DaemonError::Backend("the recorder thread panicked".into()))??;
        let bytes = std::fs::metadata(&self.path).map_or(0, |m| m.len());
        Ok(RecordingSummary {
            path: self.path,
            stats,
            dropped_frames: self.dropped.frames.load(Ordering::Relaxed),
            dropped_other: self.dropped.other.load(Ordering::Relaxed),
            seconds,
            bytes,
        })
    }
}

/// What a `record start` request asks for (its text: a path, or this as JSON); what it
/// leaves out comes from the cell's `[daemon]` section.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordRequest {
    /// The file; default a time-stamped one in the recordings folder.
    pub path: Option<PathBuf>,
    /// `physcell` or `ros2`.
    pub profile: Option<Profile>,
    /// `raw`, `png` or `jpeg`.
    pub images: Option<ImageStorage>,
}

impl RecordRequest {
    /// Reads a request's text.
    ///
    /// # Errors
    /// JSON that is not a request.
    pub fn parse(text: Option<&str>) -> Result<Self, DaemonError> {
        match text {
            None => Ok(RecordRequest::default()),
            Some(json) if json.trim_start().starts_with('{') => serde_json::from_str(json)
                .map_err(|e| DaemonError::Refused(format!("record request: {e}"))),
            Some(path) => Ok(RecordRequest {
                path: Some(path.into()),
                ..RecordRequest::default()
            }),
        }
    }
}

/// Starts the daemon's recording as `request` asks (see [`RecordRequest`]).
pub fn start_recording(shared: &Shared, request: RecordRequest) -> Result<Value, DaemonError> {
    let mut slot = lock(&shared.recording);
    if let Some(r) = slot.as_ref() {
        return Err(DaemonError::Refused(format!(
            "already recording to {}",
            r.path().display()
        )));
    }
    let now = unix_ns();
    let path = request.path.unwrap_or_else(|| {
        shared.recordings_dir.join(format!(
            "{}-{}.mcap",
            shared.cell.config.name,
            crate::stamp::utc_stamp(now / 1_000_000_000)
        ))
    });
    let path = std::path::absolute(&path).unwrap_or(path);
    let mut session = shared.session.clone();
    session.start_unix_ns = now;
    let daemon = &shared.cell.config.daemon;
    let options = RecorderOptions {
        profile: request.profile.unwrap_or(daemon.recording_profile),
        images: request.images.unwrap_or(daemon.recording_images),
        jpeg_quality: daemon.recording_jpeg_quality,
        ..RecorderOptions::default()
    };
    let recording = ActiveRecording::start(
        &path,
        &session,
        shared.meshes.clone(),
        &shared.robot_description,
        &options,
    )?;
    tracing::info!(
        path = %path.display(),
        profile = options.profile.name(),
        images = options.images.name(),
        "recording started"
    );
    *slot = Some(recording);
    Ok(json!({
        "path": path.display().to_string(),
        "profile": options.profile,
        "images": options.images,
    }))
}

/// Finishes the daemon's recording in progress.
pub fn stop_recording(shared: &Shared) -> Result<Value, DaemonError> {
    let recording = lock(&shared.recording)
        .take()
        .ok_or_else(|| DaemonError::Refused("nothing is being recorded".into()))?;
    let summary = recording.stop()?;
    tracing::info!(
        path = %summary.path.display(),
        frames = summary.stats.frames,
        dropped = summary.dropped_frames,
        "recording finished"
    );
    serde_json::to_value(&summary).map_err(|e| DaemonError::Backend(e.to_string()))
}
