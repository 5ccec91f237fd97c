//! Tests of the object library: the built-in catalogue and real meshes (`src/objects`), in one
//! binary: a test binary links the whole crate (~240 MB each), so one per area keeps CI's link
//! time and disk down.

#[path = "../common/mod.rs"]
mod common;

mod builtin_library;
mod real_models;
