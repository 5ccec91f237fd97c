//! Tests of self-learning: grasps, labeling, pick-and-place and sessions (`src/selflearn`), in
//! one binary: a test binary links the whole crate (~240 MB each), so one per area keeps CI's
//! link time and disk down.

#[path = "../common/mod.rs"]
mod common;

mod grasp;
mod labeling;
mod reconfigure;
mod session;
