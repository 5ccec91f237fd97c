//! Tests of the cell description and its loaded, checked form (`src/config`, `src/cell.rs`), in
//! one binary: a test binary links the whole crate (~240 MB each), so one per area keeps CI's
//! link time and disk down.

#[path = "../common/mod.rs"]
mod common;

mod cell;
mod errors;
