//! Tests of the simulator: drops, arrangements, the sensor model and the simulated world end to
//! end (`src/sim`).

mod arrangement;
mod sensor;
mod world;
