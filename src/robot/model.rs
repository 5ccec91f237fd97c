//! The robot as a flat kinematic tree, built once from a validated URDF.
//!
//! Links are stored in topological order (every parent before its children) and addressed by
//! [`LinkId`]; joint variables are addressed by index into one configuration vector. Names are
//! resolved once, here, so that forward kinematics, Jacobians and collision checks run over
//! plain arrays. `k` (the kinematics crate) keeps a mutex per node and is several times slower
//! than this layout; it serves as the independent reference in the tests and benchmarks.

use std::collections::HashMap;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use urdf_rs::JointType;

use super::urdf::{DEFAULT_VELOCITY_LIMIT, ValidatedUrdf};
use crate::geometry::isometry_from_xyz_rpy;

/// Index of a link in [`RobotModel::links`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct LinkId(pub u16);

/// How a joint moves its child link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rigid.
    Fixed,
    /// Rotation about the axis, within limits.
    Revolute,
    /// Rotation about the axis, unlimited.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

/// A joint value that follows another: `q = multiplier · q[variable] + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mimic {
    /// The driving variable.
    pub variable: usize,
    /// Gain.
    pub multiplier: f64,
    /// Offset (rad or m).
    pub offset: f64,
}

/// What drives a joint's position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointDrive {
    /// Rigid joint, no variable.
    None,
    /// An independent variable of the configuration vector.
    Variable(usize),
    /// A mimic of another variable.
    Mimic(Mimic),
}

/// The joint that connects a link to its parent.
#[derive(Debug, Clone)]
pub struct ParentJoint {
    /// Joint name from the URDF.
    pub name: String,
    /// Its kind.
    pub kind: JointKind,
    /// The parent link.
    pub parent: LinkId,
    /// `T_parent_joint` at zero position.
    pub origin: Isometry3<f64>,
    /// Unit axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// What sets its position.
    pub drive: JointDrive,
}

impl ParentJoint {
    /// `T_parent_child` for joint position `q`: the origin, then the joint's motion.
    #[inline]
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Fixed => self.origin,
            _ => self.origin * self.motion(q),
        }
    }

    /// The joint's own motion at position `q`, in the joint frame.
    #[inline]
    pub fn motion(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Fixed => Isometry3::identity(),
            JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&self.axis, q),
            ),
            JointKind::Prismatic => Isometry3::from_parts(
                Translation3::from(self.axis.into_inner() * q),
                UnitQuaternion::identity(),
            ),
        }
    }

    /// This joint's position given the configuration vector (0 for fixed joints).
    #[inline]
    pub fn position(&self, q: &[f64]) -> f64 {
        match self.drive {
            JointDrive::None => 0.0,
            JointDrive::Variable(i) => q[i],
            JointDrive::Mimic(m) => m.multiplier * q[m.variable] + m.offset,
        }
    }
}

/// One link.
#[derive(Debug, Clone)]
pub struct Link {
    /// Name from the URDF.
    pub name: String,
    /// The joint to the parent; `None` for the root.
    pub joint: Option<ParentJoint>,
}

/// One independent joint variable.
#[derive(Debug, Clone)]
pub struct Variable {
    /// Joint name.
    pub name: String,
    /// Kind (revolute, continuous or prismatic).
    pub kind: JointKind,
    /// The link the joint moves.
    pub link: LinkId,
    /// Lower limit (−∞ for continuous joints).
    pub lower: f64,
    /// Upper limit (+∞ for continuous joints).
    pub upper: f64,
    /// Velocity limit from the URDF (or [`DEFAULT_VELOCITY_LIMIT`] where it gives none).
    pub max_velocity: f64,
}

impl Variable {
    /// Clamps a value into the joint's limits.
    #[inline]
    pub fn clamp(&self, v: f64) -> f64 {
        v.clamp(self.lower, self.upper)
    }

