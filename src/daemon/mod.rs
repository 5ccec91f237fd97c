//! `physcelld`: the long-running cell daemon.
//!
//! It drives the cell's arm, gripper and camera through a [`Backend`] of trait objects (which
//! one is decided where the binary is assembled, see [`crate::assembly`]) and serves clients
//! on the same machine over shared memory ([`crate::ipc`]).
//!
//! | part | runs on | job |
//! |---|---|---|
//! | control plane ([`Daemon::serve`]) | tokio, one thread | requests, supervision, timers, signals |
//! | request server (`server`) | its own thread | iceoryx2 `control` service ⇄ tokio |
//! | capture ([`capture`]) | its own thread | renders each frame into a loaned sample, publishes |
//! | joint states (`joints`) | its own thread | publishes the arm at the control rate |
//! | arm control loop | the arm backend's thread | 500 Hz trajectory following |
//! | perception ([`perception`]) | tokio's blocking pool + rayon | detector, hypotheses, scene search |
//! | recording ([`recording`]) | its own thread | MCAP writer fed by a bounded queue |
//!
//! Nothing slow runs on the tokio thread: motion, estimates and recording start/stop go to
//! the blocking pool, so status requests are answered while an estimate runs. A failed job
//! is answered with an error and logged; the daemon keeps serving.

mod calibration;
pub mod capture;
mod jobs;
mod joints;
pub mod live_view;
pub mod lock;
pub mod perception;
mod picking;
pub mod recent;
pub mod recording;
mod selflearning;
mod sensing;
mod server;
mod status;

use std::collections::BTreeMap;
use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::backend::{Backend, BackendError};
use crate::camera::RgbdFrame;
use crate::cell::{Cell, CellError};
use crate::config::DaemonConfig;
use crate::geometry::Mesh;
use crate::ipc::{IpcError, ServiceNames};
use crate::objects::{ObjectId, ObjectLibrary};
use crate::perception::Settings;
use crate::perception::pipeline::Method;
use crate::physics::{ConvexCache, ObjectSet, PhysicsBody};
use crate::record::{RecordError, SessionInfo};

pub use lock::InstanceLock;

/// What went wrong starting or running the daemon.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DaemonError {
    /// The cell does not load.
    #[error(transparent)]
    Cell(#[from] CellError),
    /// Another daemon serves this cell.
    #[error(
        "another physcelld (pid {pid}) already serves cell {cell:?} (lock {}); stop it first",
        lock.display()
    )]
    AlreadyRunning {
        /// The cell.
        cell: String,
        /// The holder's pid as written in the lock file.
        pid: String,
        /// The lock file.
        lock: PathBuf,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The arm, gripper, camera or world failed.
    #[error("backend: {0}")]
    Backend(String),
    /// The backend did not start.
    #[error("backend: {0}")]
    BackendStart(#[from] BackendError),
    /// The detector or the pose pipeline failed.
    #[error("perception: {0}")]
    Perception(String),
    /// A recording failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A request that cannot be carried out (unknown view, nothing recording, …).
    #[error("{0}")]
    Refused(String),
    /// A job that ran and did not succeed, with what it did (a pick's reason, phases and
    /// poses): the client is answered with `details` and the message as `"error"`.
    #[error("{message}")]
    Failed {
        /// What went wrong.
        message: String,
        /// The job's report.
        details: serde_json::Value,
    },
}

/// How the daemon is started.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonOptions {
    /// The cell file.
    pub cell: PathBuf,
    /// Overrides the cell's `[daemon] detector`.
    pub detector: Option<String>,
    /// Pose method of estimates.
    pub method: Method,
    /// Expansions per dependency tree of the scene search.
    pub budget_expansions: usize,
    /// Overrides the cell's `[daemon] recordings` folder.
    pub recordings: Option<PathBuf>,
    /// Overrides the cell's `[daemon] sim_objects`.
    pub sim_objects: Option<usize>,
    /// Overrides the cell's `[daemon] seed`.
    pub seed: Option<u64>,
    /// Overrides the cell's `[daemon] estimate_budget_s` (the anytime mode), s.
    pub estimate_budget_s: Option<f64>,
    /// Lays the built-in calibration board on a simulated cell's surface when the cell file
    /// lays none (as `[sim] calibration_board = {}`).
    pub sim_board: bool,
}

impl DaemonOptions {
    /// The defaults for `cell`: the cell's detector, MCTS with 250 expansions per tree.
    pub fn new(cell: PathBuf) -> Self {
        DaemonOptions {
            cell,
            detector: None,
            method: Method::Mcts,
            budget_expansions: 250,
            recordings: None,
            sim_objects: None,
            seed: None,
            estimate_budget_s: None,
            sim_board: false,
        }
    }
}

