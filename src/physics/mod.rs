//! Rigid-body physics (rapier): the world objects settle in, the resting supports, the cached
//! convex decompositions of object meshes and the object set built from them. The simulator
//! drops scenes with it; the estimator's search settles its hypotheses with it.

mod cell;
mod convex_cache;
mod object_set;
mod world;

pub use crate::geometry::Support;
pub use cell::CellPhysics;
pub use convex_cache::{ConvexCache, DecompositionError, DecompositionParams};
pub use object_set::{ObjectSet, ObjectSetError};
pub use world::{
    DropOutcome, ObjectOutcome, PhysicsBody, PhysicsError, PhysicsOptions, PhysicsWorld,
    SettleOutcome, box_body, convex_decomposition, separation,
};
