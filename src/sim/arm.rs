//! The simulated arm: a fixed-rate control loop on its own thread.
//!
//! Each tick the loop takes the newest command, advances the motion by exactly one period
//! (time is counted in ticks, so execution is deterministic whatever the scheduler does),
//! enforces the joint limits, publishes the state and records how late it woke up. After
//! start it does not allocate or free: commands are handed over by swapping into a
//! preallocated slot, and the superseded trajectory is left there for the caller's thread to
//! drop.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::robot::backend::{Arm, ArmError, ArmState, ArmStatus, LoopStats, MAX_DOF, StopReason};
use crate::robot::motion::{JointTrajectory, MotionLimits};

/// Options of the simulated arm.
#[derive(Debug, Clone)]
pub struct SimArmOptions {
    /// Control rate, Hz. Default 500.
    pub rate_hz: f64,
    /// Streamed setpoints older than this stop the arm. Default 0.1 s.
    pub watchdog_timeout: Duration,
    /// A trajectory must start within this of the current position (rad). Default 1e-3.
    pub start_tolerance: f64,
}

impl Default for SimArmOptions {
    fn default() -> Self {
        SimArmOptions {
            rate_hz: 500.0,
            watchdog_timeout: Duration::from_millis(100),
            start_tolerance: 1e-3,
        }
    }
}

/// A histogram of period deviations in 1 µs bins (preallocated; recording never allocates).
struct JitterHistogram {
    bins: Vec<u64>,
    max_us: f64,
    count: u64,
}

impl JitterHistogram {
    const BINS: usize = 20_000;

    fn new() -> Self {
        JitterHistogram {
            bins: vec![0; Self::BINS],
            max_us: 0.0,
            count: 0,
        }
    }

    fn record(&mut self, deviation_us: f64) {
        let bin = (deviation_us as usize).min(Self::BINS - 1);
        self.bins[bin] += 1;
        self.max_us = self.max_us.max(deviation_us);
        self.count += 1;
    }

    fn quantile(&self, q: f64) -> f64 {
        let rank = ((self.count as f64) * q).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return i as f64 + 0.5;
            }
        }
        self.max_us
    }
}

enum Command {
    None,
    Execute(JointTrajectory),
    Servo([f64; MAX_DOF]),
    Stop,
}

/// The newest command and a sequence number, so that the loop can tell a new command from
/// one it already took (after taking a trajectory the slot holds the superseded one).
struct CommandSlot {
    seq: u64,
    command: Command,
}

struct Shared {
    command: Mutex<CommandSlot>,
    state: Mutex<ArmState>,
    jitter: Mutex<JitterHistogram>,
    shutdown: AtomicBool,
    realtime: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic while holding these locks cannot leave them inconsistent (plain data), so a
    // poisoned lock is still usable.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The simulated arm. Dropping it stops the control loop.
pub struct SimArm {
    shared: Arc<Shared>,
    limits: MotionLimits,
    options: SimArmOptions,
    thread: Option<JoinHandle<()>>,
}

impl SimArm {
    /// Starts the control loop at rest at `initial`.
    pub fn spawn(
        limits: MotionLimits,
        initial: &[f64],
        options: SimArmOptions,
    ) -> Result<Self, ArmError> {
        let dof = limits.dof();
        if dof > MAX_DOF || initial.len() != dof {
            return Err(ArmError::DofMismatch {
                expected: dof.min(MAX_DOF),
                got: initial.len(),
            });
        }
        check_configuration(&limits, initial)?;
        let shared = Arc::new(Shared {
            command: Mutex::new(CommandSlot {
                seq: 0,
                command: Command::None,
            }),
            state: Mutex::new(ArmState::at_rest(initial)),
            jitter: Mutex::new(JitterHistogram::new()),
            shutdown: AtomicBool::new(false),
            realtime: AtomicBool::new(false),
        });
        let controller = Controller::new(shared.clone(), limits.clone(), options.clone(), initial);
        let thread = std::thread::Builder::new()
            .name("physcell-arm".into())
            .spawn(move || controller.run())
            .map_err(|_| ArmError::Disconnected)?;
        Ok(SimArm {
            shared,
            limits,
            options,
            thread: Some(thread),
        })
    }

