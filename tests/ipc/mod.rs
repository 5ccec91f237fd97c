//! Tests of shared-memory services and MCAP recordings (`src/ipc`, `src/record`).

pub(crate) mod record;
mod services;
