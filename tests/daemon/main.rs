//! Tests of physcelld: the daemon as a process with its clients, and behind a backend of
//! wrappers (`src/daemon`), in one binary: a test binary links the whole crate (~240 MB each),
//! so one per area keeps CI's link time and disk down.

#[path = "../common/mod.rs"]
mod common;

mod backend;
mod process;
