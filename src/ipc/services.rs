//! Service names, nodes, and the service settings both ends must agree on.
//!
//! The daemon creates every service with the settings here; clients open them without
//! requirements of their own, so any client (Rust, C, Python) that names the right types
//! connects.

use std::time::{Duration, Instant};

use iceoryx2::port::client::Client;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponseFactory;

use super::Ipc;
use super::control::{BadRequest, Command, Reply};
use super::layout::{
    ControlRequestV1, ControlResponseV1, FrameHeaderV1, JointStatesV1, PoseArrayV1,
};

/// What went wrong talking over shared memory.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// A cell or camera name that cannot be part of a service name.
    #[error(
        "{what} {name:?} cannot be part of a service name: use letters, digits, '-', '_' and '.'"
    )]
    BadName {
        /// "cell" or "camera".
        what: &'static str,
        /// The name.
        name: String,
    },
    /// iceoryx2 refused an operation on a service.
    #[error("{service}: {operation}: {reason}")]
    Service {
        /// The service name (or "node").
        service: String,
        /// What was attempted.
        operation: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The shared-memory file system cannot hold the frame pool.
    #[error(
        "{service}: the daemon needs {needed_mb:.0} MB of shared memory (its RGB-D frame pool, \
         {frames} frames of {frame_mb:.2} MB: {formula}; and 14 MB for its other services) but \
         {dir} has {free_mb:.0} MB free; give it more (Docker: `--shm-size=256m`; a host: \
         `mount -o remount,size=1G /dev/shm`)",
        needed_mb = *needed as f64 / 1e6,
        frame_mb = *frame as f64 / 1e6,
        free_mb = *free as f64 / 1e6,
        dir = dir.display()
    )]
    SharedMemory {
        /// The frame service.
        service: String,
        /// Bytes the pool takes.
        needed: u64,
        /// Bytes free there.
        free: u64,
        /// Frames in the pool.
        frames: usize,
        /// Bytes per frame.
        frame: u64,
        /// How the frame count comes about.
        formula: String,
        /// The file system checked.
        dir: std::path::PathBuf,
    },
    /// No daemon answers on the control service.
    #[error("no physcelld serves cell {cell:?} (service {service} has no server)")]
    NoDaemon {
        /// The cell.
        cell: String,
        /// The control service.
        service: String,
    },
    /// The daemon did not answer in time.
    #[error("{service}: no response within {timeout:?}")]
    Timeout {
        /// The control service.
        service: String,
        /// How long was waited.
        timeout: Duration,
    },
    /// A request that cannot be encoded.
    #[error(transparent)]
    BadRequest(#[from] BadRequest),
    /// The daemon's response could not be read.
    #[error("{service}: bad response: {reason}")]
    BadResponse {
        /// The control service.
        service: String,
        /// Why.
        reason: String,
    },
}

/// `IpcError::Service` for `service`.
pub(crate) fn service_error(
    service: &str,
    operation: &'static str,
    reason: impl std::fmt::Debug,
) -> IpcError {
    IpcError::Service {
        service: service.to_string(),
        operation,
        reason: format!("{reason:?}"),
    }
}

/// The service names of one cell.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    cell: String,
}

fn check_name(what: &'static str, name: &str) -> Result<(), IpcError> {
    let ok = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(IpcError::BadName {
            what,
            name: name.to_string(),
        })
    }
}

impl ServiceNames {
    /// The names for cell `cell` (its `name` in the cell file).
    ///
    /// # Errors
    /// A name with characters other than letters, digits, `-`, `_`, `.`.
    pub fn new(cell: &str) -> Result<Self, IpcError> {
        check_name("cell", cell)?;
        Ok(ServiceNames {
            cell: cell.to_string(),
        })
    }

    /// The cell.
    pub fn cell(&self) -> &str {
        &self.cell
    }

    /// `physcell/<cell>/camera/<camera>/rgbd`.
    ///
    /// # Errors
    /// A camera name that is not a valid name part.
    pub fn rgbd(&self, camera: &str) -> Result<String, IpcError> {
        check_name("camera", camera)?;
        Ok(format!("physcell/{}/camera/{camera}/rgbd", self.cell))
    }

    /// `physcell/<cell>/joint_states`.
    pub fn joint_states(&self) -> String {
        format!("physcell/{}/joint_states", self.cell)
    }

    /// `physcell/<cell>/poses`.
    pub fn poses(&self) -> String {
        format!("physcell/{}/poses", self.cell)
    }

    /// `physcell/<cell>/control`.
    pub fn control(&self) -> String {
        format!("physcell/{}/control", self.cell)
    }
}

/// A node named `name`, with iceoryx2's own signal handling off (the owner of the process
/// handles signals), after removing what dead nodes left behind (a daemon killed with
/// SIGKILL can be restarted at once).
///
/// # Errors
/// iceoryx2 cannot create the node.
pub fn node(name: &str) -> Result<Node<Ipc>, IpcError> {
    // iceoryx2 warns on stdout that it runs without a config file (its defaults are what we
    // want); `IOX2_LOG_LEVEL` still selects its logging.
    set_log_level_from_env_or(LogLevel::Error);
    let node_name = NodeName::new(name).map_err(|e| service_error("node", "name", e))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| service_error("node", "create", e))?;
    let report = node.try_cleanup_dead_nodes();
    if report.cleanups > 0 || report.failed_cleanups > 0 {
        tracing::info!(
            cleaned = report.cleanups,
            failed = report.failed_cleanups,
            "removed the resources of dead iceoryx2 nodes"
        );
    }
    Ok(node)
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| service_error(name, "name", e))
}

