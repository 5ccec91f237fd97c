//! Where a cell is assembled: the backend its cell file names (`[daemon] backend`), built for
//! the daemon, the demo and the command line, and the jobs that run on the simulated cell: the
//! demo's scenario ([`demo`]) and one self-labeling round graded against the truth
//! ([`label`]); and a user's mesh made a library object ([`import`]), which needs the object
//! library, the shape-symmetry test and the convex decomposition together. The only place
//! above [`crate::sim`] that knows which implementations of the hardware traits exist.

pub mod calibration;
pub mod demo;
pub mod import;
pub mod label;

use crate::backend::{Backend, BackendError};
use crate::cell::Cell;
use crate::config::DaemonConfig;
use crate::sim::backend::SimBackend;

/// A step of a job that failed, and why.
#[derive(Debug, thiserror::Error)]
#[error("{step}: {reason}")]
pub struct JobError {
    /// The step (`moving to view "top"`, `the daemon`, …).
    pub step: String,
    /// Why.
    pub reason: String,
}

/// `step` failed because of the error it maps.
fn at<E: std::fmt::Display>(step: impl Into<String>) -> impl FnOnce(E) -> JobError {
    let step = step.into();
    move |e| JobError {
        step,
        reason: e.to_string(),
    }
}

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
