//! Tests of the `physcell` command line end to end (`src/cli`), in one binary: a test binary
//! links the whole crate (~240 MB each), so one per area keeps CI's link time and disk down.

#[path = "../common/mod.rs"]
mod common;

mod commands;
mod detect;
mod train;
