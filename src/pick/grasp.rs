//! Grasps from an object's geometry (Alg. 6 step 6, first part): antipodal parallel-jaw
//! grasps across opposite faces of the model's bounding box — a box's faces, a cylinder's
//! sides (the library's model frames are bounding-box aligned, with round shapes about z) —
//! approached from above or from the side, and the first one the arm reaches without
//! collision.
//!
//! The tool frame is the gripper's: z the approach direction (out of the gripper, into the
//! object), y the direction the fingers close along.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::cell::Cell;
use crate::geometry::Mesh;
use crate::geometry::mesh_ops::MeshOps;
use crate::robot::{CollisionChecker, CollisionModel, IkOptions, IkSolver};

/// How grasps are generated and chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspOptions {
    /// The gripper's largest opening, m.
    pub max_opening: f64,
    /// Free space kept on each side of the object when the fingers open, m. Default 7.5 mm.
    pub clearance: f64,
    /// How deep the tool point reaches past the face the gripper approaches, m (or to the
    /// object's centre, when that is nearer). Default 1 cm: the fingertips reach about 1 cm
    /// beyond the tool point, and a flat object's grasp from above must stay clear of the
    /// table.
    pub depth: f64,
    /// Distance of the pre-grasp pose back along the approach, m. Default 10 cm.
    pub pregrasp_distance: f64,
    /// Approaches whose direction points upwards more than this (the z component of the
    /// unit approach vector in the world) are never tried: no grasp from below. Default 0.1.
    pub max_upward_approach: f64,
}

impl GraspOptions {
    /// Defaults for a gripper opening to `max_opening`.
    pub fn for_opening(max_opening: f64) -> Self {
        GraspOptions {
            max_opening,
            clearance: 0.0075,
            depth: 0.01,
            pregrasp_distance: 0.10,
            max_upward_approach: 0.1,
        }
    }
}

/// A grasp in the object's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grasp {
    /// `T_object_tool` at the grasp.
    pub tool_in_object: Isometry3<f64>,
    /// Distance between the faces the fingers close on, m.
    pub width: f64,
}

/// Antipodal grasps of `mesh` across each pair of opposite bounding-box faces narrower than
/// the gripper opens (less the clearance), approached along each of the four directions
/// perpendicular to the closing axis, both finger orientations.
pub fn antipodal_grasps(mesh: &Mesh, options: &GraspOptions) -> Vec<Grasp> {
    let Some(bounds) = mesh.bounds() else {
        return Vec::new();
    };
    let centre = Point3::from((bounds.min.coords + bounds.max.coords) / 2.0);
    let half = (bounds.max - bounds.min) / 2.0;
    let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    let mut out = Vec::new();
    for c in 0..3 {
        let width = 2.0 * half[c];
        if width + 2.0 * options.clearance > options.max_opening {
            continue;
        }
        for a in (0..3).filter(|&a| a != c) {
            for approach_sign in [1.0, -1.0] {
                for close_sign in [1.0, -1.0] {
                    let z = axes[a] * approach_sign;
                    let y = axes[c] * close_sign;
                    let x = y.cross(&z);
                    let rotation =
                        UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[
                            x, y, z,
                        ]));
                    // The tool sits `depth` past the face it enters through, at most at the
                    // centre.
                    let inset = (half[a] - options.depth).max(0.0);
                    let position = centre - z * inset;
                    out.push(Grasp {
                        tool_in_object: Isometry3::from_parts(
                            Translation3::from(position.coords),
                            rotation,
                        ),
                        width,
                    });
                }
            }
        }
    }
    out
}

/// A grasp the arm can execute.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedGrasp {
    /// The grasp.
    pub grasp: Grasp,
    /// `T_world_tool` at the grasp.
    pub tool_pose: Isometry3<f64>,
    /// Arm joints at the pre-grasp pose (backed off along the approach).
    pub pregrasp_joints: Vec<f64>,
    /// Arm joints at the grasp.
    pub grasp_joints: Vec<f64>,
}

/// What a grasp is checked against: `clear` for the pre-grasp (everything, the object to be
/// grasped included), `touching` for the grasp itself (everything but that object, which the
/// fingers reach around).
pub struct GraspWorlds {
    /// The world the pre-grasp must be clear of.
    pub clear: Arc<CollisionModel>,
    /// The world the grasp must be clear of.
    pub touching: Arc<CollisionModel>,
}

impl GraspWorlds {
    /// The cell's static world alone, for both.
    pub fn static_only(cell: &Cell) -> Self {
        GraspWorlds {
            clear: cell.collision.clone(),
            touching: cell.collision.clone(),
        }
    }
}

/// The first of `grasps` of the object at `object_pose` (world) whose pre-grasp and grasp
/// poses the arm reaches without collision, trying approaches from above first; `None`
/// when none is reachable.
pub fn plan_grasp(
    cell: &Cell,
    worlds: &GraspWorlds,
    object_pose: &Isometry3<f64>,
    grasps: &[Grasp],
    options: &GraspOptions,
) -> Option<PlannedGrasp> {
    plan_grasps(cell, worlds, object_pose, grasps, options).next()
}

