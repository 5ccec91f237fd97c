//! The physics world (rapier): resting surfaces held fixed, objects as convex decompositions,
//! drops of several objects until rest, and the single-object settle primitive of the scene
//! search.
//!
//! Everything is deterministic for a given input: rapier is run single-threaded, bodies are
//! inserted in input order, and no wall-clock time enters the simulation. Convex hulls with
//! sharp edges can jitter and never sleep, so every run is bounded by a step budget and
//! "not at rest" is a reported outcome, not a hang.

use nalgebra::{Isometry3, Vector3};

use parry3d::transformation::vhacd::VHACDParameters;
use rapier3d::prelude::*;

use crate::geometry::{Support, from_glam_pose, to_glam_pose};

/// Physics parameters. Defaults suit table-top objects of a few centimetres to ~30 cm.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsOptions {
    /// Gravity magnitude along world −z, m/s². Default 9.81.
    pub gravity: f64,
    /// Integration step, s. Default 1/240: small objects need small steps to stay stable.
    pub timestep: f64,
    /// Linear damping of objects (1/s). Default 0.2.
    pub linear_damping: f64,
    /// Angular damping of objects (1/s). Default 0.5.
    pub angular_damping: f64,
    /// An object moving slower than this (m/s) ...
    pub rest_linear_speed: f64,
    /// ... and turning slower than this (rad/s) for `rest_steps` steps is at rest.
    pub rest_angular_speed: f64,
    /// Consecutive slow steps that count as rest. Default 10.
    pub rest_steps: usize,
    /// Step budget of a drop. Default 2400 (10 s simulated).
    pub drop_max_steps: usize,
    /// Step budget of a settle. Default 120 (0.5 s simulated).
    pub settle_max_steps: usize,
}

impl Default for PhysicsOptions {
    fn default() -> Self {
        PhysicsOptions {
            gravity: 9.81,
            timestep: 1.0 / 240.0,
            linear_damping: 0.2,
            angular_damping: 0.5,
            rest_linear_speed: 0.01,
            rest_angular_speed: 0.1,
            rest_steps: 10,
            drop_max_steps: 2400,
            settle_max_steps: 120,
        }
    }
}

/// An object's physical body: its convex decomposition in the model frame and material.
#[derive(Clone)]
pub struct PhysicsBody {
    /// Compound of convex parts.
    pub shape: SharedShape,
    /// Mass, kg.
    pub mass: f64,
    /// Coulomb friction coefficient.
    pub friction: f64,
    /// Restitution (bounciness) in [0, 1].
    pub restitution: f64,
}

impl std::fmt::Debug for PhysicsBody {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PhysicsBody")
            .field("mass", &self.mass)
            .field("friction", &self.friction)
            .finish()
    }
}

/// What happened to one dropped object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectOutcome {
    /// Final pose, `T_world_object`.
    pub pose: Isometry3<f64>,
    /// Whether it came to rest within the budget.
    pub at_rest: bool,
}

/// The result of a drop.
#[derive(Debug, Clone, PartialEq)]
pub struct DropOutcome {
    /// One entry per input object, in input order.
    pub objects: Vec<ObjectOutcome>,
    /// Steps simulated.
    pub steps: usize,
}

impl DropOutcome {
    /// True when every object came to rest.
    pub fn all_at_rest(&self) -> bool {
        self.objects.iter().all(|o| o.at_rest)
    }
}

/// The result of a settle.
#[derive(Debug, Clone, PartialEq)]
pub struct SettleOutcome {
    /// Final pose, `T_world_object`.
    pub pose: Isometry3<f64>,
    /// Whether it came to rest within the budget.
    pub at_rest: bool,
    /// Steps simulated.
    pub steps: usize,
}

/// Why a simulation was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PhysicsError {
    /// A pose contains NaN or infinity.
    #[error("object {index}: pose is not finite")]
    NonFinitePose {
        /// Index in the input.
        index: usize,
    },
    /// A body has a non-positive mass or a negative friction/restitution.
    #[error("object {index}: {what} = {value} is invalid")]
    BadMaterial {
        /// Index in the input.
        index: usize,
        /// Which property.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// parry cannot measure the distance between two objects' shapes.
    #[error("objects {a} and {b}: no distance query for this pair of shapes")]
    UnsupportedShapes {
        /// Index of the first object.
        a: usize,
        /// Index of the second object.
        b: usize,
    },
}

