//! The simulated world's grasp: a parallel-jaw gripper closing on an object holds it — the
//! object then follows the tool — and opening the fingers releases it into the physics
//! world, where everything settles.
//!
//! What the fingers meet is decided geometrically from the object's true pose (the
//! simulator's truth, not an estimate): surface samples of each object inside the volume the
//! fingers sweep. An object that straddles the closing axis is held, centred between the
//! fingers; one that does not is missed. This is what makes a grasp planned from a wrong pose
//! estimate fail in simulation as it would on a real cell.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, RwLock, Weak};
use std::time::Duration;

use nalgebra::{Isometry3, Point3, Translation3, Vector3};

use super::scene::SimScene;
use crate::geometry::mesh_ops::MeshOps;
use crate::objects::ObjectId;
use crate::physics::{PhysicsBody, PhysicsWorld};
use crate::sim::FingerContact;

/// The volume the fingers sweep, in the tool frame (z the approach, y the closing direction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerGeometry {
    /// Half the fingers' size along the tool x, m.
    pub half_width: f64,
    /// How far the fingertips reach past the tool point along z, m.
    pub tip_reach: f64,
    /// Finger length along z, m.
    pub length: f64,
}

impl FingerGeometry {
    /// The built-in UR5e gripper's fingers (2 cm wide, 5 cm long, tips 1 cm past the tool
    /// point).
    pub const BUILT_IN: FingerGeometry = FingerGeometry {
        half_width: 0.01,
        tip_reach: 0.01,
        length: 0.05,
    };
}

/// Where the tool is now, `T_world_tool`.
pub type ToolPose = Box<dyn Fn() -> Isometry3<f64> + Send + Sync>;

/// What the hand holds.
#[derive(Debug, Clone, Copy)]
struct Held {
    /// Index in the scene's objects.
    index: usize,
    /// `T_tool_object`.
    in_tool: Isometry3<f64>,
    /// Where it was grasped (world), to tell when it has been lifted.
    grasped_at: Vector3<f64>,
    /// Whether the objects it was lifted away from have been settled.
    others_settled: bool,
}

/// Surface samples per object for the finger test.
const SAMPLES_PER_OBJECT: usize = 3000;

/// An object lifted this far from where it was grasped no longer supports anything: the rest
/// of the world settles without it, m.
const LIFTED: f64 = 0.01;

/// The grasping side of the simulated world.
pub struct SimHand {
    scene: Arc<RwLock<SimScene>>,
    bodies: BTreeMap<ObjectId, PhysicsBody>,
    samples: BTreeMap<u32, Vec<Point3<f64>>>,
    physics: Mutex<PhysicsWorld>,
    tool_pose: ToolPose,
    fingers: FingerGeometry,
    held: Mutex<Option<Held>>,
    /// Set by [`SimHand::miss_next_grasp`]: the next closing meets nothing.
    miss_next: AtomicBool,
}

impl SimHand {
    /// A hand over `scene`, whose objects' physical bodies are `bodies`, simulated in
    /// `physics` (the scene's supports), with the tool at `tool_pose`.
    pub fn new(
        scene: Arc<RwLock<SimScene>>,
        bodies: BTreeMap<ObjectId, PhysicsBody>,
        physics: PhysicsWorld,
        tool_pose: ToolPose,
        fingers: FingerGeometry,
    ) -> Self {
        let mut samples = BTreeMap::new();
        for o in &read(&scene).objects {
            samples.entry(o.object_id).or_insert_with(|| {
                o.mesh
                    .sample_surface(SAMPLES_PER_OBJECT, u64::from(o.object_id))
                    .map(|s| s.into_iter().map(|p| p.position).collect())
                    .unwrap_or_default()
            });
        }
        SimHand {
            scene,
            bodies,
            samples,
            physics: Mutex::new(physics),
            tool_pose,
            fingers,
            held: Mutex::new(None),
            miss_next: AtomicBool::new(false),
        }
    }

    /// The next grasp closes on nothing, whatever is between the fingers (a slipping
    /// object, made on purpose to test what follows an empty grasp).
    pub fn miss_next_grasp(&self) {
        self.miss_next.store(true, Ordering::Relaxed);
    }

    /// Lets go of what the hand holds, without the fingers opening: it falls and the world
    /// settles. Whether something was held.
    pub fn drop_held(&self) -> bool {
        let Some(h) = lock(&self.held).take() else {
            return false;
        };
        write(&self.scene).objects[h.index].pose = (self.tool_pose)() * h.in_tool;
        self.settle(None);
        true
    }

    /// The scene index of the object held, if any.
    pub fn held(&self) -> Option<usize> {
        lock(&self.held).map(|h| h.index)
    }

