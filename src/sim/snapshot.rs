//! A cell's simulated world at a glance: its objects loaded and dropped on the resting surface,
//! and one wrist-camera frame of them from a given arm configuration. The `sim drop` and
//! `sim render` commands, the demo and the sim backend start from these.

use std::sync::{Arc, RwLock};

use rand::SeedableRng;

use crate::camera::{Camera, CameraError, RgbdFrame};
use crate::cell::Cell;
use crate::config::Domain;
use crate::objects::{ObjectError, ObjectLibrary};
use crate::physics::{ConvexCache, ObjectSet, ObjectSetError};
use crate::render::SUPPORT_INSTANCE;

use super::SimCamera;
use super::cell::SimCell;
use super::drop::{Placement, ReleaseError, sim_scene};
use super::scene::WorldLighting;

/// The cell's object library, its physical bodies, and where `count` of them came to rest.
pub struct DroppedObjects {
    /// The cell's object library (its warnings already logged).
    pub library: ObjectLibrary,
    /// Meshes and convex bodies by object id.
    pub set: ObjectSet,
    /// Where each dropped object settled (instance `i + 1` is `placements[i]`).
    pub placements: Vec<Placement>,
}

/// Why the cell's objects could not be dropped.
#[derive(Debug, thiserror::Error)]
pub enum DropError {
    /// The cell's `objects_dir` does not load.
    #[error("the object library: {0}")]
    Library(#[from] ObjectError),
    /// A convex decomposition fails.
    #[error("the objects' bodies: {0}")]
    Bodies(#[from] ObjectSetError),
    /// The physics refuses a release.
    #[error("dropping the objects: {0}")]
    Release(#[from] ReleaseError),
}

impl DroppedObjects {
    /// Loads the cell's library and drops `count` of its objects (a random subset seeded by
    /// `seed`, see [`SimCell::drop_objects`]).
    ///
    /// # Errors
    /// See [`DropError`].
    pub fn new(cell: &Cell, count: usize, seed: u64) -> Result<Self, DropError> {
        let library = ObjectLibrary::load(&cell.config.objects_dir)?;
        for w in library.warnings() {
            tracing::warn!("{w}");
        }
        let set = ObjectSet::new(&library, &ConvexCache::default_location())?;
        let placements = cell.drop_objects(&set, count, seed)?;
        Ok(Self {
            library,
            set,
            placements,
        })
    }

    /// The library name of each placement's object, in instance order (`"?"` for none).
    pub fn names(&self) -> Vec<&str> {
        self.placements
            .iter()
            .map(|p| {
                self.library
                    .get(p.object_id)
                    .map_or("?", |o| o.name.as_str())
            })
            .collect()
    }
}

/// One wrist-camera frame of a freshly dropped world.
pub struct Snapshot {
    /// The frame as the sensor model delivers it (noise, holes, quantisation).
    pub frame: RgbdFrame,
    /// The clean instance image: `i + 1` where placement `i` is seen, 0 for background and
    /// supports.
    pub instances: Vec<u16>,
    /// The objects in the world.
    pub dropped: DroppedObjects,
}

/// Why a snapshot could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// The arm configuration collides.
    #[error("the arm would be in collision there ({0})")]
    Collision(String),
    /// Dropping the objects fails.
    #[error(transparent)]
    Drop(#[from] DropError),
    /// The camera fails to render.
    #[error("the camera: {0}")]
    Camera(#[from] CameraError),
}

/// Drops `count` objects with `seed`, lights the world from `domain`'s ranges (seeded from
/// `seed` too) and takes one frame from the wrist camera with the arm at `arm_q`.
///
/// # Errors
/// See [`SnapshotError`].
pub fn snapshot(
    cell: &Cell,
    arm_q: &[f64],
    count: usize,
    seed: u64,
    domain: Domain,
) -> Result<Snapshot, SnapshotError> {
    if let Some(c) = cell
        .collision_checker()
        .check(&cell.full_configuration(arm_q))
    {
        return Err(SnapshotError::Collision(c.to_string()));
    }
    let dropped = DroppedObjects::new(cell, count, seed)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x11_9417);
    let lighting = WorldLighting::sample(&domain.lighting, &cell.config.surface_pose, &mut rng);
    let scene = Arc::new(RwLock::new(sim_scene(
        &dropped.set,
        &dropped.placements,
        &cell.supports(),
        lighting,
    )));
    let camera_pose = cell.camera_pose(arm_q);
    let mut camera = SimCamera::new(
        cell.config.camera,
        domain,
        scene,
        Box::new(move || Ok(camera_pose)),
        seed,
        30.0,
    );
    let frame = camera.capture()?;
    let (_, ids) = camera.last_clean();
    let instances = ids
        .iter()
        .map(|&id| if id == SUPPORT_INSTANCE { 0 } else { id })
        .collect();
    Ok(Snapshot {
        frame,
        instances,
        dropped,
    })
}
