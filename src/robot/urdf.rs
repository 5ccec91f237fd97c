//! Reading and validating URDF files.
//!
//! urdf-rs parses the XML; everything it accepts is then checked here before anything builds
//! on it, because a robot description that is structurally wrong (two roots, a joint naming a
//! missing link, a NaN origin, a mimic of an unknown joint) must be an error that names the
//! element, never a panic or a silently wrong chain. Mesh files are found through
//! [`PackageResolver`] (`package://` paths included); collision meshes physcell reads (STL,
//! OBJ, PLY, COLLADA) become the links' collision shapes, and a mesh that is missing or in another
//! format is a warning: kinematics do not need it. xacro files are refused with the command
//! that expands them.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use urdf_rs::{Geometry, JointType, Robot};

use super::packages::PackageResolver;

/// What went wrong loading a URDF.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UrdfError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The XML is malformed or does not follow the URDF schema.
    #[error("{}: not a valid URDF: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser says.
        message: String,
    },
    /// The description parsed but is inconsistent.
    #[error("{}: {element}: {reason}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The offending element, e.g. `joint "elbow"` or `link "tool0"`.
        element: String,
        /// Why it is rejected.
        reason: String,
    },
}

/// A problem that does not stop the robot from loading.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UrdfWarning {
    /// The element it concerns, e.g. `link "forearm_link" collision 0`.
    pub element: String,
    /// What is wrong and what physcell does about it.
    pub message: String,
}

impl std::fmt::Display for UrdfWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.element, self.message)
    }
}

/// A URDF that passed validation, with the warnings found on the way.
#[derive(Debug, Clone)]
pub struct ValidatedUrdf {
    /// The file it came from (for messages and resolving relative mesh paths).
    pub path: PathBuf,
    /// The parsed description.
    pub robot: Robot,
    /// The root link (the one no joint has as child).
    pub root_link: String,
    /// The collision meshes physcell read, by the `filename` the URDF gives them.
    pub collision_meshes: BTreeMap<String, CollisionMesh>,
    /// Non-fatal problems.
    pub warnings: Vec<UrdfWarning>,
}

/// A collision mesh read from its file: the collision checker uses its convex hull.
#[derive(Clone)]
pub struct CollisionMesh {
    /// The file it was read from.
    pub path: PathBuf,
    /// Its vertices, in the mesh's frame and units (the URDF's `scale` is applied later).
    pub points: Vec<[f32; 3]>,
}

impl std::fmt::Debug for CollisionMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "CollisionMesh({}, {} points)",
            self.path.display(),
            self.points.len()
        )
    }
}

/// Collision mesh formats physcell reads.
const MESH_EXTENSIONS: [&str; 4] = ["stl", "obj", "ply", "dae"];

/// Reads and validates a URDF file, finding packages through the ROS search paths of the
/// environment and the folders above the file.
pub fn load_urdf(path: &Path) -> Result<ValidatedUrdf, UrdfError> {
    load_urdf_with(path, &PackageResolver::from_env(BTreeMap::new()))
}

