//! The arm and gripper interfaces every backend implements (simulated here; a hardware
//! driver is another implementation of the same traits and must pass
//! [`super::conformance`]).

use std::time::{Duration, Instant};

use super::motion::JointTrajectory;

/// Largest number of joints an arm backend supports (fixed so that states are `Copy` and the
/// control loop never allocates).
pub const MAX_DOF: usize = 16;

/// Why an arm stopped on its own or on request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `stop()` was called.
    Requested,
    /// Streamed setpoints stopped arriving within the watchdog timeout.
    Watchdog,
}

/// What the arm is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmStatus {
    /// At rest, ready for a command.
    Idle,
    /// Following a trajectory.
    Executing,
    /// Following streamed setpoints.
    Servoing,
    /// Decelerating to a stop.
    Stopping(StopReason),
    /// Stopped after a stop; ready for a new command.
    Stopped(StopReason),
}

impl ArmStatus {
    /// True when the arm is at rest and accepts a new motion.
    pub fn is_at_rest(&self) -> bool {
        matches!(self, ArmStatus::Idle | ArmStatus::Stopped(_))
    }
}

/// A snapshot of the arm (fixed-size so that it is cheap to copy and publish).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Number of joints in use.
    pub dof: usize,
    positions: [f64; MAX_DOF],
    velocities: [f64; MAX_DOF],
    /// What the arm is doing.
    pub status: ArmStatus,
    /// Control ticks since the backend started.
    pub tick: u64,
}

impl ArmState {
    /// A state at rest at `q`.
    pub fn at_rest(q: &[f64]) -> Self {
        let mut positions = [0.0; MAX_DOF];
        positions[..q.len()].copy_from_slice(q);
        ArmState {
            dof: q.len(),
            positions,
            velocities: [0.0; MAX_DOF],
            status: ArmStatus::Idle,
            tick: 0,
        }
    }

    /// Joint positions, rad (m for prismatic joints).
    pub fn positions(&self) -> &[f64] {
        &self.positions[..self.dof]
    }

    /// Joint velocities.
    pub fn velocities(&self) -> &[f64] {
        &self.velocities[..self.dof]
    }

    pub(crate) fn positions_mut(&mut self) -> &mut [f64] {
        &mut self.positions[..self.dof]
    }

    pub(crate) fn velocities_mut(&mut self) -> &mut [f64] {
        &mut self.velocities[..self.dof]
    }
}

/// Why an arm command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ArmError {
    /// Wrong number of joints.
    #[error("command has {got} joints, the arm has {expected}")]
    DofMismatch {
        /// The arm's joint count.
        expected: usize,
        /// The command's.
        got: usize,
    },
    /// NaN or infinite value.
    #[error("joint {joint}: value is not finite")]
    NonFinite {
        /// Joint index.
        joint: usize,
    },
    /// Outside the joint limits.
    #[error("joint {joint}: {value} is outside [{lower}, {upper}]")]
    OutOfLimits {
        /// Joint index.
        joint: usize,
        /// The value.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// The trajectory does not start where the arm is.
    #[error("trajectory starts at {start} on joint {joint} but the arm is at {actual}")]
    StartMismatch {
        /// Joint index.
        joint: usize,
        /// Trajectory start.
        start: f64,
        /// Arm position.
        actual: f64,
    },
    /// The arm is moving; stop it or wait first.
    #[error("the arm is moving ({0:?})")]
    Busy(ArmStatus),
    /// Waiting timed out.
    #[error("timed out after {0:?} waiting for the arm to come to rest")]
    Timeout(Duration),
    /// The backend is gone (its control loop ended).
    #[error("the arm backend has shut down")]
    Disconnected,
    /// A stop request ended the motion, or came before it: the arm is not where the motion
    /// was going. (A plain [`Arm`] stops and reports `Stopped`; wrappers that know of the
    /// request, such as the daemon's jobs, say so with this.)
    #[error("stopped by a stop request")]
    Interrupted,
}

/// Control-loop timing: how far each wake-up period deviated from the nominal period.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LoopStats {
    /// Ticks measured.
    pub ticks: u64,
    /// Nominal period, µs.
    pub period_us: f64,
    /// Median |period − nominal|, µs.
    pub jitter_p50_us: f64,
    /// 99th percentile |period − nominal|, µs.
    pub jitter_p99_us: f64,
    /// Largest |period − nominal|, µs.
    pub jitter_max_us: f64,
    /// Whether the loop got real-time (FIFO) priority from the OS.
    pub realtime_priority: bool,
}

/// An arm: read state, execute trajectories, stream setpoints, stop.
pub trait Arm: Send + Sync {
    /// Number of joints.
    fn dof(&self) -> usize;

    /// The latest state.
    fn state(&self) -> ArmState;

    /// Starts following `trajectory`, which must start at the current position. Returns at
    /// once; the arm reports `Executing` until it reaches the end.
    fn execute(&self, trajectory: JointTrajectory) -> Result<(), ArmError>;

    /// Streams a setpoint. The arm moves towards it within its limits; if no new setpoint
    /// arrives within the watchdog timeout it stops (`Stopped(Watchdog)`).
    fn servo(&self, target: &[f64]) -> Result<(), ArmError>;

    /// Decelerates to a stop within the limits.
    fn stop(&self);

    /// The control loop's timing, where the backend measures it (the simulated arm's loop
    /// does; a hardware driver's runs elsewhere).
    fn control_loop(&self) -> Option<LoopStats> {
        None
    }

    /// Follows `trajectory` to its end: executes it and waits until the arm is at rest, for
    /// at most twice its duration and 2 s more (a stop or a fault ends the wait early).
    fn follow(&self, trajectory: JointTrajectory) -> Result<ArmState, ArmError> {
        let timeout = Duration::from_secs_f64(trajectory.duration() * 2.0 + 2.0);
        self.execute(trajectory)?;
        self.wait_until_at_rest(timeout)
    }

    /// Waits until the arm is at rest.
    fn wait_until_at_rest(&self, timeout: Duration) -> Result<ArmState, ArmError> {
        let start = Instant::now();
        loop {
            let s = self.state();
            if s.status.is_at_rest() {
                return Ok(s);
            }
            if start.elapsed() > timeout {
                return Err(ArmError::Timeout(timeout));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Gripper state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperStatus {
    /// Opening between the fingers, m.
    pub width: f64,
    /// Commanded opening, m.
    pub target_width: f64,
    /// Fingers are moving.
    pub moving: bool,
    /// The fingers stopped on something before reaching a closing target.
    pub holding: bool,
}

/// Why a gripper command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GripperError {
    /// Width outside the gripper's stroke or not finite.
    #[error("width {width} m is outside the stroke [0, {max}] m")]
    OutOfRange {
        /// Requested width.
        width: f64,
        /// Maximum opening.
        max: f64,
    },
}

/// A parallel-jaw gripper.
pub trait Gripper: Send + Sync {
    /// Maximum opening, m.
    fn max_width(&self) -> f64;
    /// Starts moving the fingers to `width`.
    fn move_to(&self, width: f64) -> Result<(), GripperError>;
    /// Opens fully.
    fn open(&self) -> Result<(), GripperError> {
        self.move_to(self.max_width())
    }
    /// Closes fully (stops on an object).
    fn close(&self) -> Result<(), GripperError> {
        self.move_to(0.0)
    }
    /// Stops the fingers where they are.
    fn stop(&self);
    /// The current state.
    fn status(&self) -> GripperStatus;
}
