//! The objects of a library ready for rendering (meshes) and simulation (convex bodies): what
//! the simulator drops and what the estimator's settle simulates.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::geometry::Mesh;
use crate::objects::{ObjectId, ObjectLibrary};
use crate::physics::PhysicsBody;
use crate::physics::convex_cache::{ConvexCache, DecompositionError, DecompositionParams};

/// The objects of a library ready for rendering (meshes) and simulation (convex bodies).
pub struct ObjectSet {
    /// Object ids in library order.
    pub ids: Vec<ObjectId>,
    /// Render meshes.
    pub meshes: BTreeMap<ObjectId, Arc<Mesh>>,
    /// Physics bodies.
    pub bodies: BTreeMap<ObjectId, PhysicsBody>,
    /// Largest object diameter, m.
    pub max_diameter: f64,
}

/// An object's convex decomposition failed.
#[derive(Debug, thiserror::Error)]
#[error("object {name:?} (id {id}): {source}")]
pub struct ObjectSetError {
    /// Object name.
    pub name: String,
    /// Object id.
    pub id: ObjectId,
    /// Why.
    pub source: DecompositionError,
}

impl ObjectSet {
    /// Decomposes every object of `library` (through `cache`) and shares its mesh.
    pub fn new(library: &ObjectLibrary, cache: &ConvexCache) -> Result<Self, ObjectSetError> {
        let mut set = ObjectSet {
            ids: Vec::new(),
            meshes: BTreeMap::new(),
            bodies: BTreeMap::new(),
            max_diameter: 0.0,
        };
        for o in library.objects() {
            let shape = cache
                .get(&o.mesh, DecompositionParams::default())
                .map_err(|source| ObjectSetError {
                    name: o.name.clone(),
                    id: o.id,
                    source,
                })?;
            set.ids.push(o.id);
            set.meshes.insert(o.id, Arc::new(o.mesh.clone()));
            set.bodies.insert(
                o.id,
                PhysicsBody {
                    shape,
                    mass: o.mass,
                    friction: o.friction,
                    restitution: o.restitution,
                },
            );
            set.max_diameter = set.max_diameter.max(o.diameter);
        }
        Ok(set)
    }
}
