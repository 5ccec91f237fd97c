//! Objects dropped on the resting surface (the paper's Alg. 1 scene generation) and the
//! simulated scene built from where they came to rest.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::scene::{PlacedObject, SimScene, WorldLighting};
use crate::geometry::{support_meshes, to_glam_pose, uniform_rotation};
use crate::objects::ObjectId;
use crate::physics::{ObjectSet, PhysicsBody, PhysicsError, PhysicsWorld, Support};

/// Where and how objects are dropped.
#[derive(Debug, Clone, PartialEq)]
pub struct DropSpec {
    /// `T_world_surface` (top-centre, z up).
    pub surface_pose: Isometry3<f64>,
    /// Extent of the area objects are released over, m (x, y in the surface frame).
    pub extent: [f64; 2],
    /// How high objects are released, m: [`random_drop`] puts origins this far above the
    /// surface, raised where needed to clear earlier releases; [`release_objects`] puts
    /// the first one's lowest point this far above the pile and stacks the others on it.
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

/// One object to release: which, and optionally where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Release {
    /// Which object; the same id may appear several times (several instances).
    pub object_id: ObjectId,
    /// Release x, y in the surface frame, m; `None` draws them uniformly over the extent.
    pub xy: Option<[f64; 2]>,
    /// Release orientation in the surface frame, `R_surface_object`; `None` draws it
    /// uniformly on SO(3).
    pub rotation: Option<UnitQuaternion<f64>>,
}

impl Release {
    /// `object_id` released at a random x, y over the extent.
    pub fn anywhere(object_id: ObjectId) -> Self {
        Release {
            object_id,
            xy: None,
            rotation: None,
        }
    }

    /// `object_id` released above `xy` (surface frame, m).
    pub fn at(object_id: ObjectId, xy: [f64; 2]) -> Self {
        Release {
            object_id,
            xy: Some(xy),
            rotation: None,
        }
    }

    /// The same release with orientation `R_surface_object`.
    pub fn with_rotation(mut self, rotation: UnitQuaternion<f64>) -> Self {
        self.rotation = Some(rotation);
        self
    }
}

/// Why a release was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ReleaseError {
    /// A settled placement or a release names an object the set does not hold.
    #[error("object {index} (settled ones first, then releases): id {id} is not in the object set")]
    UnknownObject {
        /// Index in the settled placements followed by the releases.
        index: usize,
        /// The id asked for.
        id: ObjectId,
    },
    /// The simulation refused its input.
    #[error(transparent)]
    Physics(#[from] PhysicsError),
}