/// The name of a method in requests, recordings and replies.
pub fn method_name(method: Method) -> &'static str {
    match method {
        Method::Mcts => "mcts",
        Method::Heuristic => "heuristic",
        Method::Single => "single",
    }
}

/// Parses [`method_name`]'s names.
pub fn parse_method(name: &str) -> Option<Method> {
    match name {
        "mcts" => Some(Method::Mcts),
        "heuristic" => Some(Method::Heuristic),
        "single" => Some(Method::Single),
        _ => None,
    }
}

/// State every part of the daemon shares.
pub struct Shared {
    /// The loaded cell.
    pub cell: Cell,
    /// Its service names.
    pub names: ServiceNames,
    /// The wrist camera's id.
    pub camera_id: String,
    /// Arm, gripper, camera streams and (on a simulated cell) the ground truth.
    pub backend: Backend,
    /// The cell's object library.
    pub library: ObjectLibrary,
    /// Its render meshes by object id (for recordings and self-learning's labels).
    pub meshes: BTreeMap<u32, Arc<Mesh>>,
    /// Its physical bodies (convex decompositions).
    pub bodies: BTreeMap<ObjectId, PhysicsBody>,
    /// Id + 1 of the latest frame published (0: none yet).
    latest_id: AtomicU64,
    /// The latest frame copied for in-process consumers (see [`Shared::frame_wanted`]), and
    /// when its capture ended.
    latest: Mutex<Option<(Arc<RgbdFrame>, Instant)>>,
    new_frame: Condvar,
    /// Estimates waiting in [`Shared::frame_at_least`].
    waiters: AtomicUsize,
    /// The recording in progress.
    pub recording: Mutex<Option<recording::ActiveRecording>>,
    /// The self-learning session in progress (or the last one, until the next starts).
    pub selflearning: Mutex<Option<selflearning::ActiveSession>>,
    /// Counters and timings for the status.
    pub health: status::Health,
    /// Set at shutdown: every thread stops.
    pub stop: AtomicBool,
    /// When the daemon started.
    pub started: Instant,
    /// What recordings say about the session (its start time is set per recording).
    pub session: SessionInfo,
    /// Where recordings go.
    pub recordings_dir: PathBuf,
    /// The pose publisher (history 1: a late subscriber gets the latest estimate once the
    /// request server has updated the connections).
    pub poses: crate::ipc::services::SamplePublisher<crate::ipc::layout::PoseArrayV1>,
    /// The last estimates, for picks to reuse.
    pub estimates: Mutex<recent::RecentEstimates>,
    /// Counts what may have moved objects (picks, gripper requests, self-learning, a
    /// simulated slip): an estimate made before the count changed is stale.
    scene_generation: AtomicU64,
    /// Counts `stop` requests: a pick that sees the count change stops.
    pub stops: AtomicU64,
    /// The pick in progress, for the status.
    pub pick: Mutex<Option<picking::PickProgress>>,
    /// The calibration run in progress, for the status.
    calibration: Mutex<Option<Arc<Mutex<calibration::CalibrationProgress>>>>,
    /// The Foxglove live view, when `[daemon] live_view` has one and it started.
    pub live: Option<live_view::LiveView>,
    /// Why the live view did not start, for the status.
    live_error: Option<String>,
    /// The robot's URDF as its file holds it (for viewers' `/robot_description`).
    pub robot_description: String,
}

impl Shared {
    /// Notes that frame `id` was published.
    pub fn published(&self, id: u64) {
        self.latest_id.store(id + 1, Ordering::Release);
    }

    /// Whether the capture should copy its frame out of shared memory: only while an
    /// estimate waits for one or a recording runs (a copy is 1.5 MB at 30 Hz).
    pub fn frame_wanted(&self) -> bool {
        self.waiters.load(Ordering::Acquire) > 0 || self.is_observed()
    }

    /// Stores `frame`, captured at `captured`, as the latest and wakes those waiting for one.
    pub fn set_latest(&self, frame: Arc<RgbdFrame>, captured: Instant) {
        *lock(&self.latest) = Some((frame, captured));
        self.new_frame.notify_all();
    }

    /// The id of the latest frame published, if any.
    pub fn latest_frame_id(&self) -> Option<u64> {
        self.latest_id.load(Ordering::Acquire).checked_sub(1)
    }

