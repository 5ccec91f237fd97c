//! The request server thread: takes requests off the iceoryx2 `control` service, hands them
//! to the tokio control plane as [`Job`]s and sends back each answer when it is ready.
//!
//! Requests that do not decode are answered here at once with an error. Slow jobs do not
//! hold the thread: their requests wait in a list while new ones keep being taken.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections;
use tokio::sync::{mpsc, oneshot};

use super::{DaemonError, Shared};
use crate::ipc::control::{Command, Reply};
use crate::ipc::services::{ActiveControlRequest, ControlServer};

/// A decoded request and where its answer goes.
pub struct Job {
    /// What is asked.
    pub command: Command,
    /// The answer.
    pub reply: oneshot::Sender<Reply>,
}

/// How often the thread looks for requests and finished jobs.
const POLL: Duration = Duration::from_millis(1);
/// Polls between connection updates of the pose publisher (~20 ms).
const CONNECTION_UPDATE_TICKS: u64 = 20;

/// Starts the thread.
///
/// # Errors
/// The thread cannot be spawned.
pub fn spawn(
    shared: Arc<Shared>,
    server: ControlServer,
    jobs: mpsc::Sender<Job>,
) -> Result<JoinHandle<()>, DaemonError> {
    std::thread::Builder::new()
        .name("control-server".into())
        .spawn(move || serve(&shared, &server, &jobs))
        .map_err(|e| DaemonError::Backend(format!("control server thread: {e}")))
}

fn serve(shared: &Shared, server: &ControlServer, jobs: &mpsc::Sender<Job>) {
    let mut pending = Vec::new();
    let mut tick = 0u64;
    while !shared.stop.load(Ordering::Acquire) {
        tick += 1;
        if tick.is_multiple_of(CONNECTION_UPDATE_TICKS) {
            // New pose subscribers get the latest estimate (the service's history) now,
            // not at the next estimate.
            if let Err(e) = shared.poses.update_connections() {
                tracing::debug!("poses: update_connections: {e:?}");
            }
        }
        loop {
            let active = match server.receive() {
                Ok(Some(active)) => active,
                Ok(None) => break,
                Err(e) => {
                    tracing::error!("control: receive failed: {e:?}");
                    break;
                }
            };
            let request = *active.payload();
            let command = match Command::decode(&request) {
                Ok(c) => c,
                Err(e) => {
                    tracing::warn!("control: refused a malformed request: {e}");
                    respond(
                        &active,
                        request.kind,
                        &Reply::error(format!("bad request: {e}")),
                    );
                    continue;
                }
            };
            let (reply, answer) = oneshot::channel();
            match jobs.try_send(Job { command, reply }) {
                Ok(()) => pending.push((active, request.kind, answer)),
                Err(_) => respond(
                    &active,
                    request.kind,
                    &Reply::error("the daemon is busy or shutting down; try again"),
                ),
            }
        }
        pending.retain_mut(|(active, kind, answer)| match answer.try_recv() {
            Ok(reply) => {
                respond(active, *kind, &reply);
                false
            }
            Err(oneshot::error::TryRecvError::Empty) => true,
            Err(oneshot::error::TryRecvError::Closed) => {
                respond(
                    active,
                    *kind,
                    &Reply::error("the job ended without an answer"),
                );
                false
            }
        });
        std::thread::sleep(POLL);
    }
    for (active, kind, _) in &pending {
        respond(active, *kind, &Reply::error("the daemon is shutting down"));
    }
}

fn respond(active: &ActiveControlRequest, kind: u32, reply: &Reply) {
    if !active.is_connected() {
        return;
    }
    if let Err(e) = active.send_copy(reply.encode(kind)) {
        tracing::warn!("control: could not answer a request: {e:?}");
    }
}
