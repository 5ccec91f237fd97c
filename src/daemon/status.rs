//! The daemon's health: counters the threads update, and the status document built from
//! them for the `status` request.

use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use serde_json::{Value, json};

use super::{Shared, lock};
use crate::robot::ArmStatus;

/// Captures kept for the frame-rate estimate.
const RATE_WINDOW: usize = 30;

/// Counters and timings.
#[derive(Debug, Default)]
pub struct Health {
    /// Frames published.
    pub frames: AtomicU64,
    /// Captures that failed.
    pub capture_failures: AtomicU64,
    /// Joint-state samples published.
    pub joint_samples: AtomicU64,
    /// Jobs answered successfully.
    pub jobs_done: AtomicU64,
    /// Jobs answered with an error.
    pub jobs_failed: AtomicU64,
    captures: Mutex<VecDeque<(Instant, f64)>>,
    last_estimate: Mutex<Option<(Instant, Value)>>,
}

impl Health {
    /// Notes a capture that took `seconds`.
    pub fn capture(&self, seconds: f64) {
        self.frames.fetch_add(1, Ordering::Relaxed);
        let mut c = lock(&self.captures);
        if c.len() == RATE_WINDOW {
            c.pop_front();
        }
        c.push_back((Instant::now(), seconds));
    }

    /// Measured frames per second over the last captures, and the mean capture time (ms).
    pub fn frame_rate(&self) -> (Option<f64>, Option<f64>) {
        let c = lock(&self.captures);
        let rate = match (c.front(), c.back()) {
            (Some(a), Some(b)) if c.len() > 1 => {
                Some((c.len() - 1) as f64 / (b.0 - a.0).as_secs_f64().max(1e-9))
            }
            _ => None,
        };
        let mean_ms =
            (!c.is_empty()).then(|| 1000.0 * c.iter().map(|x| x.1).sum::<f64>() / c.len() as f64);
        (rate, mean_ms)
    }

    /// Notes a finished estimate's summary.
    pub fn estimated(&self, summary: Value) {
        *lock(&self.last_estimate) = Some((Instant::now(), summary));
    }
}

fn arm_status_name(s: ArmStatus) -> String {
    match s {
        ArmStatus::Idle => "idle".into(),
        ArmStatus::Executing => "executing".into(),
        ArmStatus::Servoing => "servoing".into(),
        ArmStatus::Stopping(r) => format!("stopping ({r:?})"),
        ArmStatus::Stopped(r) => format!("stopped ({r:?})"),
    }
}

/// The status document.
pub fn status(shared: &Shared) -> Value {
    let h = &shared.health;
    let arm = shared.backend.arm.state();
    let gripper = shared.backend.gripper.status();
    let (rate, capture_ms) = h.frame_rate();
    let last_estimate = lock(&h.last_estimate).as_ref().map(|(at, summary)| {
        let mut s = summary.clone();
        s["age_s"] = json!(at.elapsed().as_secs_f64());
        s
    });
    let recording = lock(&shared.recording).as_ref().map(|r| r.progress());
    json!({
        "cell": shared.cell.config.name,
        "uptime_s": shared.started.elapsed().as_secs_f64(),
        "backend": shared.backend.kind,
        "arm": {
            "status": arm_status_name(arm.status),
            "positions": arm.positions(),
            "control_loop": shared.backend.arm.control_loop(),
        },
        "gripper": {"width_m": gripper.width, "moving": gripper.moving, "holding": gripper.holding},
        "camera": {
            "id": shared.camera_id,
            "frames": h.frames.load(Ordering::Relaxed),
            "frame_rate_hz": rate,
            "capture_ms": capture_ms,
            "capture_failures": h.capture_failures.load(Ordering::Relaxed),
        },
        "joint_samples": h.joint_samples.load(Ordering::Relaxed),
        "detector": shared.session.detector,
        "method": shared.session.method,
        "last_estimate": last_estimate,
        "recording": recording,
        "self_learning": super::selflearning::status(shared),
        "pick": lock(&shared.pick).as_ref().map(|p| p.status()),
        "calibration": super::calibration::status(shared),
        "live_view": shared.live_view_status(),
        "jobs": {"done": h.jobs_done.load(Ordering::Relaxed), "failed": h.jobs_failed.load(Ordering::Relaxed)},
        "views": shared.cell.views.iter().map(|v| v.name.clone()).collect::<Vec<_>>(),
    })
}