/// [`load_urdf`] with `packages` to find `package://` meshes.
pub fn load_urdf_with(path: &Path, packages: &PackageResolver) -> Result<ValidatedUrdf, UrdfError> {
    let text = std::fs::read_to_string(path).map_err(|source| UrdfError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_urdf_with(&text, path, packages)
}

/// Parses and validates URDF text; `path` is used in messages and to resolve mesh files.
pub fn parse_urdf(text: &str, path: &Path) -> Result<ValidatedUrdf, UrdfError> {
    parse_urdf_with(text, path, &PackageResolver::from_env(BTreeMap::new()))
}

/// [`parse_urdf`] with `packages` to find `package://` meshes.
pub fn parse_urdf_with(
    text: &str,
    path: &Path,
    packages: &PackageResolver,
) -> Result<ValidatedUrdf, UrdfError> {
    // Expanded URDFs often keep the xacro namespace declaration: its elements are the sign.
    if path.extension().is_some_and(|e| e == "xacro") || text.contains("<xacro:") {
        return Err(UrdfError::Invalid {
            path: path.to_path_buf(),
            element: "robot".into(),
            reason: "is a xacro file: expand it to a URDF first, e.g. `xacro FILE > robot.urdf` \
                     (ROS: `ros-$ROS_DISTRO-xacro`; without ROS: `pip install xacro`)"
                .into(),
        });
    }
    let robot = urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let invalid = |element: String, reason: String| UrdfError::Invalid {
        path: path.to_path_buf(),
        element,
        reason,
    };
    if robot.links.is_empty() {
        return Err(invalid("robot".into(), "has no links".into()));
    }
    let mut link_names = HashSet::new();
    for link in &robot.links {
        if link.name.is_empty() {
            return Err(invalid("link".into(), "has an empty name".into()));
        }
        if !link_names.insert(link.name.as_str()) {
            return Err(invalid(
                format!("link {:?}", link.name),
                "is defined twice".into(),
            ));
        }
    }
    let mut joint_names = HashSet::new();
    let mut parent_of: HashMap<&str, &str> = HashMap::new();
    for joint in &robot.joints {
        let el = format!("joint {:?}", joint.name);
        if !joint_names.insert(joint.name.as_str()) {
            return Err(invalid(el, "is defined twice".into()));
        }
        for (role, link) in [("parent", &joint.parent.link), ("child", &joint.child.link)] {
            if !link_names.contains(link.as_str()) {
                return Err(invalid(
                    el.clone(),
                    format!("{role} link {link:?} does not exist"),
                ));
            }
        }
        if joint.parent.link == joint.child.link {
            return Err(invalid(el, "is its own parent".into()));
        }
        if let Some(previous) = parent_of.insert(&joint.child.link, &joint.name) {
            return Err(invalid(
                el,
                format!(
                    "link {:?} is already the child of joint {previous:?}",
                    joint.child.link
                ),
            ));
        }
        validate_joint_numbers(joint).map_err(|reason| invalid(el.clone(), reason))?;
    }
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|n| !parent_of.contains_key(n))
        .collect();
    let root_link = match roots.as_slice() {
        [root] => root.to_string(),
        [] => {
            return Err(invalid(
                "robot".into(),
                "has no root link (the joints form a cycle)".into(),
            ));
        }
        many => {
            return Err(invalid(
                "robot".into(),
                format!(
                    "has {} root links ({}); a URDF must be one tree",
                    many.len(),
                    many.join(", ")
                ),
            ));
        }
    };
    check_reachable(&robot, &root_link).map_err(|link| {
        invalid(
            format!("link {link:?}"),
            "is not connected to the root (cycle)".into(),
        )
    })?;
    validate_mimics(&robot).map_err(|(el, reason)| invalid(el, reason))?;

    let mut warnings = Vec::new();
    let mut collision_meshes = BTreeMap::new();
    for link in &robot.links {
        for (i, c) in link.collision.iter().enumerate() {
            let el = format!("link {:?} collision {i}", link.name);
            finite(&c.origin.xyz.0, "origin xyz")
                .and(finite(&c.origin.rpy.0, "origin rpy"))
                .and(validate_geometry(&c.geometry))
                .map_err(|reason| invalid(el.clone(), reason))?;
            let Geometry::Mesh { filename, .. } = &c.geometry else {
                continue;
            };
            match collision_mesh(filename, path, packages) {
                Ok(file) => {
                    collision_meshes.insert(filename.clone(), file);
                }
                Err(message) => warnings.push(UrdfWarning {
                    element: el,
                    message: format!("mesh {filename:?}: {message}; geometry skipped"),
                }),
            }
        }
        for (i, v) in link.visual.iter().enumerate() {
            // Visual meshes are not drawn; one that cannot be found is still worth a word.
            let Geometry::Mesh { filename, .. } = &v.geometry else {
                continue;
            };
            if let Err(message) = packages.resolve(filename, path) {
                warnings.push(UrdfWarning {
                    element: format!("link {:?} visual {i}", link.name),
                    message: format!("mesh {filename:?}: {message}"),
                });
            }
        }
    }
    for joint in &robot.joints {
        let movable = matches!(joint.joint_type, JointType::Revolute | JointType::Prismatic);
        if movable && joint.limit.velocity <= 0.0 && joint.mimic.is_none() {
            warnings.push(UrdfWarning {
                element: format!("joint {:?}", joint.name),
                message: format!(
                    "no velocity limit; planning uses {DEFAULT_VELOCITY_LIMIT} (rad/s or m/s)"
                ),
            });
        }
    }
    Ok(ValidatedUrdf {
        path: path.to_path_buf(),
        robot,
        root_link,
        collision_meshes,
        warnings,
    })
}

/// Velocity limit used for joints whose URDF gives none (many simulation URDFs set 0).
pub const DEFAULT_VELOCITY_LIMIT: f64 = 1.0;

fn finite(v: &[f64], what: &str) -> Result<(), String> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(format!("{what} {v:?} is not finite"))
    }
}

