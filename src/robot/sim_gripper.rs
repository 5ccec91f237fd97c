//! The simulated parallel-jaw gripper: fingers move at a constant speed towards the target
//! width; the state is computed from the time since the last command (no thread needed).

use std::sync::Mutex;
use std::time::Instant;

use super::backend::{Gripper, GripperError, GripperStatus};

struct Motion {
    from: f64,
    target: f64,
    started: Instant,
    /// Width at which closing fingers meet an object (set by the simulated world).
    obstruction: Option<f64>,
}

/// A simulated gripper with a stroke of `max_width` and finger speed `speed` (m/s, width).
pub struct SimGripper {
    max_width: f64,
    speed: f64,
    motion: Mutex<Motion>,
}

impl SimGripper {
    /// A gripper that starts fully open.
    pub fn new(max_width: f64, speed: f64) -> Self {
        SimGripper {
            max_width,
            speed,
            motion: Mutex::new(Motion {
                from: max_width,
                target: max_width,
                started: Instant::now(),
                obstruction: None,
            }),
        }
    }

    /// Places (or removes) an object between the fingers: closing stops at `width`.
    pub fn set_obstruction(&self, width: Option<f64>) {
        self.motion
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .obstruction = width;
    }

    fn width_of(&self, m: &Motion) -> (f64, bool, bool) {
        let travelled = m.started.elapsed().as_secs_f64() * self.speed;
        let mut stop_at = m.target;
        let mut holding = false;
        if let Some(o) = m.obstruction
            && m.target < o
            && m.from >= o
        {
            stop_at = o;
            holding = true;
        }
        let dist = stop_at - m.from;
        let width = if travelled >= dist.abs() {
            stop_at
        } else {
            m.from + dist.signum() * travelled
        };
        let moving = width != stop_at;
        (width, moving, holding && !moving)
    }
}

impl Gripper for SimGripper {
    fn max_width(&self) -> f64 {
        self.max_width
    }

    fn move_to(&self, width: f64) -> Result<(), GripperError> {
        if !(width.is_finite() && (0.0..=self.max_width).contains(&width)) {
            return Err(GripperError::OutOfRange {
                width,
                max: self.max_width,
            });
        }
        let mut m = self.motion.lock().unwrap_or_else(|e| e.into_inner());
        let (now_width, _, _) = self.width_of(&m);
        *m = Motion {
            from: now_width,
            target: width,
            started: Instant::now(),
            obstruction: m.obstruction,
        };
        Ok(())
    }

    fn stop(&self) {
        let mut m = self.motion.lock().unwrap_or_else(|e| e.into_inner());
        let (now_width, _, _) = self.width_of(&m);
        *m = Motion {
            from: now_width,
            target: now_width,
            started: Instant::now(),
            obstruction: m.obstruction,
        };
    }

    fn status(&self) -> GripperStatus {
        let m = self.motion.lock().unwrap_or_else(|e| e.into_inner());
        let (width, moving, holding) = self.width_of(&m);
        GripperStatus {
            width,
            target_width: m.target,
            moving,
            holding,
        }
    }
}