    /// Waits until a frame with id ≥ `min_id` arrives (`None` after `timeout` or shutdown);
    /// the frame and when its capture ended.
    pub fn frame_at_least(
        &self,
        min_id: u64,
        timeout: Duration,
    ) -> Option<(Arc<RgbdFrame>, Instant)> {
        /// Counts the caller as waiting while it is in the function.
        struct Waiting<'a>(&'a AtomicUsize);
        impl Drop for Waiting<'_> {
            fn drop(&mut self) {
                self.0.fetch_sub(1, Ordering::AcqRel);
            }
        }
        self.waiters.fetch_add(1, Ordering::AcqRel);
        let _waiting = Waiting(&self.waiters);
        let deadline = Instant::now() + timeout;
        let mut latest = lock(&self.latest);
        loop {
            if let Some(f) = latest.as_ref().filter(|(f, _)| f.frame_id >= min_id) {
                return Some(f.clone());
            }
            let left = deadline.checked_duration_since(Instant::now())?;
            if self.stop.load(Ordering::Acquire) {
                return None;
            }
            latest = self
                .new_frame
                .wait_timeout(latest, left.min(Duration::from_millis(100)))
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    /// Offers an item to the live view's viewers and the recording in progress.
    pub fn record(&self, item: recording::RecordItem) {
        if let Some(live) = self.live.as_ref().filter(|l| l.has_viewers()) {
            live.offer(&item);
        }
        if let Some(r) = lock(&self.recording).as_ref() {
            r.offer(item);
        }
    }

    /// True while a recording is in progress.
    pub fn is_recording(&self) -> bool {
        lock(&self.recording).is_some()
    }

    /// True while something takes the items [`Shared::record`] is offered: a recording,
    /// or a viewer of the live view.
    pub fn is_observed(&self) -> bool {
        self.is_recording()
            || self
                .live
                .as_ref()
                .is_some_and(live_view::LiveView::has_viewers)
    }

    /// The live view for the status: where, and how many viewers (`null` when off).
    pub fn live_view_status(&self) -> serde_json::Value {
        match (&self.live, &self.live_error) {
            (Some(live), _) => serde_json::json!({"port": live.port(), "viewers": live.viewers()}),
            (None, Some(error)) => serde_json::json!({"error": error}),
            (None, None) => serde_json::Value::Null,
        }
    }

    /// Notes that objects may have moved: earlier estimates no longer describe the scene.
    pub fn scene_changed(&self) {
        self.scene_generation.fetch_add(1, Ordering::AcqRel);
    }

    /// The current scene generation (see [`Shared::scene_changed`]).
    pub fn scene_generation(&self) -> u64 {
        self.scene_generation.load(Ordering::Acquire)
    }
}

/// Paces a loop at a fixed period. A loop that falls behind (an iteration longer than the
/// period) starts again from now rather than bursting to catch up.
pub(crate) struct Pacer {
    period: Duration,
    next: Instant,
}

impl Pacer {
    pub(crate) fn new(period: Duration) -> Self {
        Pacer {
            period,
            next: Instant::now(),
        }
    }

    /// Sleeps until the next period starts.
    pub(crate) fn wait(&mut self) {
        self.next += self.period;
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        } else {
            self.next = now;
        }
    }
}

/// Locks `m`, recovering the data of a poisoned lock (a panicked job must not take the
/// daemon down with it).
pub fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A daemon served on a thread of the host program; [`BackgroundDaemon::stop`] shuts it
/// down as a signal would.
pub struct BackgroundDaemon {
    /// The daemon's shared state.
    pub shared: Arc<Shared>,
    stop: tokio::sync::oneshot::Sender<()>,
    thread: JoinHandle<Result<(), DaemonError>>,
}

impl BackgroundDaemon {
    /// Shuts the daemon down and waits for it.
    ///
    /// # Errors
    /// The daemon failed, or its thread panicked.
    pub fn stop(self) -> Result<(), DaemonError> {
        let _ = self.stop.send(());
        self.thread
            .join()
            .map_err(|_| DaemonError::Backend("the daemon thread panicked".into()))?
    }
}

