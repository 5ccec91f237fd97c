//! Collision checking with parry: the arm against itself and against the cell's static boxes,
//! for single configurations and along trajectories.
//!
//! Self-collision skips pairs of links that are rigidly joined (fixed joints) or adjacent
//! across one movable joint: their shapes overlap at the joint by construction. The root's
//! rigid group (the mounted base) is not checked against the environment it stands on.

use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};
use parry3d::math::Pose;
use parry3d::query;
use parry3d::shape::SharedShape;
use urdf_rs::Geometry;

use super::model::{JointDrive, JointKind, LinkId, RobotModel};
use super::urdf::ValidatedUrdf;
use crate::geometry::{isometry_from_xyz_rpy, to_glam_pose};

/// A collision shape attached to a link.
#[derive(Clone)]
pub struct LinkShape {
    /// The link it moves with.
    pub link: LinkId,
    /// `T_link_shape` (parry's cylinder axis is y; URDF's is z — the fix is folded in here).
    pub origin: Isometry3<f64>,
    /// The shape.
    pub shape: SharedShape,
    /// Radius of a sphere about the shape origin that contains the shape.
    pub radius: f64,
}

/// A static obstacle in the world frame.
#[derive(Clone)]
pub struct Obstacle {
    /// Name used in reports.
    pub name: String,
    /// `T_world_obstacle`.
    pub pose: Isometry3<f64>,
    /// The shape.
    pub shape: SharedShape,
    /// Bounding-sphere radius about the pose origin.
    pub radius: f64,
    /// Closer than this counts as a collision, m (0: only touching does). Objects whose pose
    /// is an estimate get a few millimetres, so that an error that size does not touch them.
    pub margin: f64,
    parry_pose: Pose,
}

impl Obstacle {
    /// Any parry shape at `pose`, contained in a sphere of `radius` about the pose's origin.
    pub fn new(
        name: impl Into<String>,
        pose: Isometry3<f64>,
        shape: SharedShape,
        radius: f64,
    ) -> Self {
        Obstacle {
            name: name.into(),
            pose,
            shape,
            radius,
            margin: 0.0,
            parry_pose: to_glam_pose(&pose),
        }
    }

    /// The same obstacle, kept `margin` metres clear of.
    pub fn with_margin(mut self, margin: f64) -> Self {
        self.margin = margin;
        self
    }

    /// A box of full size `size` centred at `pose`.
    pub fn cuboid(name: impl Into<String>, pose: Isometry3<f64>, size: [f64; 3]) -> Self {
        let h = [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0];
        Obstacle {
            name: name.into(),
            pose,
            shape: SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32),
            radius: (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt(),
            margin: 0.0,
            parry_pose: to_glam_pose(&pose),
        }
    }
}

/// A detected contact.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Collision {
    /// Two links of the robot.
    SelfCollision {
        /// First link.
        a: String,
        /// Second link.
        b: String,
    },
    /// A link and a static obstacle.
    Environment {
        /// The link.
        link: String,
        /// The obstacle.
        obstacle: String,
    },
}

impl std::fmt::Display for Collision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Collision::SelfCollision { a, b } => write!(f, "link {a:?} collides with link {b:?}"),
            Collision::Environment { link, obstacle } => {
                write!(f, "link {link:?} collides with obstacle {obstacle:?}")
            }
        }
    }
}

/// The robot's collision geometry and the static world, shared read-only.
pub struct CollisionModel {
    shapes: Vec<LinkShape>,
    self_pairs: Vec<(u16, u16)>,
    env_shapes: Vec<u16>,
    obstacles: Vec<Obstacle>,
    /// Per shape: (variable, lever arm in m per unit of joint motion) for every variable that
    /// moves it, used to bound how far the shape can travel between two configurations.
    levers: Vec<Vec<(usize, f64)>>,
}