    /// A finite range to sample from: the limits, or [−π, π] for continuous joints.
    pub fn sampling_range(&self) -> (f64, f64) {
        let lo = if self.lower.is_finite() {
            self.lower
        } else {
            -std::f64::consts::PI
        };
        let hi = if self.upper.is_finite() {
            self.upper
        } else {
            std::f64::consts::PI
        };
        (lo, hi)
    }
}

/// The kinematic tree of a robot.
#[derive(Debug, Clone)]
pub struct RobotModel {
    /// Robot name from the URDF.
    pub name: String,
    /// Links, parents before children; `links[0]` is the root.
    pub links: Vec<Link>,
    /// Independent joint variables, in URDF order.
    pub variables: Vec<Variable>,
    link_index: HashMap<String, LinkId>,
    variable_index: HashMap<String, usize>,
}

impl RobotModel {
    /// Builds the tree from a validated URDF.
    pub fn from_urdf(urdf: &ValidatedUrdf) -> Self {
        let robot = &urdf.robot;
        let joint_of_child: HashMap<&str, &urdf_rs::Joint> = robot
            .joints
            .iter()
            .map(|j| (j.child.link.as_str(), j))
            .collect();
        let mut children: HashMap<&str, Vec<&str>> = HashMap::new();
        for j in &robot.joints {
            children
                .entry(j.parent.link.as_str())
                .or_default()
                .push(j.child.link.as_str());
        }
        // Breadth-first from the root: parents precede children.
        let mut order = vec![urdf.root_link.as_str()];
        let mut head = 0;
        while head < order.len() {
            if let Some(c) = children.get(order[head]) {
                order.extend(c.iter().copied());
            }
            head += 1;
        }
        let link_index: HashMap<String, LinkId> = order
            .iter()
            .enumerate()
            .map(|(i, n)| (n.to_string(), LinkId(i as u16)))
            .collect();

        // Variables in URDF joint order: movable, non-mimic joints.
        let mut variables = Vec::new();
        let mut variable_index = HashMap::new();
        for j in &robot.joints {
            let kind = joint_kind(&j.joint_type);
            if kind == JointKind::Fixed || j.mimic.is_some() {
                continue;
            }
            let (lower, upper) = if kind == JointKind::Continuous {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                (j.limit.lower, j.limit.upper)
            };
            let max_velocity = if j.limit.velocity > 0.0 {
                j.limit.velocity
            } else {
                DEFAULT_VELOCITY_LIMIT
            };
            variable_index.insert(j.name.clone(), variables.len());
            variables.push(Variable {
                name: j.name.clone(),
                kind,
                link: link_index[&j.child.link],
                lower,
                upper,
                max_velocity,
            });
        }

        let links = order
            .iter()
            .map(|&name| {
                let joint = joint_of_child.get(name).map(|j| {
                    let kind = joint_kind(&j.joint_type);
                    let drive = if kind == JointKind::Fixed {
                        JointDrive::None
                    } else if let Some(m) = &j.mimic {
                        JointDrive::Mimic(Mimic {
                            variable: variable_index[&m.joint],
                            multiplier: m.multiplier.unwrap_or(1.0),
                            offset: m.offset.unwrap_or(0.0),
                        })
                    } else {
                        JointDrive::Variable(variable_index[&j.name])
                    };
                    let axis = Unit::try_new(Vector3::from(j.axis.xyz.0), 1e-12)
                        .unwrap_or_else(Vector3::x_axis);
                    ParentJoint {
                        name: j.name.clone(),
                        kind,
                        parent: link_index[&j.parent.link],
                        origin: isometry_from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0),
                        axis,
                        drive,
                    }
                });
                Link {
                    name: name.to_string(),
                    joint,
                }
            })
            .collect();
        RobotModel {
            name: robot.name.clone(),
            links,
            variables,
            link_index,
            variable_index,
        }
    }

    /// Number of independent joint variables.
    pub fn dof(&self) -> usize {
        self.variables.len()
    }

    /// Resolves a link name.
    pub fn link_id(&self, name: &str) -> Option<LinkId> {
        self.link_index.get(name).copied()
    }

    /// Resolves a variable (joint) name.
    pub fn variable_index(&self, name: &str) -> Option<usize> {
        self.variable_index.get(name).copied()
    }

    /// The link's name.
    pub fn link_name(&self, id: LinkId) -> &str {
        &self.links[id.0 as usize].name
    }

    /// The parent link, `None` for the root.
    pub fn parent(&self, id: LinkId) -> Option<LinkId> {
        self.links[id.0 as usize].joint.as_ref().map(|j| j.parent)
    }

    /// Links from the root to `tip`, root first.
    pub fn path_to(&self, tip: LinkId) -> Vec<LinkId> {
        let mut path = vec![tip];
        let mut cur = tip;
        while let Some(p) = self.parent(cur) {
            path.push(p);
            cur = p;
        }
        path.reverse();
        path
    }

    /// A configuration with every variable at 0 clamped into its limits.
    pub fn neutral_configuration(&self) -> Vec<f64> {
        self.variables.iter().map(|v| v.clamp(0.0)).collect()
    }

    /// World poses (`T_root_link`) of every link for configuration `q`, written into `out`
    /// (length = number of links). Allocation-free.
    pub fn link_poses_into(&self, q: &[f64], out: &mut [Isometry3<f64>]) {
        debug_assert_eq!(q.len(), self.dof());
        for (i, link) in self.links.iter().enumerate() {
            out[i] = match &link.joint {
                None => Isometry3::identity(),
                Some(j) => out[j.parent.0 as usize] * j.transform(j.position(q)),
            };
        }
    }

    /// World poses of every link for configuration `q`.
    pub fn link_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut out = vec![Isometry3::identity(); self.links.len()];
        self.link_poses_into(q, &mut out);
        out
    }

    /// Forward kinematics of one link: `T_root_link` for configuration `q`.
    pub fn link_pose(&self, q: &[f64], link: LinkId) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        let mut cur = link;
        // Walk up, composing child transforms on the left of what is below them.
        while let Some(j) = &self.links[cur.0 as usize].joint {
            pose = j.transform(j.position(q)) * pose;
            cur = j.parent;
        }
        pose
    }

    /// The default end-effector link: one named `tool0`, `flange` or `ee_link` if present,
    /// otherwise the link at the end of the longest chain of revolute joints (ties: the first).
    pub fn default_tip(&self) -> LinkId {
        for name in ["flange", "tool0", "ee_link"] {
            if let Some(id) = self.link_id(name) {
                return id;
            }
        }
        let mut best = (0usize, LinkId(0));
        let mut revolute_depth = vec![0usize; self.links.len()];
        for (i, link) in self.links.iter().enumerate() {
            if let Some(j) = &link.joint {
                let rotates = matches!(j.drive, JointDrive::Variable(_))
                    && matches!(j.kind, JointKind::Revolute | JointKind::Continuous);
                revolute_depth[i] = revolute_depth[j.parent.0 as usize] + rotates as usize;
                if rotates && revolute_depth[i] > best.0 {
                    best = (revolute_depth[i], LinkId(i as u16));
                }
            }
        }
        best.1
    }

    /// The independent variables that move `tip`, root first.
    pub fn variables_to(&self, tip: LinkId) -> Vec<usize> {
        self.path_to(tip)
            .iter()
            .filter_map(|&l| match self.links[l.0 as usize].joint.as_ref()?.drive {
                JointDrive::Variable(v) => Some(v),
                _ => None,
            })
            .collect()
    }
}

fn joint_kind(t: &JointType) -> JointKind {
    match t {
        JointType::Revolute => JointKind::Revolute,
        JointType::Continuous => JointKind::Continuous,
        JointType::Prismatic => JointKind::Prismatic,
        _ => JointKind::Fixed,
    }
}
