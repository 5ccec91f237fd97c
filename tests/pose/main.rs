//! Tests of the pose stages: clouds, clustering, ICP, Super4PCS, the resting surface, rendered
//! scenes (`src/pose`), in one binary: a test binary links the whole crate (~240 MB each), so
//! one per area keeps CI's link time and disk down.

#[path = "../common/mod.rs"]
mod common;
mod shapes;

mod cloud;
mod cluster;
mod icp;
mod rendered;
mod super4pcs;
mod surface;