/// Fixed supports and options; every simulation runs in a fresh rapier world built from
/// them, so that its result depends on its input only, never on earlier simulations (rapier's
/// warm-start caches and handle reuse would otherwise make a settle depend on history).
pub struct PhysicsWorld {
    supports: Vec<(Isometry3<f64>, [f64; 3])>,
    options: PhysicsOptions,
    world: rapier3d::pipeline::PhysicsWorld,
    /// Unit-density mass properties of the shapes simulated so far. Rapier recomputes them
    /// from the hull triangles at every insertion (a third of a drop's time for decomposed
    /// objects); the shape is kept so that its address, the key, stays valid.
    unit_mass: Vec<(SharedShape, MassProperties)>,
}

impl PhysicsWorld {
    /// A world with `supports` fixed in place.
    pub fn new(supports: &[Support], options: PhysicsOptions) -> Self {
        let supports = supports.iter().flat_map(Support::boxes).collect();
        let world = rapier3d::pipeline::PhysicsWorld::new();
        PhysicsWorld {
            supports,
            options,
            world,
            unit_mass: Vec::new(),
        }
    }

    /// The options in use.
    pub fn options(&self) -> &PhysicsOptions {
        &self.options
    }

    /// Starts a fresh simulation with only the supports in it.
    fn reset(&mut self) {
        let mut world = rapier3d::pipeline::PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -(self.options.gravity as f32));
        world.integration_parameters.dt = self.options.timestep as f32;
        for (pose, size) in &self.supports {
            let body = RigidBodyBuilder::fixed().pose(to_glam_pose(pose));
            let collider = ColliderBuilder::cuboid(
                size[0] as f32 / 2.0,
                size[1] as f32 / 2.0,
                size[2] as f32 / 2.0,
            )
            .friction(0.6);
            world.insert(body, collider);
        }
        self.world = world;
    }

    fn insert(
        &mut self,
        body: &PhysicsBody,
        pose: &Isometry3<f64>,
        dynamic: bool,
    ) -> RigidBodyHandle {
        let builder = if dynamic {
            RigidBodyBuilder::dynamic()
        } else {
            RigidBodyBuilder::fixed()
        };
        let rb = builder
            .pose(to_glam_pose(pose))
            .linear_damping(self.options.linear_damping as f32)
            .angular_damping(self.options.angular_damping as f32);
        let mut mass = self.unit_mass_properties(&body.shape);
        mass.set_mass(body.mass as f32, true);
        let collider = ColliderBuilder::new(body.shape.clone())
            .mass_properties(mass)
            .friction(body.friction as f32)
            .restitution(body.restitution as f32);
        self.world.insert(rb, collider).0
    }

    fn unit_mass_properties(&mut self, shape: &SharedShape) -> MassProperties {
        let key = |s: &SharedShape| std::sync::Arc::as_ptr(&s.0).cast::<()>();
        if let Some((_, m)) = self.unit_mass.iter().find(|(s, _)| key(s) == key(shape)) {
            return *m;
        }
        let m = shape.mass_properties(1.0);
        self.unit_mass.push((shape.clone(), m));
        m
    }

    /// Releases `objects` at their poses (all dynamic) and steps until all are at rest or
    /// the drop budget is used.
    pub fn drop_objects(
        &mut self,
        objects: &[(&PhysicsBody, Isometry3<f64>)],
    ) -> Result<DropOutcome, PhysicsError> {
        for (index, (body, pose)) in objects.iter().enumerate() {
            validate(index, body, pose)?;
        }
        self.reset();
        let handles: Vec<_> = objects
            .iter()
            .map(|(b, p)| self.insert(b, p, true))
            .collect();
        let (steps, rest) = self.run(&handles, self.options.drop_max_steps);
        let objects = handles
            .iter()
            .zip(rest)
            .map(|(h, at_rest)| ObjectOutcome {
                pose: from_glam_pose(self.world.bodies[*h].position()),
                at_rest,
            })
            .collect();
        Ok(DropOutcome { objects, steps })
    }

    /// Releases one object at `pose` among `fixed` objects held in place and steps for at
    /// most the settle budget; returns where it ends and whether it is at rest.
    pub fn settle(
        &mut self,
        object: &PhysicsBody,
        pose: &Isometry3<f64>,
        fixed: &[(&PhysicsBody, Isometry3<f64>)],
    ) -> Result<SettleOutcome, PhysicsError> {
        validate(0, object, pose)?;
        for (i, (body, p)) in fixed.iter().enumerate() {
            validate(i + 1, body, p)?;
        }
        self.reset();
        for (body, p) in fixed {
            self.insert(body, p, false);
        }
        let h = self.insert(object, pose, true);
        let (steps, rest) = self.run(&[h], self.options.settle_max_steps);
        Ok(SettleOutcome {
            pose: from_glam_pose(self.world.bodies[h].position()),
            at_rest: rest[0],
            steps,
        })
    }

    /// Releases `objects` at their poses (all dynamic, at rest) and steps exactly `steps`
    /// times, whether or not they come to rest; returns their final poses in input order.
    ///
    /// This is the probe of the physical dependency test: a fixed simulated time from a given
    /// configuration, so that "how far did it move" has one answer per input.
    pub fn simulate_for(
        &mut self,
        objects: &[(&PhysicsBody, Isometry3<f64>)],
        steps: usize,
    ) -> Result<Vec<Isometry3<f64>>, PhysicsError> {
        for (index, (body, pose)) in objects.iter().enumerate() {
            validate(index, body, pose)?;
        }
        self.reset();
        let handles: Vec<_> = objects
            .iter()
            .map(|(b, p)| self.insert(b, p, true))
            .collect();
        for _ in 0..steps {
            self.world.step();
        }
        Ok(handles
            .iter()
            .map(|h| from_glam_pose(self.world.bodies[*h].position()))
            .collect())
    }

    /// Steps until every body in `handles` has been slow for `rest_steps` consecutive steps
    /// (or sleeps), or `budget` steps are used. Returns the steps taken and who is at rest.
    fn run(&mut self, handles: &[RigidBodyHandle], budget: usize) -> (usize, Vec<bool>) {
        let mut slow_for = vec![0usize; handles.len()];
        let o = &self.options;
        for step in 1..=budget {
            self.world.step();
            let mut all = true;
            for (h, n) in handles.iter().zip(slow_for.iter_mut()) {
                let b = &self.world.bodies[*h];
                let slow = b.is_sleeping()
                    || (b.linvel().length() as f64) < o.rest_linear_speed
                        && (b.angvel().length() as f64) < o.rest_angular_speed;
                *n = if slow { *n + 1 } else { 0 };
                all &= *n >= o.rest_steps;
            }
            if all {
                return (step, vec![true; handles.len()]);
            }
        }
        (
            budget,
            slow_for.iter().map(|n| *n >= o.rest_steps).collect(),
        )
    }
}

