//! Objects dropped on the resting surface (the paper's Alg. 1 scene generation) and the
//! simulated scene built from where they came to rest.

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::convex_cache::{ConvexCache, DecompositionParams};
use super::objects::{ObjectId, ObjectLibrary};
use super::physics::{PhysicsBody, PhysicsError, PhysicsWorld, Support};
use super::scene::{PlacedObject, SimScene, WorldLighting};
use crate::geometry::primitives::box_mesh;
use crate::geometry::{Mesh, uniform_rotation};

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
    pub source: super::convex_cache::DecompositionError,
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

/// Where and how objects are dropped.
#[derive(Debug, Clone, PartialEq)]
pub struct DropSpec {
    /// `T_world_surface` (top-centre, z up).
    pub surface_pose: Isometry3<f64>,
    /// Extent of the area objects are released over, m (x, y in the surface frame).
    pub extent: [f64; 2],
    /// Release height of the first object above the surface, m; later ones are released one
    /// object diameter higher each, so that no two start interpenetrating.
    pub drop_height: f64,
}

/// One object after a drop.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// Which object.
    pub object_id: ObjectId,
    /// `T_world_object` at the end.
    pub pose: Isometry3<f64>,
    /// It came to rest, on the surface inside the extent.
    pub resting: bool,
}

/// Alg. 1 of the paper: a random subset of `count` distinct objects, released at x, y uniform
/// over the extent, at the drop height, with orientations uniform on SO(3), simulated until
/// they rest. Objects that roll off the extent or never settle are reported as not resting.
pub fn random_drop(
    set: &ObjectSet,
    physics: &mut PhysicsWorld,
    spec: &DropSpec,
    count: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Placement>, PhysicsError> {
    let mut ids = set.ids.clone();
    // Partial Fisher–Yates: the first `count` entries become a uniform random subset.
    let count = count.min(ids.len());
    for i in 0..count {
        let j = rng.random_range(i..ids.len());
        ids.swap(i, j);
    }
    ids.truncate(count);
    let releases: Vec<(ObjectId, Isometry3<f64>)> = ids
        .iter()
        .enumerate()
        .map(|(i, &id)| {
            let x = rng.random_range(-spec.extent[0] / 2.0..spec.extent[0] / 2.0);
            let y = rng.random_range(-spec.extent[1] / 2.0..spec.extent[1] / 2.0);
            let z = spec.drop_height + i as f64 * set.max_diameter;
            (
                id,
                spec.surface_pose
                    * Isometry3::from_parts(Translation3::new(x, y, z), uniform_rotation(rng)),
            )
        })
        .collect();
    let input: Vec<(&PhysicsBody, Isometry3<f64>)> = releases
        .iter()
        .map(|(id, p)| (&set.bodies[id], *p))
        .collect();
    let outcome = physics.drop_objects(&input)?;
    let to_surface = spec.surface_pose.inverse();
    Ok(releases
        .iter()
        .zip(outcome.objects)
        .map(|((id, _), o)| {
            let local = to_surface * Point3::from(o.pose.translation.vector);
            let inside = local.x.abs() <= spec.extent[0] / 2.0
                && local.y.abs() <= spec.extent[1] / 2.0
                && local.z > -0.01;
            Placement {
                object_id: *id,
                pose: o.pose,
                resting: o.at_rest && inside,
            }
        })
        .collect())
}

/// The scene the simulated camera sees: `placements` (instance ids 1, 2, ... in order), the
/// supports as flat-coloured boxes, and `lighting`.
pub fn sim_scene(
    set: &ObjectSet,
    placements: &[Placement],
    supports: &[Support],
    lighting: WorldLighting,
) -> SimScene {
    let objects = placements
        .iter()
        .enumerate()
        .map(|(i, p)| PlacedObject {
            object_id: p.object_id.0,
            instance: i as u16 + 1,
            mesh: set.meshes[&p.object_id].clone(),
            pose: p.pose,
        })
        .collect();
    let supports = supports
        .iter()
        .flat_map(Support::boxes)
        .map(|(pose, size)| (Arc::new(box_mesh(size, SUPPORT_COLOR)), pose))
        .collect();
    SimScene {
        objects,
        supports,
        lighting,
    }
}

/// Light wood.
const SUPPORT_COLOR: [u8; 3] = [196, 168, 128];
