//! The simulated world: physics of objects on resting surfaces.

pub mod physics;

pub use physics::{
    DropOutcome, ObjectOutcome, PhysicsBody, PhysicsError, PhysicsOptions, PhysicsWorld,
    SettleOutcome, Support, box_body, convex_decomposition,
};