    /// Moves the held object with the tool; once it has been lifted off, lets the objects
    /// it supported settle. Called periodically by [`follow_in_background`].
    pub fn follow(&self) {
        let mut held = lock(&self.held);
        let Some(h) = held.as_mut() else {
            return;
        };
        let pose = (self.tool_pose)() * h.in_tool;
        write(&self.scene).objects[h.index].pose = pose;
        if !h.others_settled && (pose.translation.vector - h.grasped_at).norm() > LIFTED {
            h.others_settled = true;
            let index = h.index;
            drop(held);
            self.settle(Some(index));
        }
    }

    /// Settles every object of the scene but `except` from where it is now.
    fn settle(&self, except: Option<usize>) {
        let current: Vec<(usize, u32, Isometry3<f64>)> = read(&self.scene)
            .objects
            .iter()
            .enumerate()
            .filter(|(i, _)| Some(*i) != except)
            .map(|(i, o)| (i, o.object_id, o.pose))
            .collect();
        let objects: Vec<(&PhysicsBody, Isometry3<f64>)> = current
            .iter()
            .filter_map(|(_, id, pose)| Some((self.bodies.get(&ObjectId(*id))?, *pose)))
            .collect();
        if objects.len() != current.len() {
            tracing::warn!("an object of the scene has no physical body; nothing settles");
            return;
        }
        let outcome = lock(&self.physics).drop_objects(&objects);
        match outcome {
            Ok(outcome) => {
                let mut scene = write(&self.scene);
                for ((i, _, _), o) in current.iter().zip(outcome.objects) {
                    scene.objects[*i].pose = o.pose;
                }
            }
            Err(e) => tracing::warn!("settling the world after a grasp: {e}"),
        }
    }

    /// The object the closing fingers meet at `tool` opened to `opening`: its scene index,
    /// the extent of its samples along the closing axis, `(min_y, max_y)` in the tool frame.
    fn between_fingers(&self, tool: &Isometry3<f64>, opening: f64) -> Option<(usize, f64, f64)> {
        let to_tool = tool.inverse();
        let f = self.fingers;
        let scene = read(&self.scene);
        let mut best: Option<(usize, f64, f64, usize)> = None;
        for (i, o) in scene.objects.iter().enumerate() {
            let Some(samples) = self.samples.get(&o.object_id) else {
                continue;
            };
            let to_object = to_tool * o.pose;
            let (mut lo, mut hi, mut n) = (f64::INFINITY, f64::NEG_INFINITY, 0usize);
            for p in samples {
                let q = to_object * p;
                if q.x.abs() <= f.half_width
                    && q.z <= f.tip_reach
                    && q.z >= f.tip_reach - f.length
                    && q.y.abs() <= opening / 2.0
                {
                    lo = lo.min(q.y);
                    hi = hi.max(q.y);
                    n += 1;
                }
            }
            if n > 0 && lo < 0.0 && hi > 0.0 && best.is_none_or(|b| n > b.3) {
                best = Some((i, lo, hi, n));
            }
        }
        best.map(|(i, lo, hi, _)| (i, lo, hi))
    }
}

impl FingerContact for SimHand {
    fn closing(&self, from: f64, target: f64) -> Option<f64> {
        if lock(&self.held).is_some() || self.miss_next.swap(false, Ordering::Relaxed) {
            return None;
        }
        let tool = (self.tool_pose)();
        let (index, lo, hi) = self.between_fingers(&tool, from)?;
        let width = hi - lo;
        if width <= target {
            return None;
        }
        // The fingers centre the object between them as they close.
        let shift = Translation3::from(Vector3::y() * -(lo + hi) / 2.0);
        let mut scene = write(&self.scene);
        let in_tool = shift * tool.inverse() * scene.objects[index].pose;
        let pose = tool * in_tool;
        scene.objects[index].pose = pose;
        *lock(&self.held) = Some(Held {
            index,
            in_tool,
            grasped_at: pose.translation.vector,
            others_settled: false,
        });
        Some(width)
    }

    fn opening(&self) {
        let Some(h) = lock(&self.held).take() else {
            return;
        };
        write(&self.scene).objects[h.index].pose = (self.tool_pose)() * h.in_tool;
        self.settle(None);
    }
}

/// Runs [`SimHand::follow`] every `period` on a thread of its own until the hand is dropped.
pub fn follow_in_background(hand: &Arc<SimHand>, period: Duration) {
    let weak: Weak<SimHand> = Arc::downgrade(hand);
    std::thread::Builder::new()
        .name("sim-hand".into())
        .spawn(move || {
            while let Some(hand) = weak.upgrade() {
                hand.follow();
                drop(hand);
                std::thread::sleep(period);
            }
        })
        .expect("spawning the simulated hand's thread");
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn read(s: &RwLock<SimScene>) -> std::sync::RwLockReadGuard<'_, SimScene> {
    s.read().unwrap_or_else(|e| e.into_inner())
}

fn write(s: &RwLock<SimScene>) -> std::sync::RwLockWriteGuard<'_, SimScene> {
    s.write().unwrap_or_else(|e| e.into_inner())
}
