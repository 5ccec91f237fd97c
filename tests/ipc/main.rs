//! Tests of shared-memory services and MCAP recordings (`src/ipc`, `src/record`), in one
//! binary: a test binary links the whole crate (~240 MB each), so one per area keeps CI's link
//! time and disk down.

mod record;
mod services;
