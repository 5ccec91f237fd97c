//! The simulated world: physics of objects on resting surfaces.

pub mod convex_cache;
pub mod physics;

pub use convex_cache::{ConvexCache, DecompositionError, DecompositionParams};
pub use physics::{
    DropOutcome, ObjectOutcome, PhysicsBody, PhysicsError, PhysicsOptions, PhysicsWorld,
    SettleOutcome, Support, box_body, convex_decomposition,
};
