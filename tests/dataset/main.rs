//! Tests of BOP datasets: reading, checking, models and generation (`src/dataset`), in one
//! binary: a test binary links the whole crate (~240 MB each), so one per area keeps CI's link
//! time and disk down.

#[path = "../common/mod.rs"]
mod common;

mod bop;
mod bop_models;
mod check;
mod generate;