/// A started daemon.
pub struct Daemon {
    shared: Arc<Shared>,
    perception: Arc<Mutex<perception::Perception>>,
    threads: Vec<(&'static str, JoinHandle<()>)>,
    node: crate::ipc::services::DaemonNode,
    _lock: InstanceLock,
}

impl Daemon {
    /// Loads the cell, takes the cell's lock, starts the backend with `open_backend` (given
    /// the cell and its `[daemon]` settings with the options' overrides) and the capture and
    /// joint-state threads, and creates every service.
    ///
    /// # Errors
    /// A bad cell, another daemon on the cell, a backend or service that fails to start.
    pub fn start(
        options: &DaemonOptions,
        open_backend: impl FnOnce(&Cell, &DaemonConfig) -> Result<Backend, BackendError>,
    ) -> Result<Daemon, DaemonError> {
        let mut cell = Cell::load(&options.cell)?;
        if options.sim_board && cell.config.sim.calibration_board.is_none() {
            cell.config.sim.calibration_board = Some(crate::config::SimBoard::default());
        }
        for w in &cell.urdf.warnings {
            tracing::warn!("{w}");
        }
        let names = ServiceNames::new(&cell.config.name)?;
        let instance = InstanceLock::acquire(&cell.config.name)?;
        let node = crate::ipc::services::DaemonNode::new(&names)?;
        let mut config = cell.config.daemon.clone();
        config.sim_objects = options.sim_objects.unwrap_or(config.sim_objects);
        config.seed = options.seed.unwrap_or(config.seed);
        config.estimate_budget_s = options.estimate_budget_s.or(config.estimate_budget_s);
        if let Some(b) = config
            .estimate_budget_s
            .filter(|b| !(b.is_finite() && *b > 0.0))
        {
            return Err(DaemonError::Refused(format!(
                "estimate budget {b} s: must be a positive number of seconds"
            )));
        }
        let backend = open_backend(&cell, &config)?;
        let library = ObjectLibrary::load(&cell.config.objects_dir)
            .map_err(|e| DaemonError::Perception(format!("object library: {e}")))?;
        let objects = ObjectSet::new(&library, &ConvexCache::default_location())
            .map_err(|e| DaemonError::Perception(format!("object set: {e}")))?;
        let meshes = objects
            .meshes
            .iter()
            .map(|(id, m)| (id.0, m.clone()))
            .collect();
        let detector = options.detector.clone().unwrap_or(config.detector.clone());
        let session = SessionInfo {
            physcell_version: env!("CARGO_PKG_VERSION").into(),
            cell: cell.config.name.clone(),
            cell_file: cell.config.path.display().to_string(),
            detector: detector.clone(),
            method: method_name(options.method).into(),
            budget_expansions: options.budget_expansions,
            seed: config.seed,
            estimate_budget_s: config.estimate_budget_s,
            cameras: vec![config.camera_id.clone()],
            start_unix_ns: 0,
        };
        let mut settings = Settings::for_cell(
            &cell.config,
            options.method,
            options.budget_expansions,
            config.seed,
        );
        if let Some(budget) = config.estimate_budget_s {
            settings = settings.anytime(Duration::from_secs_f64(budget));
        }
        let perception =
            perception::Perception::new(&detector, &library, backend.truth.as_deref(), settings)?;
        let camera = backend.cameras.open(config.frame_rate_hz, config.seed);
        let frames = crate::ipc::frames::FramePublisher::new(
            node.node(),
            &names.rgbd(&config.camera_id)?,
            cell.config.camera.width,
            cell.config.camera.height,
        )?;
        let joint_publisher = node.joint_publisher()?;
        let recordings_dir = options
            .recordings
            .clone()
            .unwrap_or(config.recordings.clone());
        // The cell runs without its live view rather than not at all: a port taken by
        // another program is a warning (and the status says why).
        let (live, live_error) = match config.live_view_address() {
            None => (None, None),
            Some(address) => {
                match live_view::LiveView::start(address, &cell.config.name, &config.camera_id) {
                    Ok(live) => {
                        tracing::info!(
                            "live view (Foxglove WebSocket) on {}:{}",
                            address.ip(),
                            live.port()
                        );
                        (Some(live), None)
                    }
                    Err(e) => {
                        tracing::warn!("{e}; running without it");
                        (None, Some(e.to_string()))
                    }
                }
            }
        };
        let robot_description =
            std::fs::read_to_string(&cell.config.robot.urdf).unwrap_or_default();
        let shared = Arc::new(Shared {
            names,
            camera_id: config.camera_id.clone(),
            backend,
            library,
            meshes,
            bodies: objects.bodies,
            latest_id: AtomicU64::new(0),
            latest: Mutex::new(None),
            new_frame: Condvar::new(),
            waiters: AtomicUsize::new(0),
            recording: Mutex::new(None),
            selflearning: Mutex::new(None),
            health: status::Health::default(),
            stop: AtomicBool::new(false),
            started: Instant::now(),
            session,
            recordings_dir,
            poses: node.pose_publisher()?,
            estimates: Mutex::new(recent::RecentEstimates::default()),
            scene_generation: AtomicU64::new(0),
            stops: AtomicU64::new(0),
            pick: Mutex::new(None),
            calibration: Mutex::new(None),
            live,
            live_error,
            robot_description,
            cell,
        });
        let mut threads = vec![
            (
                "capture",
                capture::spawn(shared.clone(), camera, frames, config.frame_rate_hz)?,
            ),
            (
                "joint-states",
                joints::spawn(shared.clone(), joint_publisher, config.record_joint_rate_hz)?,
            ),
        ];
        if let Some(thread) = live_view::spawn(shared.clone())? {
            threads.push(("live-view", thread));
        }
        tracing::info!(
            cell = %shared.cell.config.name,
            detector = %shared.session.detector,
            method = %shared.session.method,
            lock = %instance.path().display(),
            "physcelld started"
        );
        Ok(Daemon {
            shared,
            perception: Arc::new(Mutex::new(perception)),
            threads,
            node,
            _lock: instance,
        })
    }

