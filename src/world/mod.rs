//! The simulated world: objects on resting surfaces, their physics, and the scene the
//! simulated camera renders.

pub mod arrangement;
pub mod convex_cache;
pub mod dependency;
pub mod drop;
pub mod hand;
pub mod objects;
pub mod packing;
pub mod physics;
pub mod scene;

pub use convex_cache::{ConvexCache, DecompositionError, DecompositionParams};
pub use physics::{
    DropOutcome, ObjectOutcome, PhysicsBody, PhysicsError, PhysicsOptions, PhysicsWorld,
    SettleOutcome, Support, box_body, convex_decomposition, separation,
};