/// Every one of `grasps` of the object at `object_pose` that the arm reaches without
/// collision (pre-grasp and grasp), approaches from above first, solved lazily.
pub fn plan_grasps<'a>(
    cell: &'a Cell,
    worlds: &'a GraspWorlds,
    object_pose: &Isometry3<f64>,
    grasps: &'a [Grasp],
    options: &'a GraspOptions,
) -> impl Iterator<Item = PlannedGrasp> + 'a {
    let mut ranked: Vec<(f64, &Grasp, Isometry3<f64>)> = grasps
        .iter()
        .map(|g| {
            let tool = object_pose * g.tool_in_object;
            let approach = tool.rotation * Vector3::z();
            (approach.z, g, tool)
        })
        .filter(|(up, _, _)| *up <= options.max_upward_approach)
        .collect();
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
    let ik = IkSolver::new(&cell.robot, cell.tool);
    let mut clear = CollisionChecker::new(cell.robot.clone(), worlds.clear.clone());
    let mut touching = CollisionChecker::new(cell.robot.clone(), worlds.touching.clone());
    ranked
        .into_iter()
        .enumerate()
        .filter_map(move |(k, (_, grasp, tool))| {
            let pregrasp = backed_off(&tool, options.pregrasp_distance);
            let (pregrasp_joints, grasp_joints) = reach_in_two(
                cell,
                &ik,
                (&pregrasp, &mut clear),
                (&tool, &mut touching),
                k as u64,
            )?;
            Some(PlannedGrasp {
                grasp: *grasp,
                tool_pose: tool,
                pregrasp_joints,
                grasp_joints,
            })
        })
}

/// Arm joints reaching `first` (IK from home) and then `second` (IK from the first
/// solution), each collision-free in its own checker — a pose backed off and the pose
/// itself; `None` when either is out of reach. `seed` varies the IK's restarts.
pub fn reach_in_two(
    cell: &Cell,
    ik: &IkSolver,
    first: (&Isometry3<f64>, &mut CollisionChecker),
    second: (&Isometry3<f64>, &mut CollisionChecker),
    seed: u64,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let options = IkOptions::default().with_seed(seed);
    let home = cell.full_configuration(&cell.home);
    let (first_pose, first_checker) = first;
    let a = ik.solve(&cell.robot, first_pose, &home, &options, |q| {
        first_checker.check(q).is_none()
    });
    if !a.success {
        return None;
    }
    let (second_pose, second_checker) = second;
    let b = ik.solve(&cell.robot, second_pose, &a.q, &options, |q| {
        second_checker.check(q).is_none()
    });
    b.success
        .then(|| (cell.arm_joints(&a.q), cell.arm_joints(&b.q)))
}

/// `tool` moved `distance` back along its approach (tool −z).
pub fn backed_off(tool: &Isometry3<f64>, distance: f64) -> Isometry3<f64> {
    let back = tool.rotation * Vector3::z() * -distance;
    Isometry3::from_parts(
        Translation3::from(tool.translation.vector + back),
        tool.rotation,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::box_mesh;

    #[test]
    fn grasps_close_across_faces_narrower_than_the_opening() {
        let mesh = box_mesh([0.06, 0.04, 0.10], [200, 0, 0]);
        let grasps = antipodal_grasps(&mesh, &GraspOptions::for_opening(0.08));
        // Closing along x (6 cm) and y (4 cm); z (10 cm) is too wide. Two approach axes ×
        // two signs × two finger orientations each.
        assert_eq!(grasps.len(), 16);
        for g in &grasps {
            let close = g.tool_in_object.rotation * Vector3::y();
            let approach = g.tool_in_object.rotation * Vector3::z();
            assert!(close.dot(&approach).abs() < 1e-12);
            let (axis, width) = if close.x.abs() > 0.99 {
                (0, 0.06)
            } else {
                assert!(close.y.abs() > 0.99, "{close}");
                (1, 0.04)
            };
            assert!((g.width - width).abs() < 1e-6, "axis {axis}");
            // The tool is 1 cm inside the face it enters through.
            let half = [0.03, 0.02, 0.05];
            let a = (0..3).find(|&i| approach[i].abs() > 0.99).unwrap();
            let reach = -g.tool_in_object.translation.vector[a] * approach[a].signum();
            assert!((reach - (half[a] - 0.01)).abs() < 1e-6);
        }
        // A 6 cm opening leaves the 6 cm face too little clearance, not the 4 cm one.
        let narrower = antipodal_grasps(&mesh, &GraspOptions::for_opening(0.06));
        assert_eq!(narrower.len(), 8);
        assert!(narrower.iter().all(|g| (g.width - 0.04).abs() < 1e-6));
    }
}