fn validate_joint_numbers(joint: &urdf_rs::Joint) -> Result<(), String> {
    finite(&joint.origin.xyz.0, "origin xyz")?;
    finite(&joint.origin.rpy.0, "origin rpy")?;
    match joint.joint_type {
        JointType::Fixed => return Ok(()),
        JointType::Revolute | JointType::Continuous | JointType::Prismatic => {}
        ref other => {
            return Err(format!(
                "joint type {other:?} is not supported (use revolute, continuous, prismatic or fixed)"
            ));
        }
    }
    finite(&joint.axis.xyz.0, "axis")?;
    let norm = joint.axis.xyz.0.iter().map(|a| a * a).sum::<f64>().sqrt();
    if norm < 1e-9 {
        return Err("axis is zero".into());
    }
    let l = &joint.limit;
    finite(&[l.lower, l.upper, l.velocity, l.effort], "limit")?;
    if joint.joint_type != JointType::Continuous && l.lower > l.upper {
        return Err(format!("limit lower {} > upper {}", l.lower, l.upper));
    }
    if l.velocity < 0.0 {
        return Err(format!("limit velocity {} is negative", l.velocity));
    }
    Ok(())
}

fn validate_geometry(g: &Geometry) -> Result<(), String> {
    let positive = |v: f64, what: &str| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(format!("{what} {v} must be > 0"))
        }
    };
    match g {
        Geometry::Box { size } => size.0.iter().try_for_each(|&s| positive(s, "box size")),
        Geometry::Cylinder { radius, length } | Geometry::Capsule { radius, length } => {
            positive(*radius, "radius")?;
            positive(*length, "length")
        }
        Geometry::Sphere { radius } => positive(*radius, "radius"),
        Geometry::Mesh { scale, .. } => scale.map_or(Ok(()), |s| finite(&s.0, "mesh scale")),
    }
}

/// Collision mesh `filename`, read, when it is found, in a format physcell reads and has
/// vertices.
fn collision_mesh(
    filename: &str,
    urdf: &Path,
    packages: &PackageResolver,
) -> Result<CollisionMesh, String> {
    let path = packages.resolve(filename, urdf)?;
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if !MESH_EXTENSIONS.contains(&extension.as_str()) {
        return Err(format!(
            "{} is not read (collision meshes: {})",
            path.display(),
            MESH_EXTENSIONS.join(", ")
        ));
    }
    let mesh = crate::geometry::mesh_io::load_mesh(&path)
        .map_err(|e| e.to_string())?
        .mesh;
    if mesh.positions.len() < 4 {
        return Err(format!("{}: fewer than 4 vertices", path.display()));
    }
    Ok(CollisionMesh {
        path,
        points: mesh.positions,
    })
}

fn check_reachable(robot: &Robot, root: &str) -> Result<(), String> {
    let mut children: HashMap<&str, Vec<&str>> = HashMap::new();
    for j in &robot.joints {
        children
            .entry(&j.parent.link)
            .or_default()
            .push(&j.child.link);
    }
    let mut seen = HashSet::from([root]);
    let mut stack = vec![root];
    while let Some(l) = stack.pop() {
        for &c in children.get(l).map(Vec::as_slice).unwrap_or(&[]) {
            if seen.insert(c) {
                stack.push(c);
            }
        }
    }
    match robot.links.iter().find(|l| !seen.contains(l.name.as_str())) {
        Some(l) => Err(l.name.clone()),
        None => Ok(()),
    }
}

fn validate_mimics(robot: &Robot) -> Result<(), (String, String)> {
    let by_name: HashMap<&str, &urdf_rs::Joint> =
        robot.joints.iter().map(|j| (j.name.as_str(), j)).collect();
    for j in &robot.joints {
        let Some(m) = &j.mimic else { continue };
        let el = format!("joint {:?}", j.name);
        let Some(master) = by_name.get(m.joint.as_str()) else {
            return Err((
                el,
                format!("mimics joint {:?}, which does not exist", m.joint),
            ));
        };
        if master.joint_type == JointType::Fixed || j.joint_type == JointType::Fixed {
            return Err((el, format!("mimic between {:?} and a fixed joint", m.joint)));
        }
        if master.mimic.is_some() {
            return Err((
                el,
                format!("mimics {:?}, which is itself a mimic joint", m.joint),
            ));
        }
        let mult = m.multiplier.unwrap_or(1.0);
        let off = m.offset.unwrap_or(0.0);
        if !(mult.is_finite() && off.is_finite()) {
            return Err((
                el,
                format!("mimic multiplier {mult} / offset {off} not finite"),
            ));
        }
    }
    Ok(())
}