impl CollisionModel {
    /// Collects the collision shapes of a URDF (primitives, and the convex hulls of the meshes
    /// its loader read; it warned about the others) and the static obstacles.
    pub fn new(model: &RobotModel, urdf: &ValidatedUrdf, obstacles: Vec<Obstacle>) -> Self {
        let mut shapes = Vec::new();
        for link in &urdf.robot.links {
            let id = model.link_id(&link.name).expect("validated link");
            for c in &link.collision {
                let origin = isometry_from_xyz_rpy(c.origin.xyz.0, c.origin.rpy.0);
                if let Some((shape, fix, radius)) = link_shape(&c.geometry, urdf) {
                    shapes.push(LinkShape {
                        link: id,
                        origin: origin * fix,
                        shape,
                        radius,
                    });
                }
            }
        }
        let group = rigid_groups(model);
        let adjacent = |a: LinkId, b: LinkId| {
            let (ga, gb) = (group[a.0 as usize], group[b.0 as usize]);
            ga == gb
                || group_parent(model, &group, ga) == Some(gb)
                || group_parent(model, &group, gb) == Some(ga)
        };
        let mut self_pairs = Vec::new();
        for i in 0..shapes.len() {
            for j in i + 1..shapes.len() {
                if !adjacent(shapes[i].link, shapes[j].link) {
                    self_pairs.push((i as u16, j as u16));
                }
            }
        }
        let root_group = group[0];
        let env_shapes = (0..shapes.len())
            .filter(|&i| group[shapes[i].link.0 as usize] != root_group)
            .map(|i| i as u16)
            .collect();
        let levers = shapes.iter().map(|s| lever_arms(model, s)).collect();
        CollisionModel {
            shapes,
            self_pairs,
            env_shapes,
            obstacles,
            levers,
        }
    }

    /// This model with `obstacles` added to the static world and `attached` shapes moving with
    /// their links: what a pick-and-place plans in, the objects around the one picked as
    /// obstacles and the picked one in the gripper. An attached shape is checked against
    /// the obstacles only (it touches the fingers holding it by construction).
    pub fn with(
        &self,
        robot: &RobotModel,
        obstacles: impl IntoIterator<Item = Obstacle>,
        attached: impl IntoIterator<Item = LinkShape>,
    ) -> CollisionModel {
        let mut out = CollisionModel {
            shapes: self.shapes.clone(),
            self_pairs: self.self_pairs.clone(),
            env_shapes: self.env_shapes.clone(),
            obstacles: self.obstacles.clone(),
            levers: self.levers.clone(),
        };
        out.obstacles.extend(obstacles);
        for shape in attached {
            out.env_shapes.push(out.shapes.len() as u16);
            out.levers.push(lever_arms(robot, &shape));
            out.shapes.push(shape);
        }
        out
    }

    /// The robot's shapes.
    pub fn shapes(&self) -> &[LinkShape] {
        &self.shapes
    }

    /// The static obstacles.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Number of link pairs checked for self-collision.
    pub fn self_pair_count(&self) -> usize {
        self.self_pairs.len()
    }

    /// An upper bound on how far any point of any shape moves between configurations `a` and
    /// `b` when the arm moves linearly in joint space from one to the other (m).
    pub fn max_displacement(&self, a: &[f64], b: &[f64]) -> f64 {
        self.levers
            .iter()
            .map(|l| {
                l.iter()
                    .map(|&(v, arm)| arm * (a[v] - b[v]).abs())
                    .sum::<f64>()
            })
            .fold(0.0, f64::max)
    }
}

/// A per-thread checker: the shared model plus reusable buffers (no allocation per check).
#[derive(Clone)]
pub struct CollisionChecker {
    robot: Arc<RobotModel>,
    world: Arc<CollisionModel>,
    link_poses: Vec<Isometry3<f64>>,
    shape_poses: Vec<(Pose, Vector3<f64>)>,
    interp: Vec<f64>,
}

/// Where along a motion the first collision is.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionCollision {
    /// Index of the waypoint segment (`path[i] → path[i+1]`) where it happens.
    pub segment: usize,
    /// Fraction along that segment in [0, 1].
    pub fraction: f64,
    /// What collides.
    pub collision: Collision,
}

impl CollisionChecker {
    /// A checker over a robot and its collision world.
    pub fn new(robot: Arc<RobotModel>, world: Arc<CollisionModel>) -> Self {
        let n_links = robot.links.len();
        let n_shapes = world.shapes.len();
        let dof = robot.dof();
        CollisionChecker {
            robot,
            world,
            link_poses: vec![Isometry3::identity(); n_links],
            shape_poses: vec![(Pose::IDENTITY, Vector3::zeros()); n_shapes],
            interp: vec![0.0; dof],
        }
    }

    /// The collision world.
    pub fn world(&self) -> &Arc<CollisionModel> {
        &self.world
    }

