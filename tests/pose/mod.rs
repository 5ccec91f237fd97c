//! Tests of the pose stages: clouds, clustering, ICP, Super4PCS, the resting surface, rendered
//! scenes (`src/pose`).

mod shapes;

mod cloud;
mod cluster;
mod icp;
mod rendered;
mod super4pcs;
mod surface;