/// Sizes the daemon creates the services with.
pub mod limits {
    /// Subscribers per publish-subscribe service.
    pub const MAX_SUBSCRIBERS: usize = 8;
    /// Frames a subscriber's queue holds; older ones are overwritten.
    pub const FRAME_QUEUE: usize = 2;
    /// Frames a subscriber may hold at once.
    pub const FRAMES_BORROWED: usize = 2;
    /// Frames the publisher may have loaned at once (one being rendered, one being sent).
    pub const FRAMES_LOANED: usize = 2;
    /// Joint-state samples a subscriber's queue holds (0.1 s at 500 Hz).
    pub const JOINT_QUEUE: usize = 50;
    /// Control clients.
    pub const MAX_CLIENTS: usize = 16;
}

/// Opens or creates the RGB-D service (the daemon creates it; clients pass `create: false`).
///
/// # Errors
/// The service exists with other types, or iceoryx2 refuses.
pub fn rgbd_service(
    node: &Node<Ipc>,
    name: &str,
    create: bool,
) -> Result<PubSubFactory<Ipc, [u8], FrameHeaderV1>, IpcError> {
    let builder = node
        .service_builder(&service_name(name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeaderV1>();
    if create {
        builder
            .enable_safe_overflow(true)
            .max_subscribers(limits::MAX_SUBSCRIBERS)
            .subscriber_max_buffer_size(limits::FRAME_QUEUE)
            .subscriber_max_borrowed_samples(limits::FRAMES_BORROWED)
            .history_size(0)
            .max_publishers(1)
            .open_or_create()
            .map_err(|e| service_error(name, "create", e))
    } else {
        builder.open().map_err(|e| service_error(name, "open", e))
    }
}

/// Opens or creates a fixed-size publish-subscribe service keeping `history` samples for
/// late subscribers.
///
/// # Errors
/// The service exists with other types, or iceoryx2 refuses.
pub fn sample_service<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    name: &str,
    create: bool,
    queue: usize,
) -> Result<PubSubFactory<Ipc, T, ()>, IpcError> {
    let builder = node
        .service_builder(&service_name(name)?)
        .publish_subscribe::<T>();
    if create {
        builder
            .enable_safe_overflow(true)
            .max_subscribers(limits::MAX_SUBSCRIBERS)
            .subscriber_max_buffer_size(queue)
            .history_size(1)
            .max_publishers(1)
            .open_or_create()
            .map_err(|e| service_error(name, "create", e))
    } else {
        builder.open().map_err(|e| service_error(name, "open", e))
    }
}

/// The joint-state service.
///
/// # Errors
/// See [`sample_service`].
pub fn joint_state_service(
    node: &Node<Ipc>,
    names: &ServiceNames,
    create: bool,
) -> Result<PubSubFactory<Ipc, JointStatesV1, ()>, IpcError> {
    sample_service(node, &names.joint_states(), create, limits::JOINT_QUEUE)
}

/// The pose service.
///
/// # Errors
/// See [`sample_service`].
pub fn pose_service(
    node: &Node<Ipc>,
    names: &ServiceNames,
    create: bool,
) -> Result<PubSubFactory<Ipc, PoseArrayV1, ()>, IpcError> {
    sample_service(node, &names.poses(), create, 4)
}

/// The control service: one server (the daemon), several clients.
///
/// # Errors
/// The service exists with other types, or iceoryx2 refuses.
pub fn control_service(
    node: &Node<Ipc>,
    names: &ServiceNames,
    create: bool,
) -> Result<RequestResponseFactory<Ipc, ControlRequestV1, (), ControlResponseV1, ()>, IpcError> {
    let name = names.control();
    let builder = node
        .service_builder(&service_name(&name)?)
        .request_response::<ControlRequestV1, ControlResponseV1>();
    if create {
        builder
            .max_servers(1)
            .max_clients(limits::MAX_CLIENTS)
            .max_active_requests_per_client(4)
            .open_or_create()
            .map_err(|e| service_error(&name, "create", e))
    } else {
        builder.open().map_err(|e| service_error(&name, "open", e))
    }
}

/// A connection to a daemon's control service.
pub struct ControlClient {
    names: ServiceNames,
    node: Node<Ipc>,
    factory: RequestResponseFactory<Ipc, ControlRequestV1, (), ControlResponseV1, ()>,
    client: Client<Ipc, ControlRequestV1, (), ControlResponseV1, ()>,
}

impl ControlClient {
    /// Connects to the daemon of `names`' cell.
    ///
    /// # Errors
    /// [`IpcError::NoDaemon`] when none runs.
    pub fn connect(names: &ServiceNames) -> Result<Self, IpcError> {
        let node = node(&format!("physcell-client-{}", std::process::id()))?;
        let no_daemon = || IpcError::NoDaemon {
            cell: names.cell().to_string(),
            service: names.control(),
        };
        let factory = control_service(&node, names, false).map_err(|_| no_daemon())?;
        if factory.dynamic_config().number_of_servers() == 0 {
            return Err(no_daemon());
        }
        let client = factory
            .client_builder()
            .create()
            .map_err(|e| service_error(&names.control(), "client", e))?;
        Ok(ControlClient {
            names: names.clone(),
            node,
            factory,
            client,
        })
    }

    /// Connects to the daemon of `names`' cell, waiting up to `timeout` for one that is
    /// starting (a program that has just started it, in-process or not).
    ///
    /// # Errors
    /// [`IpcError::NoDaemon`] when none serves within `timeout`.
    pub fn connect_within(names: &ServiceNames, timeout: Duration) -> Result<Self, IpcError> {
        let started = Instant::now();
        loop {
            match Self::connect(names) {
                Err(IpcError::NoDaemon { .. }) if started.elapsed() < timeout => {
                    std::thread::sleep(Duration::from_millis(50));
                }
                other => return other,
            }
        }
    }

    /// Sends `command` and waits up to `timeout` for the answer.
    ///
    /// # Errors
    /// The daemon is gone, does not answer in time, or answers garbage.
    pub fn call(&self, command: &Command, timeout: Duration) -> Result<Reply, IpcError> {
        let service = self.names.control();
        if self.factory.dynamic_config().number_of_servers() == 0 {
            return Err(IpcError::NoDaemon {
                cell: self.names.cell().to_string(),
                service,
            });
        }
        let request = command.encode()?;
        let pending = self
            .client
            .send_copy(request)
            .map_err(|e| service_error(&service, "send", e))?;
        let started = Instant::now();
        loop {
            if let Some(response) = pending
                .receive()
                .map_err(|e| service_error(&service, "receive", e))?
            {
                return Reply::decode(response.payload()).map_err(|reason| IpcError::BadResponse {
                    service: service.clone(),
                    reason,
                });
            }
            if self.factory.dynamic_config().number_of_servers() == 0 {
                return Err(IpcError::NoDaemon {
                    cell: self.names.cell().to_string(),
                    service,
                });
            }
            if started.elapsed() > timeout {
                return Err(IpcError::Timeout { service, timeout });
            }
            // A client has no events to wait on; 1 ms polling is far below the replies' cost.
            let _ = self.node.wait(Duration::from_millis(1));
        }
    }
}

/// The daemon's node and the ports it serves with.
pub struct DaemonNode {
    node: Node<Ipc>,
    names: ServiceNames,
}

/// The daemon's publisher of fixed-size samples.
pub type SamplePublisher<T> = iceoryx2::port::publisher::Publisher<Ipc, T, ()>;

/// The daemon's control server.
pub type ControlServer =
    iceoryx2::port::server::Server<Ipc, ControlRequestV1, (), ControlResponseV1, ()>;

/// A request the control server received and has yet to answer.
pub type ActiveControlRequest =
    iceoryx2::active_request::ActiveRequest<Ipc, ControlRequestV1, (), ControlResponseV1, ()>;

impl DaemonNode {
    /// The node `physcelld-<cell>`.
    ///
    /// # Errors
    /// iceoryx2 cannot create it.
    pub fn new(names: &ServiceNames) -> Result<Self, IpcError> {
        Ok(DaemonNode {
            node: node(&format!("physcelld-{}", names.cell()))?,
            names: names.clone(),
        })
    }

    /// The node, for waiting on.
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    fn sample_publisher<T: std::fmt::Debug + ZeroCopySend + 'static>(
        &self,
        factory: PubSubFactory<Ipc, T, ()>,
        name: &str,
    ) -> Result<SamplePublisher<T>, IpcError> {
        factory
            .publisher_builder()
            .create()
            .map_err(|e| service_error(name, "publisher", e))
    }

    /// The joint-state publisher.
    ///
    /// # Errors
    /// iceoryx2 refuses.
    pub fn joint_publisher(&self) -> Result<SamplePublisher<JointStatesV1>, IpcError> {
        let factory = joint_state_service(&self.node, &self.names, true)?;
        self.sample_publisher(factory, &self.names.joint_states())
    }

    /// The pose publisher.
    ///
    /// # Errors
    /// iceoryx2 refuses.
    pub fn pose_publisher(&self) -> Result<SamplePublisher<PoseArrayV1>, IpcError> {
        let factory = pose_service(&self.node, &self.names, true)?;
        self.sample_publisher(factory, &self.names.poses())
    }

    /// The control server. A second server on the cell is refused by the service (one
    /// server at most), which backs up the daemon's lock file.
    ///
    /// # Errors
    /// iceoryx2 refuses.
    pub fn control_server(&self) -> Result<ControlServer, IpcError> {
        control_service(&self.node, &self.names, true)?
            .server_builder()
            .create()
            .map_err(|e| service_error(&self.names.control(), "server", e))
    }
}