fn validate(index: usize, body: &PhysicsBody, pose: &Isometry3<f64>) -> Result<(), PhysicsError> {
    let finite = pose
        .translation
        .vector
        .iter()
        .chain(pose.rotation.coords.iter())
        .all(|v| v.is_finite());
    if !finite {
        return Err(PhysicsError::NonFinitePose { index });
    }
    for (what, value, ok) in [
        ("mass", body.mass, body.mass > 0.0),
        ("friction", body.friction, body.friction >= 0.0),
        (
            "restitution",
            body.restitution,
            (0.0..=1.0).contains(&body.restitution),
        ),
    ] {
        if !(value.is_finite() && ok) {
            return Err(PhysicsError::BadMaterial { index, what, value });
        }
    }
    Ok(())
}

/// The gap between two placed bodies, m (0 when they touch or overlap); `None` when parry has
/// no distance query for the pair of shapes (never for cuboids, convex hulls and compounds of
/// them, which is what objects and supports are).
pub fn separation(
    body_a: &PhysicsBody,
    pose_a: &Isometry3<f64>,
    body_b: &PhysicsBody,
    pose_b: &Isometry3<f64>,
) -> Option<f64> {
    parry3d::query::distance(
        &to_glam_pose(pose_a),
        body_a.shape.as_ref(),
        &to_glam_pose(pose_b),
        body_b.shape.as_ref(),
    )
    .ok()
    .map(|d| d.distance as f64)
}

/// Convex decomposition of a closed triangle mesh (VHACD), the body rapier simulates.
///
/// `resolution` is the voxel resolution of VHACD (64 is parry's default; 32 is much faster
/// and fine for box-like objects). Decompositions are expensive (tens of ms to seconds):
/// compute them once per object and keep them (the object library does).
pub fn convex_decomposition(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    resolution: u32,
    max_hulls: u32,
) -> Option<SharedShape> {
    let vertices: Vec<Vector> = positions
        .iter()
        .map(|p| Vector::new(p[0], p[1], p[2]))
        .collect();
    let params = VHACDParameters {
        resolution,
        max_convex_hulls: max_hulls,
        ..VHACDParameters::default()
    };
    let shape = SharedShape::convex_decomposition_with_params(&vertices, triangles, &params);
    let parts = shape.as_compound().map_or(0, |c| c.shapes().len());
    (parts > 0).then_some(shape)
}

/// A box body, for tests and simple objects.
pub fn box_body(size: Vector3<f64>, mass: f64, friction: f64) -> PhysicsBody {
    PhysicsBody {
        shape: SharedShape::cuboid(
            size.x as f32 / 2.0,
            size.y as f32 / 2.0,
            size.z as f32 / 2.0,
        ),
        mass,
        friction,
        restitution: 0.0,
    }
}
