//! The simulated parallel-jaw gripper: fingers move at a constant speed towards the target
//! width; the state is computed from the time since the last command (no thread needed).
//! What the fingers meet comes from the simulated world through [`FingerContact`].

use std::sync::{Arc, Mutex};
use std::time::Instant;

use crate::robot::backend::{Gripper, GripperError, GripperStatus};

struct Motion {
    from: f64,
    target: f64,
    started: Instant,
    /// Width at which closing fingers meet an object (set by the simulated world).
    obstruction: Option<f64>,
}

/// The simulated world's side of a grasp: what closing fingers meet, and what opening them
/// lets go of.
pub trait FingerContact: Send + Sync {
    /// The fingers start closing from width `from` towards `target`: the width at which they
    /// stop on an object (which the world then holds between them), `None` when they meet
    /// nothing.
    fn closing(&self, from: f64, target: f64) -> Option<f64>;
    /// The fingers start opening: whatever they held is released.
    fn opening(&self);
}

/// A simulated gripper with a stroke of `max_width` and finger speed `speed` (m/s, width).
pub struct SimGripper {
    max_width: f64,
    speed: f64,
    motion: Mutex<Motion>,
    contact: Mutex<Option<Arc<dyn FingerContact>>>,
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
            contact: Mutex::new(None),
        }
    }

    /// Connects the fingers to a simulated world: from now on, closing asks it where the
    /// fingers stop and opening releases what it holds.
    pub fn set_contact(&self, contact: Arc<dyn FingerContact>) {
        *self.contact.lock().unwrap_or_else(|e| e.into_inner()) = Some(contact);
    }

    /// Places (or removes) an object between the fingers: closing stops at `width`.
    pub fn set_obstruction(&self, width: Option<f64>) {
        self.motion
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .obstruction = width;
    }

    /// What holds the fingers apart is gone: they close on towards their target (a held
    /// object slipped out).
    pub fn slip(&self) {
        let mut m = self.motion.lock().unwrap_or_else(|e| e.into_inner());
        let (now_width, _, _) = self.width_of(&m);
        *m = Motion {
            from: now_width,
            target: m.target,
            started: Instant::now(),
            obstruction: None,
        };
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
        let now_width = {
            let m = self.motion.lock().unwrap_or_else(|e| e.into_inner());
            self.width_of(&m).0
        };
        // The world is asked without the motion lock held: a release runs its physics, and
        // the status stays readable meanwhile.
        let contact = self
            .contact
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        let obstruction = match contact {
            Some(world) if width < now_width => Some(world.closing(now_width, width)),
            Some(world) if width > now_width => {
                world.opening();
                Some(None)
            }
            _ => None,
        };
        let mut m = self.motion.lock().unwrap_or_else(|e| e.into_inner());
        *m = Motion {
            from: now_width,
            target: width,
            started: Instant::now(),
            obstruction: obstruction.unwrap_or(m.obstruction),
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