    /// The first collision at configuration `q`, if any.
    pub fn check(&mut self, q: &[f64]) -> Option<Collision> {
        self.robot.link_poses_into(q, &mut self.link_poses);
        for (s, out) in self.world.shapes.iter().zip(self.shape_poses.iter_mut()) {
            let pose = self.link_poses[s.link.0 as usize] * s.origin;
            *out = (to_glam_pose(&pose), pose.translation.vector);
        }
        let shapes = &self.world.shapes;
        for &i in &self.world.env_shapes {
            let (pose, centre) = &self.shape_poses[i as usize];
            let s = &shapes[i as usize];
            for o in &self.world.obstacles {
                if (centre - o.pose.translation.vector).norm() > s.radius + o.radius + o.margin {
                    continue;
                }
                let hit = if o.margin > 0.0 {
                    closer_than(pose, &s.shape, &o.parry_pose, &o.shape, o.margin)
                } else {
                    intersects(pose, &s.shape, &o.parry_pose, &o.shape)
                };
                if hit {
                    return Some(Collision::Environment {
                        link: self.robot.link_name(s.link).to_string(),
                        obstacle: o.name.clone(),
                    });
                }
            }
        }
        for &(i, j) in &self.world.self_pairs {
            let (a, b) = (&shapes[i as usize], &shapes[j as usize]);
            let (pa, ca) = &self.shape_poses[i as usize];
            let (pb, cb) = &self.shape_poses[j as usize];
            if (ca - cb).norm() > a.radius + b.radius {
                continue;
            }
            if intersects(pa, &a.shape, pb, &b.shape) {
                return Some(Collision::SelfCollision {
                    a: self.robot.link_name(a.link).to_string(),
                    b: self.robot.link_name(b.link).to_string(),
                });
            }
        }
        None
    }

    /// Checks the straight joint-space motion through `path` (configurations in order) at a
    /// resolution that guarantees no point of the robot moves more than `resolution` metres
    /// between two checked configurations.
    pub fn check_path(
        &mut self,
        path: &[Vec<f64>],
        resolution: f64,
    ) -> Result<(), MotionCollision> {
        if let Some(first) = path.first()
            && let Some(collision) = self.check(first)
        {
            return Err(MotionCollision {
                segment: 0,
                fraction: 0.0,
                collision,
            });
        }
        let mut since_check = 0.0;
        for (seg, pair) in path.windows(2).enumerate() {
            let (a, b) = (&pair[0], &pair[1]);
            let step = self.world.max_displacement(a, b);
            let last = seg + 2 == path.len();
            if since_check + step <= resolution && !last {
                since_check += step;
                continue;
            }
            // `a` was skipped: check it, then subdivide this segment so that consecutive
            // checked configurations are at most `resolution` apart.
            if since_check > 0.0 {
                self.check_interpolated(a, b, 0.0)
                    .map_err(|c| MotionCollision {
                        segment: seg,
                        fraction: 0.0,
                        collision: c,
                    })?;
            }
            let n = (step / resolution).ceil().max(1.0) as usize;
            for k in 1..=n {
                let f = k as f64 / n as f64;
                self.check_interpolated(a, b, f)
                    .map_err(|c| MotionCollision {
                        segment: seg,
                        fraction: f,
                        collision: c,
                    })?;
            }
            since_check = 0.0;
        }
        Ok(())
    }

    fn check_interpolated(&mut self, a: &[f64], b: &[f64], f: f64) -> Result<(), Collision> {
        let mut q = std::mem::take(&mut self.interp);
        for (v, out) in q.iter_mut().enumerate() {
            *out = a[v] + (b[v] - a[v]) * f;
        }
        let hit = self.check(&q);
        self.interp = q;
        hit.map_or(Ok(()), Err)
    }
}

/// Whether two shapes are closer than `margin` (an unsupported pair counts, as in
/// [`intersects`]).
fn closer_than(p1: &Pose, s1: &SharedShape, p2: &Pose, s2: &SharedShape, margin: f64) -> bool {
    query::distance(p1, s1.as_ref(), p2, s2.as_ref())
        .map_or(true, |d| f64::from(d.distance) <= margin)
}

fn intersects(p1: &Pose, s1: &SharedShape, p2: &Pose, s2: &SharedShape) -> bool {
    // Primitive pairs are all supported by parry's default dispatcher; an unsupported pair
    // would be a programming error in `link_shape`, so treat it as a collision (fail safe).
    query::intersection_test(p1, s1.as_ref(), p2, s2.as_ref()).map_or(true, |r| r.intersecting)
}

