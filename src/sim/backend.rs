//! The daemon's hardware: the simulated arm, gripper, camera and world of a cell. A
//! hardware backend would hand the daemon other implementations of the same traits
//! ([`Arm`], [`Gripper`], [`Camera`]).

use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};
use std::time::Duration;

use crate::camera::Camera;
use crate::cell::Cell;
use crate::daemon::DaemonError;
use crate::geometry::Mesh;
use crate::objects::{ObjectId, ObjectLibrary};
use crate::physics::CellPhysics;
use crate::physics::ObjectSet;
use crate::physics::PhysicsBody;
use crate::physics::{ConvexCache, PhysicsWorld};
use crate::robot::{Arm, Gripper};
use crate::sim::SimCamera;
use crate::sim::SimCell;
use crate::sim::drop::sim_scene;
use crate::sim::hand::{FingerGeometry, SimHand, follow_in_background};
use crate::sim::scene::{SimScene, WorldLighting};
use crate::sim::{SimArm, SimGripper};

/// The simulated cell the daemon runs.
pub struct SimBackend {
    /// The arm, at home with its control loop running.
    pub arm: Arc<SimArm>,
    /// The gripper, open.
    pub gripper: Arc<SimGripper>,
    /// The world the camera sees: objects dropped on the surface, the supports.
    pub scene: Arc<RwLock<SimScene>>,
    /// The cell's object library.
    pub library: ObjectLibrary,
    /// Render meshes by object id (for recordings' scene updates).
    pub meshes: BTreeMap<u32, Arc<Mesh>>,
    /// The world's side of the gripper: what the fingers hold.
    pub hand: Arc<SimHand>,
    /// Physical bodies (convex decompositions) by object id.
    pub bodies: BTreeMap<ObjectId, PhysicsBody>,
}

/// How often the held object is moved with the tool: as often as the camera's frames.
const HAND_PERIOD: Duration = Duration::from_millis(10);

impl SimBackend {
    /// Starts the arm and gripper and drops `objects` library objects on the surface with
    /// `seed` (those that roll off the surface stay where they fell, as in a real cell).
    ///
    /// # Errors
    /// The library, the convex decompositions, the drop or the arm fails.
    pub fn start(cell: &Cell, objects: usize, seed: u64) -> Result<Self, DaemonError> {
        let backend =
            |what: &str, e: &dyn std::fmt::Display| DaemonError::Backend(format!("{what}: {e}"));
        let library = ObjectLibrary::load(&cell.config.objects_dir)
            .map_err(|e| backend("object library", &e))?;
        let set = ObjectSet::new(&library, &ConvexCache::default_location())
            .map_err(|e| backend("object set", &e))?;
        let placements = cell
            .drop_objects(&set, objects, seed)
            .map_err(|e| backend("dropping objects", &e))?;
        let lighting = WorldLighting::constant(&cell.config.surface_pose);
        let scene = sim_scene(&set, &placements, &cell.supports(), lighting);
        let arm = cell
            .spawn_sim_arm()
            .map_err(|e| backend("simulated arm", &e))?;
        let gripper = cell.sim_gripper();
        gripper
            .open()
            .map_err(|e| backend("simulated gripper", &e))?;
        let meshes = set.meshes.iter().map(|(id, m)| (id.0, m.clone())).collect();
        let arm = Arc::new(arm);
        let scene = Arc::new(RwLock::new(scene));
        let hand = Arc::new(SimHand::new(
            scene.clone(),
            set.bodies.clone(),
            PhysicsWorld::new(&cell.supports(), cell.physics_options()),
            cell.tool_pose_source(arm.clone()),
            FingerGeometry::BUILT_IN,
        ));
        follow_in_background(&hand, HAND_PERIOD);
        gripper.set_contact(hand.clone());
        Ok(SimBackend {
            arm,
            gripper: Arc::new(gripper),
            scene,
            library,
            meshes,
            hand,
            bodies: set.bodies,
        })
    }

    /// The wrist camera: renders the world from the arm's live pose in the cell's camera
    /// domain at `fps`, noise seeded by `seed`.
    pub fn camera(&self, cell: &Cell, fps: f64, seed: u64) -> Box<dyn Camera> {
        let arm: Arc<dyn Arm> = self.arm.clone();
        Box::new(SimCamera::new(
            cell.config.camera.clone(),
            cell.camera_domain.clone(),
            self.scene.clone(),
            cell.camera_pose_source(arm),
            seed,
            fps,
        ))
    }

    /// The gripper as the trait object the daemon drives.
    pub fn gripper(&self) -> Arc<dyn Gripper> {
        self.gripper.clone()
    }
}
