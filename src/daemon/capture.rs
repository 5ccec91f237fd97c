//! The capture thread: at the frame rate, the camera renders straight into a loaned
//! shared-memory sample, which is published; while an estimate waits or a recording runs, a
//! copy becomes the latest frame for the daemon's own perception and the recording.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::recording::RecordItem;
use super::{DaemonError, Pacer, Shared};
use crate::camera::{Camera, FrameBuffers, RgbdFrame};
use crate::ipc::frames::{FramePublisher, unix_ns};
use crate::ipc::layout::TransformV1;

/// The capture thread's real-time priority, below the control loop's
/// ([`crate::sim::arm::CONTROL_PRIORITY`]): at normal priority, an estimate on every core
/// and 8 status clients took the camera from 30 to 15–21 Hz (`physcell bench daemon`).
pub const CAPTURE_PRIORITY: i32 = 40;

/// Starts the thread.
///
/// # Errors
/// The thread cannot be spawned.
pub fn spawn(
    shared: Arc<Shared>,
    mut camera: Box<dyn Camera>,
    publisher: FramePublisher,
    fps: f64,
) -> Result<JoinHandle<()>, DaemonError> {
    let period = Duration::from_secs_f64(1.0 / fps);
    std::thread::Builder::new()
        .name("capture".into())
        .spawn(move || {
            if !crate::thread_priority::request_realtime(CAPTURE_PRIORITY) {
                tracing::debug!("capture runs without real-time priority (no permission)");
            }
            let mut pacer = Pacer::new(period);
            while !shared.stop.load(Ordering::Acquire) {
                let started = Instant::now();
                match capture_one(camera.as_mut(), &publisher, shared.frame_wanted()) {
                    Ok((id, copy)) => {
                        let captured = Instant::now();
                        shared.health.capture((captured - started).as_secs_f64());
                        shared.published(id);
                        if let Some(frame) = copy {
                            let frame = Arc::new(frame);
                            if shared.is_observed() {
                                shared.record(RecordItem::Frame(unix_ns(), frame.clone()));
                            }
                            shared.set_latest(frame, captured);
                        }
                    }
                    Err(e) => {
                        if shared
                            .health
                            .capture_failures
                            .fetch_add(1, Ordering::Relaxed)
                            == 0
                        {
                            tracing::error!("capture failed: {e}");
                        }
                    }
                }
                pacer.wait();
            }
        })
        .map_err(|e| DaemonError::Backend(format!("capture thread: {e}")))
}

/// Captures one frame into a loaned sample and publishes it; returns its id and, when
/// `copy`, a copy of it.
fn capture_one(
    camera: &mut dyn Camera,
    publisher: &FramePublisher,
    copy: bool,
) -> Result<(u64, Option<RgbdFrame>), String> {
    let intrinsics = *camera.intrinsics();
    publisher
        .publish_with(|planes| {
            let info = camera.capture_into(FrameBuffers {
                rgb: &mut *planes.rgb,
                depth: &mut *planes.depth,
            })?;
            let h = planes.header;
            h.frame_id = info.frame_id;
            h.capture_ns = info.timestamp_ns;
            h.fx = intrinsics.fx;
            h.fy = intrinsics.fy;
            h.cx = intrinsics.cx;
            h.cy = intrinsics.cy;
            h.depth_scale_mm = intrinsics.depth_scale;
            h.camera_pose = TransformV1::from(&info.camera_pose);
            let frame = copy.then(|| RgbdFrame {
                frame_id: info.frame_id,
                timestamp_ns: info.timestamp_ns,
                intrinsics,
                camera_pose: info.camera_pose,
                rgb: planes.rgb.to_vec(),
                depth: planes.depth.to_vec(),
            });
            Ok((info.frame_id, frame))
        })
        .map_err(|e| e.to_string())?
        .map_err(|e: crate::camera::CameraError| e.to_string())
}
