//! A cell's physics: the simulation parameters of its `[sim]` section, for the simulator's
//! drops and the estimator's settle alike (what objects rest on is the cell file's
//! [`crate::config::CellConfig::supports`]).

use crate::cell::Cell;

use super::world::PhysicsOptions;

/// The physics of a loaded cell.
pub trait CellPhysics {
    /// Physics parameters from `[sim]`.
    fn physics_options(&self) -> PhysicsOptions;
}

impl CellPhysics for Cell {
    fn physics_options(&self) -> PhysicsOptions {
        let s = &self.config.sim;
        PhysicsOptions {
            gravity: s.gravity,
            timestep: s.timestep,
            linear_damping: s.linear_damping,
            angular_damping: s.angular_damping,
            ..PhysicsOptions::default()
        }
    }
}
