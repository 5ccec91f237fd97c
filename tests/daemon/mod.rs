//! Tests of physcelld: the daemon as a process with its clients, and behind a backend of
//! wrappers (`src/daemon`).

mod backend;
mod live_view;
mod pick;
mod process;
