//! The simulated cell: the simulated arm, gripper, camera and world of a cell, behind the
//! traits the daemon drives ([`Backend`]), with the truth only a simulator knows
//! ([`SimTruth`]).

use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};
use std::time::Duration;

use nalgebra::Isometry3;

use super::calibration_target::{board_mesh, board_on_surface};
use super::hand::{FingerGeometry, SimHand, follow_in_background};
use super::mask_detector::{SIM_MASK, SIM_MASK_MIN_PIXELS, SimMaskDetector};
use super::scene::{SimScene, WorldLighting};
use super::snapshot::DroppedObjects;
use super::{SimArm, SimCamera, SimCell, SimGripper, drop::sim_scene};
use crate::backend::{
    Backend, BackendError, CameraSource, GroundTruth, Slip, TrueObject, TrueScene,
};
use crate::calib::target::AprilGrid;
use crate::camera::Camera;
use crate::cell::{CameraMount, Cell};
use crate::config::{CameraIntrinsics, Domain};
use crate::detect::Detector;
use crate::geometry::Mesh;
use crate::objects::{ObjectId, ObjectLibrary};
use crate::physics::{CellPhysics, PhysicsBody, PhysicsWorld};
use crate::robot::{Arm, Gripper};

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
    /// How the wrist camera is mounted by the cell's calibration: the pose its frames report.
    mount: CameraMount,
    /// How the simulated camera is really mounted (`[sim]`): the pose it renders from.
    hardware_mount: CameraMount,
    /// The camera's intrinsics.
    intrinsics: CameraIntrinsics,
    /// The camera's sensor domain.
    domain: Domain,
    /// Where the simulated surface really is.
    surface_pose: Isometry3<f64>,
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
    pub fn start(believed: &Cell, objects: usize, seed: u64) -> Result<Self, BackendError> {
        let backend = |what: &str, e: &dyn std::fmt::Display| BackendError::new(what, e);
        // The world, the camera and the surface where `[sim]` puts them; the frames report
        // the pose the cell's own calibration computes.
        let hardware = believed.hardware();
        let cell = hardware.as_ref();
        let DroppedObjects {
            library,
            set,
            placements,
        } = DroppedObjects::new(cell, objects, seed).map_err(|e| backend("simulated world", &e))?;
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
        let sim = SimBackend {
            arm,
            gripper: Arc::new(gripper),
            scene,
            library,
            meshes,
            hand,
            bodies: set.bodies,
            mount: believed.camera_mount(),
            hardware_mount: cell.camera_mount(),
            intrinsics: cell.config.camera,
            domain: cell.camera_domain.clone(),
            surface_pose: cell.config.surface_pose,
        };
        if let Some(board) = &cell.config.sim.calibration_board {
            let grid = match &board.target {
                Some(path) => {
                    AprilGrid::load(path).map_err(|e| backend("[sim] calibration_board", &e))?
                }
                None => AprilGrid::default(),
            };
            sim.lay_board(&grid, board.yaw_deg.to_radians());
        }
        Ok(sim)
    }

    /// Lays `grid`'s board on the simulated surface at its centre, turned by `yaw` (rad);
    /// its true `T_world_target`. The camera sees it; physics does not (it is 3 mm thick and
    /// meant for an empty surface).
    pub fn lay_board(&self, grid: &AprilGrid, yaw: f64) -> Isometry3<f64> {
        let pose = board_on_surface(grid, &self.surface_pose, yaw);
        self.scene
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .supports
            .push((Arc::new(board_mesh(grid)), pose));
        pose
    }

    /// The wrist camera: renders the world from the arm's live pose in the cell's camera
    /// domain at `fps`, noise seeded by `seed`; its frames carry the pose the cell's
    /// calibration computes (FK · the calibrated hand-eye).
    pub fn camera(&self, fps: f64, seed: u64) -> Box<dyn Camera> {
        let arm: Arc<dyn Arm> = self.arm.clone();
        Box::new(
            SimCamera::new(
                self.intrinsics,
                self.domain.clone(),
                self.scene.clone(),
                self.hardware_mount.pose_source(arm.clone()),
                seed,
                fps,
            )
            .reporting(self.mount.pose_source(arm)),
        )
    }

    /// The ground truth of this world.
    pub fn truth(&self) -> SimTruth {
        SimTruth {
            scene: self.scene.clone(),
            hand: self.hand.clone(),
            gripper: self.gripper.clone(),
        }
    }

    /// The simulated cell behind the traits the daemon drives.
    pub fn into_backend(self) -> Backend {
        let truth = Arc::new(self.truth());
        let gripper: Arc<dyn Gripper> = self.gripper.clone();
        Backend {
            kind: "sim".into(),
            arm: self.arm.clone(),
            gripper,
            truth: Some(truth),
            cameras: Arc::new(self),
        }
    }
}

impl CameraSource for SimBackend {
    fn open(&self, fps: f64, seed: u64) -> Box<dyn Camera> {
        self.camera(fps, seed)
    }
}

/// The simulated world's truth: the scene as it is, and what the hand holds.
pub struct SimTruth {
    scene: Arc<RwLock<SimScene>>,
    hand: Arc<SimHand>,
    gripper: Arc<SimGripper>,
}

impl GroundTruth for SimTruth {
    fn scene(&self) -> TrueScene {
        let held = self.hand.held();
        let scene = self.scene.read().unwrap_or_else(|e| e.into_inner());
        TrueScene {
            objects: scene
                .objects
                .iter()
                .map(|o| TrueObject {
                    object_id: ObjectId(o.object_id),
                    instance: o.instance,
                    pose: o.pose,
                    mesh: o.mesh.clone(),
                })
                .collect(),
            held,
        }
    }

    fn detector(&self, spec: &str) -> Option<Box<dyn Detector>> {
        (spec == SIM_MASK).then(|| {
            Box::new(SimMaskDetector::new(
                self.scene.clone(),
                SIM_MASK_MIN_PIXELS,
            )) as Box<dyn Detector>
        })
    }

    fn slip(&self, when: Slip) -> Result<(), String> {
        match when {
            Slip::NextGrasp => self.hand.miss_next_grasp(),
            Slip::Now => {
                if !self.hand.drop_held() {
                    return Err("the gripper holds nothing".into());
                }
                self.gripper.slip();
            }
        }
        Ok(())
    }
}