/// Alg. 1 of the paper: a random subset of `count` distinct objects, released at x, y uniform
/// over the extent, at the drop height, with orientations uniform on SO(3), simulated until
/// they rest. Objects that roll off the extent or never settle are reported as not resting.
///
/// Each object's origin is released at the drop height, raised only as far as needed for its
/// bounding sphere to clear those of the objects released before it: no two start
/// interpenetrating, and none falls much farther than the drop height (a column of releases
/// one diameter apart would drop the eighth object from two metres, and make the
/// simulation several times longer).
pub fn random_drop(
    set: &ObjectSet,
    physics: &mut PhysicsWorld,
    spec: &DropSpec,
    count: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Placement>, ReleaseError> {
    let releases: Vec<Release> = random_subset(&set.ids, count, rng)
        .into_iter()
        .map(Release::anywhere)
        .collect();
    release(set, physics, spec, &[], &releases, Heights::Clear, rng)
}

/// Releases `releases` (repeats allowed) onto the surface among the already `settled`
/// objects, and simulates all of them until they rest.
///
/// Each released object gets its x, y (given, or uniform over the extent) and orientation
/// (given, or uniform on SO(3)). They are released as a column: the first one's lowest point
/// (at its orientation) `spec.drop_height` above the highest point of the settled objects
/// (above the surface when there are none), each later one's lowest point [`RELEASE_GAP`]
/// above the previous one's highest. So none starts interpenetrating another, and a single
/// object dropped onto a pile falls `drop_height` before it can touch it. The settled
/// objects are simulated too (a landing object may push them); the result holds `settled`
/// first, then `releases`, each re-checked for resting inside the extent.
pub fn release_objects(
    set: &ObjectSet,
    physics: &mut PhysicsWorld,
    spec: &DropSpec,
    settled: &[Placement],
    releases: &[Release],
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Placement>, ReleaseError> {
    release(set, physics, spec, settled, releases, Heights::Column, rng)
}

/// Vertical gap between consecutive objects of a [`release_objects`] column, m: they fall
/// together, so a small gap keeps them apart until the lowest lands.
pub const RELEASE_GAP: f64 = 0.005;

/// Clearance between the bounding spheres of two [`random_drop`] releases, m.
const RELEASE_CLEARANCE: f64 = 0.005;

/// How [`release`] chooses release heights.
enum Heights {
    /// Origins at `drop_height + pile top`, raised until the bounding sphere clears every
    /// earlier release's ([`random_drop`]).
    Clear,
    /// Bounding boxes stacked as a column ([`release_objects`]).
    Column,
}

/// The one release path of [`random_drop`] and [`release_objects`].
fn release(
    set: &ObjectSet,
    physics: &mut PhysicsWorld,
    spec: &DropSpec,
    settled: &[Placement],
    releases: &[Release],
    heights: Heights,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Placement>, ReleaseError> {
    let body_of = |index: usize, id: ObjectId| {
        set.bodies
            .get(&id)
            .ok_or(ReleaseError::UnknownObject { index, id })
    };
    // Lowest and highest z of a body at `pose` in the surface frame.
    let z_range = |body: &PhysicsBody, pose: &Isometry3<f64>| {
        let aabb = body.shape.compute_aabb(&to_glam_pose(pose));
        (aabb.mins.z as f64, aabb.maxs.z as f64)
    };
    let to_surface = spec.surface_pose.inverse();
    let mut pile_top: f64 = 0.0;
    let mut input: Vec<(ObjectId, &PhysicsBody, Isometry3<f64>)> =
        Vec::with_capacity(settled.len() + releases.len());
    for (index, p) in settled.iter().enumerate() {
        let body = body_of(index, p.object_id)?;
        pile_top = pile_top.max(z_range(body, &(to_surface * p.pose)).1);
        input.push((p.object_id, body, p.pose));
    }
    // Where the next object of a column starts.
    let mut floor = pile_top + spec.drop_height;
    // Bounding spheres (centre in the surface frame, radius) of the releases so far.
    let mut spheres: Vec<(Vector3<f64>, f64)> = Vec::with_capacity(releases.len());
    for (i, r) in releases.iter().enumerate() {
        let body = body_of(settled.len() + i, r.object_id)?;
        let [x, y] = r.xy.unwrap_or_else(|| {
            [
                rng.random_range(-spec.extent[0] / 2.0..spec.extent[0] / 2.0),
                rng.random_range(-spec.extent[1] / 2.0..spec.extent[1] / 2.0),
            ]
        });
        let rotation = r.rotation.unwrap_or_else(|| uniform_rotation(rng));
        let z = match heights {
            Heights::Clear => {
                let sphere = body.shape.compute_local_bounding_sphere();
                let c = sphere.center;
                let offset = rotation * Vector3::new(c.x as f64, c.y as f64, c.z as f64);
                let radius = sphere.radius as f64;
                let mut centre = Vector3::new(x, y, spec.drop_height + pile_top) + offset;
                for (other, r) in &spheres {
                    let reach = radius + r + RELEASE_CLEARANCE;
                    let d2 = (centre.xy() - other.xy()).norm_squared();
                    if d2 < reach * reach {
                        centre.z = centre.z.max(other.z + (reach * reach - d2).sqrt());
                    }
                }
                spheres.push((centre, radius));
                centre.z - offset.z
            }
            Heights::Column => {
                let (low, high) =
                    z_range(body, &Isometry3::from_parts(Default::default(), rotation));
                if i > 0 {
                    floor += RELEASE_GAP;
                }
                let z = floor - low;
                floor = z + high;
                z
            }
        };
        let pose = spec.surface_pose * Isometry3::from_parts(Translation3::new(x, y, z), rotation);
        input.push((r.object_id, body, pose));
    }
    drop_bodies(physics, spec, &input)
}

/// Releases objects at the given world poses (in a caller's arrangement, such as a packed
/// bin's grid) and lets them settle: [`release_objects`] for poses chosen elsewhere.
///
/// # Errors
/// An object the set lacks, or a pose the physics refuses.
pub fn release_at_poses(
    set: &ObjectSet,
    physics: &mut PhysicsWorld,
    spec: &DropSpec,
    poses: &[(ObjectId, Isometry3<f64>)],
) -> Result<Vec<Placement>, ReleaseError> {
    let input = poses
        .iter()
        .enumerate()
        .map(|(index, &(id, pose))| {
            let body = set
                .bodies
                .get(&id)
                .ok_or(ReleaseError::UnknownObject { index, id })?;
            Ok((id, body, pose))
        })
        .collect::<Result<Vec<_>, ReleaseError>>()?;
    drop_bodies(physics, spec, &input)
}

/// Drops `input` together and reports where each came to rest; resting means at rest and
/// over the extent.
fn drop_bodies(
    physics: &mut PhysicsWorld,
    spec: &DropSpec,
    input: &[(ObjectId, &PhysicsBody, Isometry3<f64>)],
) -> Result<Vec<Placement>, ReleaseError> {
    let to_surface = spec.surface_pose.inverse();
    let bodies: Vec<(&PhysicsBody, Isometry3<f64>)> =
        input.iter().map(|(_, b, p)| (*b, *p)).collect();
    let outcome = physics.drop_objects(&bodies)?;
    Ok(input
        .iter()
        .zip(outcome.objects)
        .map(|((id, _, _), o)| {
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

/// A uniform random subset of `count` distinct ids (all of them if there are fewer), in
/// random order.
pub fn random_subset(ids: &[ObjectId], count: usize, rng: &mut ChaCha8Rng) -> Vec<ObjectId> {
    let mut ids = ids.to_vec();
    // Partial Fisher–Yates: the first `count` entries become a uniform random subset.
    let count = count.min(ids.len());
    for i in 0..count {
        let j = rng.random_range(i..ids.len());
        ids.swap(i, j);
    }
    ids.truncate(count);
    ids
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
    let supports = support_meshes(supports);
    SimScene {
        objects,
        supports,
        lighting,
    }
}
