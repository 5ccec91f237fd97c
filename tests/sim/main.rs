//! Tests of the simulator: drops, arrangements, the sensor model and the simulated world end to
//! end (`src/sim`), in one binary: a test binary links the whole crate (~240 MB each), so one
//! per area keeps CI's link time and disk down.

#[path = "../common/mod.rs"]
mod common;

mod arrangement;
mod sensor;
mod world;