    /// Control-loop timing so far.
    pub fn loop_stats(&self) -> LoopStats {
        let h = lock(&self.shared.jitter);
        LoopStats {
            ticks: h.count,
            period_us: 1e6 / self.options.rate_hz,
            jitter_p50_us: h.quantile(0.5),
            jitter_p99_us: h.quantile(0.99),
            jitter_max_us: h.max_us,
            realtime_priority: self.shared.realtime.load(Ordering::Relaxed),
        }
    }

    /// The limits the loop enforces.
    pub fn limits(&self) -> &MotionLimits {
        &self.limits
    }

    fn send(&self, command: Command) {
        let old = {
            let mut slot = lock(&self.shared.command);
            slot.seq += 1;
            std::mem::replace(&mut slot.command, command)
        };
        drop(old); // a superseded trajectory is freed here, on the caller's thread
    }
}

impl Drop for SimArm {
    fn drop(&mut self) {
        self.shared.shutdown.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn check_configuration(limits: &MotionLimits, q: &[f64]) -> Result<(), ArmError> {
    if q.len() != limits.dof() {
        return Err(ArmError::DofMismatch {
            expected: limits.dof(),
            got: q.len(),
        });
    }
    for (joint, &value) in q.iter().enumerate() {
        if !value.is_finite() {
            return Err(ArmError::NonFinite { joint });
        }
        let (lower, upper) = (limits.lower[joint], limits.upper[joint]);
        if value < lower || value > upper {
            return Err(ArmError::OutOfLimits {
                joint,
                value,
                lower,
                upper,
            });
        }
    }
    Ok(())
}

impl Arm for SimArm {
    fn control_loop(&self) -> Option<LoopStats> {
        Some(self.loop_stats())
    }

    fn dof(&self) -> usize {
        self.limits.dof()
    }

    fn state(&self) -> ArmState {
        *lock(&self.shared.state)
    }

    fn execute(&self, trajectory: JointTrajectory) -> Result<(), ArmError> {
        if trajectory.dof() != self.dof() {
            return Err(ArmError::DofMismatch {
                expected: self.dof(),
                got: trajectory.dof(),
            });
        }
        for q in trajectory.position_samples() {
            check_configuration(&self.limits, q)?;
        }
        let state = self.state();
        if !state.status.is_at_rest() {
            return Err(ArmError::Busy(state.status));
        }
        for (joint, (&start, &actual)) in trajectory
            .position(0)
            .iter()
            .zip(state.positions())
            .enumerate()
        {
            if (start - actual).abs() > self.options.start_tolerance {
                return Err(ArmError::StartMismatch {
                    joint,
                    start,
                    actual,
                });
            }
        }
        if self.thread.as_ref().is_none_or(|t| t.is_finished()) {
            return Err(ArmError::Disconnected);
        }
        // Mark busy now so that a caller polling right after `execute` does not see the old
        // `Idle` state before the loop's next tick. The command is sent under the same lock:
        // `publish` checks for a pending command under it, and in between it would put the
        // loop's old `Idle` back (seen under load: a wait returned at once and the next move
        // found the arm executing).
        let mut state = lock(&self.shared.state);
        state.status = ArmStatus::Executing;
        self.send(Command::Execute(trajectory));
        drop(state);
        Ok(())
    }

    fn servo(&self, target: &[f64]) -> Result<(), ArmError> {
        check_configuration(&self.limits, target)?;
        let mut t = [0.0; MAX_DOF];
        t[..target.len()].copy_from_slice(target);
        self.send(Command::Servo(t));
        Ok(())
    }

    fn stop(&self) {
        self.send(Command::Stop);
    }
}

enum Mode {
    Hold,
    Execute {
        tick: u64,
    },
    Servo {
        target: [f64; MAX_DOF],
        last_command_tick: u64,
    },
    Stopping(StopReason),
}

/// Everything the control thread owns.
struct Controller {
    shared: Arc<Shared>,
    limits: MotionLimits,
    dt: f64,
    watchdog_ticks: u64,
    mode: Mode,
    trajectory: JointTrajectory,
    position: [f64; MAX_DOF],
    velocity: [f64; MAX_DOF],
    acceleration: [f64; MAX_DOF],
    status: ArmStatus,
    tick: u64,
    seen_seq: u64,
}

impl Controller {
    fn new(
        shared: Arc<Shared>,
        limits: MotionLimits,
        options: SimArmOptions,
        initial: &[f64],
    ) -> Self {
        let dt = 1.0 / options.rate_hz;
        let mut position = [0.0; MAX_DOF];
        position[..initial.len()].copy_from_slice(initial);
        Controller {
            shared,
            watchdog_ticks: (options.watchdog_timeout.as_secs_f64() / dt).ceil() as u64,
            // Preallocated holder for the trajectory being executed.
            trajectory: JointTrajectory::hold(initial, dt),
            limits,
            dt,
            mode: Mode::Hold,
            position,
            velocity: [0.0; MAX_DOF],
            acceleration: [0.0; MAX_DOF],
            status: ArmStatus::Idle,
            tick: 0,
            seen_seq: 0,
        }
    }

    fn run(mut self) {
        let realtime = crate::thread_priority::request_realtime(CONTROL_PRIORITY);
        self.shared.realtime.store(realtime, Ordering::Relaxed);
        if !realtime {
            tracing::debug!("control loop runs without real-time priority (no permission)");
        }
        let period = Duration::from_secs_f64(self.dt);
        let mut due = Instant::now();
        let mut last_wake: Option<Instant> = None;
        while !self.shared.shutdown.load(Ordering::Acquire) {
            let now = Instant::now();
            if let Some(prev) = last_wake {
                let deviation = ((now - prev).as_secs_f64() - self.dt).abs() * 1e6;
                lock(&self.shared.jitter).record(deviation);
            }
            last_wake = Some(now);
            // Woken late (a loaded machine): also run the ticks that fell due meanwhile, up
            // to MAX_CATCH_UP_TICKS, so that a move takes its duration in wall time as on a
            // real controller. One tick per wake slowed moves several-fold under load, and
            // waits sized to a move's duration timed out (5 of 200 labeling rounds).
            let late = (now.saturating_duration_since(due).as_secs_f64() / self.dt) as u64;
            // Half the watchdog at most: a burst must not read as a silent servo stream.
            let ticks = 1 + late.min(MAX_CATCH_UP_TICKS.min(self.watchdog_ticks / 2));
            self.take_command();
            for k in 0..ticks {
                if k > 0 {
                    self.tick += 1;
                }
                self.step();
            }
            self.publish();
            self.tick += 1;
            due += period * ticks as u32;
            if due + period < Instant::now() {
                due = Instant::now(); // further behind than the catch-up: drop those ticks
            }
            sleep_until(due);
        }
    }

    fn take_command(&mut self) {
        let mut slot = lock(&self.shared.command);
        if slot.seq == self.seen_seq {
            return;
        }
        self.seen_seq = slot.seq;
        match &mut slot.command {
            Command::None => {}
            Command::Execute(t) => {
                // The slot keeps the superseded trajectory until the next `send` frees it.
                std::mem::swap(&mut self.trajectory, t);
                self.mode = Mode::Execute { tick: 0 };
                self.status = ArmStatus::Executing;
            }
            Command::Servo(target) => {
                self.mode = Mode::Servo {
                    target: *target,
                    last_command_tick: self.tick,
                };
                self.status = ArmStatus::Servoing;
            }
            Command::Stop => {
                if !self.status.is_at_rest() {
                    self.mode = Mode::Stopping(StopReason::Requested);
                    self.status = ArmStatus::Stopping(StopReason::Requested);
                }
            }
        }
    }

    fn step(&mut self) {
        let n = self.limits.dof();
        match &mut self.mode {
            Mode::Hold => {
                self.velocity[..n].fill(0.0);
                self.acceleration[..n].fill(0.0);
            }
            Mode::Execute { tick } => {
                let t = *tick as f64 * self.dt;
                *tick += 1;
                let tr = &self.trajectory;
                let x = t / tr.dt();
                let k = x.floor() as usize;
                if k + 1 >= tr.len() {
                    self.position[..n].copy_from_slice(tr.last_position());
                    self.velocity[..n].fill(0.0);
                    self.acceleration[..n].fill(0.0);
                    self.mode = Mode::Hold;
                    self.status = ArmStatus::Idle;
                } else {
                    let f = x - k as f64;
                    let lerp = |a: &[f64], b: &[f64], out: &mut [f64]| {
                        for i in 0..n {
                            out[i] = a[i] + (b[i] - a[i]) * f;
                        }
                    };
                    lerp(tr.position(k), tr.position(k + 1), &mut self.position[..n]);
                    lerp(tr.velocity(k), tr.velocity(k + 1), &mut self.velocity[..n]);
                    lerp(
                        tr.acceleration(k),
                        tr.acceleration(k + 1),
                        &mut self.acceleration[..n],
                    );
                }
            }
            Mode::Servo {
                target,
                last_command_tick,
            } => {
                if self.tick.saturating_sub(*last_command_tick) > self.watchdog_ticks {
                    self.mode = Mode::Stopping(StopReason::Watchdog);
                    self.status = ArmStatus::Stopping(StopReason::Watchdog);
                    return self.step();
                }
                let target = *target;
                for (i, &goal) in target.iter().enumerate().take(n) {
                    self.track(i, goal);
                }
            }
            Mode::Stopping(reason) => {
                let reason = *reason;
                let mut moving = false;
                for i in 0..n {
                    moving |= self.decelerate(i);
                }
                if !moving {
                    self.mode = Mode::Hold;
                    self.status = ArmStatus::Stopped(reason);
                }
            }
        }
        self.enforce_limits();
    }

    /// One tick of acceleration- and jerk-limited tracking of `target` on joint `i`.
    fn track(&mut self, i: usize, target: f64) {
        let (vmax, amax, jmax) = (
            self.limits.max_velocity[i],
            self.limits.max_acceleration[i],
            self.limits.max_jerk[i],
        );
        let (p, v, a) = (self.position[i], self.velocity[i], self.acceleration[i]);
        let e = target - p;
        if e.abs() < 1e-7 && v.abs() <= amax * self.dt {
            self.position[i] = target;
            self.velocity[i] = 0.0;
            self.acceleration[i] = 0.0;
            return;
        }
        // The fastest speed from which the joint can still stop at the target.
        let v_des = e.signum()
            * (2.0 * amax * e.abs())
                .sqrt()
                .min(vmax)
                .min(e.abs() / self.dt);
        let a_new = ((v_des - v) / self.dt)
            .clamp(-amax, amax)
            .clamp(a - jmax * self.dt, a + jmax * self.dt);
        let v_new = (v + a_new * self.dt).clamp(-vmax, vmax);
        self.acceleration[i] = a_new;
        self.velocity[i] = v_new;
        self.position[i] = p + v_new * self.dt;
    }

    /// One tick of braking on joint `i`; returns whether it still moves.
    fn decelerate(&mut self, i: usize) -> bool {
        let (amax, jmax) = (self.limits.max_acceleration[i], self.limits.max_jerk[i]);
        let (v, a) = (self.velocity[i], self.acceleration[i]);
        if v.abs() <= amax * self.dt {
            self.velocity[i] = 0.0;
            self.acceleration[i] = 0.0;
            return false;
        }
        let a_new = (-v / self.dt)
            .clamp(-amax, amax)
            .clamp(a - jmax * self.dt, a + jmax * self.dt);
        let v_new = v + a_new * self.dt;
        let v_new = if v_new.signum() != v.signum() {
            0.0
        } else {
            v_new
        };
        self.acceleration[i] = a_new;
        self.velocity[i] = v_new;
        self.position[i] += v_new * self.dt;
        v_new != 0.0
    }

    fn enforce_limits(&mut self) {
        for i in 0..self.limits.dof() {
            let (lo, hi) = (self.limits.lower[i], self.limits.upper[i]);
            if self.position[i] < lo || self.position[i] > hi {
                self.position[i] = self.position[i].clamp(lo, hi);
                self.velocity[i] = 0.0;
                self.acceleration[i] = 0.0;
            }
            let vmax = self.limits.max_velocity[i];
            self.velocity[i] = self.velocity[i].clamp(-vmax, vmax);
        }
    }

    fn publish(&self) {
        let mut s = lock(&self.shared.state);
        let n = self.limits.dof();
        s.positions_mut().copy_from_slice(&self.position[..n]);
        s.velocities_mut().copy_from_slice(&self.velocity[..n]);
        // `execute` marks the state busy before the loop has taken the command: keep that
        // until the command is seen.
        let pending = lock(&self.shared.command).seq != self.seen_seq;
        if !pending {
            s.status = self.status;
        }
        s.tick = self.tick;
    }
}

/// Most missed ticks a late wake of the control loop runs at once (50 ms at 500 Hz).
const MAX_CATCH_UP_TICKS: u64 = 25;

/// The control loop's real-time priority: above the camera's
/// ([`crate::daemon::capture::CAPTURE_PRIORITY`]), the arm never waits for a frame.
pub const CONTROL_PRIORITY: i32 = 50;

fn sleep_until(deadline: Instant) {
    let now = Instant::now();
    if deadline > now {
        std::thread::sleep(deadline - now);
    }
}