    /// The shared state (tests and the status read it).
    pub fn shared(&self) -> &Arc<Shared> {
        &self.shared
    }

    /// Serves requests until `shutdown` resolves, then stops the arm, finishes any
    /// recording, stops every thread and releases the shared memory.
    ///
    /// # Errors
    /// The request server fails to start.
    pub async fn serve(
        mut self,
        shutdown: impl Future<Output = &'static str>,
    ) -> Result<(), DaemonError> {
        let (jobs_tx, mut jobs_rx) = tokio::sync::mpsc::channel::<server::Job>(64);
        let server = server::spawn(self.shared.clone(), self.node.control_server()?, jobs_tx)?;
        self.threads.push(("control-server", server));
        let runner = jobs::Runner::new(self.shared.clone(), self.perception.clone());
        let mut supervision = tokio::time::interval(Duration::from_secs(1));
        tracing::info!(
            services = %self.shared.names.control(),
            "ready: serving requests"
        );
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                job = jobs_rx.recv() => match job {
                    Some(job) => runner.spawn(job),
                    None => {
                        tracing::error!("the request server stopped");
                        break;
                    }
                },
                _ = supervision.tick() => self.supervise(),
                signal = &mut shutdown => {
                    tracing::info!("received {signal}, shutting down");
                    break;
                }
            }
        }
        self.shutdown().await;
        Ok(())
    }

    /// Reports threads that ended while the daemon runs (their service stops; the rest
    /// keeps serving).
    fn supervise(&mut self) {
        self.threads.retain(|(name, handle)| {
            if handle.is_finished() {
                tracing::error!("the {name} thread stopped");
                false
            } else {
                true
            }
        });
    }

    /// Starts the daemon's control plane on a thread of its own (a current-thread tokio
    /// runtime), for programs that host the daemon in-process (the demo, benchmarks).
    ///
    /// # Errors
    /// The thread cannot be spawned.
    pub fn serve_in_background(self) -> Result<BackgroundDaemon, DaemonError> {
        let shared = self.shared.clone();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("physcelld".into())
            .spawn(move || -> Result<(), DaemonError> {
                let runtime = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .map_err(|e| DaemonError::Backend(format!("tokio runtime: {e}")))?;
                runtime.block_on(self.serve(async {
                    let _ = stopped.await;
                    "a stop request from the host program"
                }))
            })
            .map_err(|e| DaemonError::Backend(format!("daemon thread: {e}")))?;
        Ok(BackgroundDaemon {
            shared,
            stop,
            thread,
        })
    }

    async fn shutdown(self) {
        let shared = self.shared.clone();
        shared.backend.arm.stop();
        shared.stop.store(true, Ordering::Release);
        let threads = self.threads;
        let finished = tokio::task::spawn_blocking(move || {
            if selflearning::stop(&shared).is_ok() {
                tracing::info!("self-learning session stopped");
            }
            if let Some(r) = lock(&shared.recording).take() {
                match r.stop() {
                    Ok(summary) => tracing::info!(
                        path = %summary.path.display(),
                        frames = summary.stats.frames,
                        "recording finished"
                    ),
                    Err(e) => tracing::error!("recording: {e}"),
                }
            }
            for (name, handle) in threads {
                if handle.join().is_err() {
                    tracing::error!("the {name} thread panicked");
                }
            }
        })
        .await;
        if finished.is_err() {
            tracing::error!("shutdown task panicked");
        }
        drop(self.node);
        tracing::info!("stopped");
    }
}
