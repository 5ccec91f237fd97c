//! Where a cell is assembled: the backend its cell file names (`[daemon] backend`), built for
//! the daemon, the demo and the command line, and the demo's scenario ([`demo`]) on the
//! simulated cell. The only place above [`crate::sim`] that knows which implementations of the
//! hardware traits exist.

pub mod demo;

use crate::backend::{Backend, BackendError};
use crate::cell::Cell;
use crate::config::DaemonConfig;
use crate::sim::backend::SimBackend;

/// Starts the backend `config.backend` names for `cell`: `sim`, the simulated cell with
/// `config.sim_objects` objects dropped with `config.seed`.
///
/// # Errors
/// A backend this build does not have, or one that fails to start.
pub fn open_backend(cell: &Cell, config: &DaemonConfig) -> Result<Backend, BackendError> {
    match config.backend.as_str() {
        "sim" => Ok(SimBackend::start(cell, config.sim_objects, config.seed)?.into_backend()),
        other => Err(BackendError::new(
            "[daemon] backend",
            format!("{other:?}: this build has only \"sim\""),
        )),
    }
}