/// The parry shape for a URDF collision element, the fix-up transform from URDF's to parry's
/// axis convention, and a bounding radius: a primitive, or the convex hull of a mesh the URDF
/// loader read (`None` for one it could not, which it warned about).
fn link_shape(g: &Geometry, urdf: &ValidatedUrdf) -> Option<(SharedShape, Isometry3<f64>, f64)> {
    let z_to_y = isometry_from_xyz_rpy([0.0; 3], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
    Some(match g {
        Geometry::Box { size } => {
            let h = [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0];
            let r = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
            (
                SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32),
                Isometry3::identity(),
                r,
            )
        }
        Geometry::Cylinder { radius, length } => {
            let r = (radius * radius + length * length / 4.0).sqrt();
            (
                SharedShape::cylinder((*length / 2.0) as f32, *radius as f32),
                z_to_y,
                r,
            )
        }
        Geometry::Capsule { radius, length } => (
            SharedShape::capsule_y((*length / 2.0) as f32, *radius as f32),
            z_to_y,
            length / 2.0 + radius,
        ),
        Geometry::Sphere { radius } => (
            SharedShape::ball(*radius as f32),
            Isometry3::identity(),
            *radius,
        ),
        Geometry::Mesh { filename, scale } => {
            let mesh = urdf.collision_meshes.get(filename)?;
            let k = scale.map_or([1.0; 3], |s| s.0);
            let points: Vec<parry3d::math::Vector> = mesh
                .points
                .iter()
                .map(|p| {
                    parry3d::math::Vector::new(
                        (f64::from(p[0]) * k[0]) as f32,
                        (f64::from(p[1]) * k[1]) as f32,
                        (f64::from(p[2]) * k[2]) as f32,
                    )
                })
                .collect();
            let radius = points
                .iter()
                .map(|p| f64::from(p.length()))
                .fold(0.0, f64::max);
            (
                SharedShape::convex_hull(&points)?,
                Isometry3::identity(),
                radius,
            )
        }
    })
}

/// Group id per link: links joined by fixed joints share their parent's group.
fn rigid_groups(model: &RobotModel) -> Vec<usize> {
    let mut group = vec![0usize; model.links.len()];
    for (i, link) in model.links.iter().enumerate() {
        group[i] = match &link.joint {
            Some(j) if j.kind == JointKind::Fixed => group[j.parent.0 as usize],
            _ => i,
        };
    }
    group
}

/// The group above a group's head link (across its movable joint).
fn group_parent(model: &RobotModel, group: &[usize], g: usize) -> Option<usize> {
    model.links[g]
        .joint
        .as_ref()
        .map(|j| group[j.parent.0 as usize])
}

/// For each variable moving `shape`: how far (m) a point of the shape can move per unit of
/// that variable. For a revolute joint it is the largest distance from the joint origin to
/// the shape (bounded by the chain of link offsets plus the shape's radius); for a prismatic
/// joint it is 1.
fn lever_arms(model: &RobotModel, shape: &LinkShape) -> Vec<(usize, f64)> {
    let mut out: Vec<(usize, f64)> = Vec::new();
    // Distance from the current link's frame origin to the farthest shape point.
    let mut reach = shape.origin.translation.vector.norm() + shape.radius;
    let mut cur = shape.link;
    while let Some(j) = &model.links[cur.0 as usize].joint {
        let (var, gain) = match j.drive {
            JointDrive::Variable(v) => (Some(v), 1.0),
            JointDrive::Mimic(m) => (Some(m.variable), m.multiplier.abs()),
            JointDrive::None => (None, 0.0),
        };
        if let Some(v) = var {
            let arm = if j.kind == JointKind::Prismatic {
                1.0
            } else {
                reach
            } * gain;
            match out.iter_mut().find(|(w, _)| *w == v) {
                Some(e) => e.1 += arm,
                None => out.push((v, arm)),
            }
        }
        reach += j.origin.translation.vector.norm();
        if j.kind == JointKind::Prismatic
            && let Some(v) = var
        {
            let var = &model.variables[v];
            reach += var.lower.abs().max(var.upper.abs()) * gain;
        }
        cur = j.parent;
    }
    out
}
