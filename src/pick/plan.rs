//! Planning a pick-and-place before the arm moves: the grasp (pre-grasp and grasp by IK), a
//! free placement (pre-place and place, with the object in the gripper), and every motion
//! between them — collision-checked against the cell, the other estimated objects at their
//! poses and what the camera saw that nobody estimated, with the held object checked as part
//! of the arm while it is carried. Only a complete plan is returned.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::grasp::{
    GraspWorlds, PlannedGrasp, antipodal_grasps, backed_off, plan_grasps, reach_in_two,
};
use super::occupancy::Occupancy;
use super::{AttemptOutcome, KnownObject, ObjectGeometry, PickOptions, bounding_radius, vertex};
use crate::cell::Cell;
use crate::geometry::Mesh;
use crate::geometry::mesh_ops::MeshOps;
use crate::physics::{PhysicsBody, separation};
use crate::robot::collision::LinkShape;
use crate::robot::{CollisionChecker, CollisionModel, IkSolver, JointTrajectory, Obstacle};

/// Reachable grasps tried per plan: past four, a grasp that fails every placement is
/// followed by more of the same (the approaches are ranked, near ones alike).
const GRASPS_TRIED: usize = 4;

/// A released object closer than this to where it already is has not been moved, m.
const ALREADY_THERE: f64 = 0.05;

/// A place on the resting surface to put the object.
#[derive(Debug, Clone, PartialEq)]
pub struct Spot {
    /// Its name in replies (a `[[placements]]` name, or `"x,y"` for a point).
    pub name: String,
    /// x, y in the surface frame (from the surface's top centre), m.
    pub position: [f64; 2],
    /// Heading of the object's x axis in the surface plane, rad from the surface's x axis;
    /// `None` tries four turns of the object as it lies.
    pub yaw: Option<f64>,
}

/// What a plan is made from.
pub struct PlanInput<'a> {
    /// The cell.
    pub cell: &'a Cell,
    /// Arm joints where the motion starts.
    pub start: &'a [f64],
    /// The object to pick.
    pub target: &'a KnownObject,
    /// The other estimated objects.
    pub others: &'a [KnownObject],
    /// What the camera saw above the surface.
    pub occupancy: Option<&'a Occupancy>,
    /// Object meshes and bodies.
    pub geometry: &'a ObjectGeometry<'a>,
    /// How to pick.
    pub options: &'a PickOptions,
    /// Where the object may go, tried in order.
    pub spots: &'a [Spot],
    /// Reachable grasps passed over (a retry after a grasp that closed on nothing).
    pub skip_grasps: usize,
}

/// A planned pick-and-place.
#[derive(Debug, Clone)]
pub struct PickPlan {
    /// The spot's name.
    pub placement: String,
    /// Where the object is released, `T_world_object`.
    pub release_pose: Isometry3<f64>,
    /// Which reachable grasp (0 the first) the plan uses.
    pub grasp_index: usize,
    /// The motions, in the order they run.
    pub motions: Motions,
}

/// The motions of a pick-and-place, in the order they run.
#[derive(Debug, Clone)]
pub struct Motions {
    /// From the start to the pre-grasp.
    pub to_pregrasp: JointTrajectory,
    /// Pre-grasp to grasp.
    pub approach: JointTrajectory,
    /// Straight up with the object.
    pub lift: JointTrajectory,
    /// Above the placement.
    pub transfer: JointTrajectory,
    /// Down to the release.
    pub place: JointTrajectory,
    /// Back out after the release.
    pub retreat: JointTrajectory,
    /// Home.
    pub home: JointTrajectory,
    /// After a missed grasp: back to the pre-grasp, then home.
    pub abort: (JointTrajectory, JointTrajectory),
}

/// Why a spot does not take the object.
enum SpotRefused {
    /// Another object, or something seen, is there.
    Occupied,
    /// The arm cannot put it there.
    Unreachable,
    /// The object is already there.
    AlreadyThere,
}

/// An obstacle for `object` at its estimated pose, kept `estimate_margin` clear of.
pub(crate) fn obstacle(
    object: &KnownObject,
    geometry: &ObjectGeometry<'_>,
    options: &PickOptions,
) -> Option<Obstacle> {
    let body = geometry.bodies.get(&object.object_id)?;
    let mesh = geometry.meshes.get(&object.object_id.0)?;
    Some(
        Obstacle::new(
            format!("object {}", object.object_id.0),
            object.pose,
            body.shape.clone(),
            bounding_radius(mesh),
        )
        .with_margin(options.estimate_margin),
    )
}

/// `mesh`'s model-frame box at a pose, grown by a margin: asked of every observed point, so
/// the box and the inverse pose are computed once.
struct ObjectBox {
    to_model: Isometry3<f64>,
    min: Vector3<f64>,
    max: Vector3<f64>,
}

impl ObjectBox {
    /// The box of `mesh` at `pose`, `margin` larger on every side (`None` for an empty mesh).
    fn new(mesh: &Mesh, pose: &Isometry3<f64>, margin: f64) -> Option<Self> {
        let b = mesh.bounds()?;
        Some(ObjectBox {
            to_model: pose.inverse(),
            min: b.min.coords.add_scalar(-margin),
            max: b.max.coords.add_scalar(margin),
        })
    }

    /// Whether world point `p` is inside.
    fn contains(&self, p: &Point3<f64>) -> bool {
        let q = self.to_model * p;
        (0..3).all(|k| q[k] >= self.min[k] && q[k] <= self.max[k])
    }
}

/// Whether a point is inside `b` (`false` without a box).
fn inside(b: Option<&ObjectBox>, p: &Point3<f64>) -> bool {
    b.is_some_and(|b| b.contains(p))
}

/// Plans the whole pick-and-place of `input.target`, or says why there is none.
///
/// # Errors
/// Why no plan exists: no grasp, every spot occupied or out of reach, something resting on
/// the object, a motion that cannot be planned.
pub fn plan(input: &PlanInput<'_>) -> Result<PickPlan, AttemptOutcome> {
    let PlanInput {
        cell,
        target,
        others,
        occupancy,
        geometry,
        options,
        ..
    } = *input;
    let (Some(mesh), Some(body)) = (
        geometry.meshes.get(&target.object_id.0),
        geometry.bodies.get(&target.object_id),
    ) else {
        return Err(AttemptOutcome::NoGrasp);
    };
    // Everything seen but the target itself (the points within `target_margin` of its
    // estimated box): the others at their poses, and the clutter nobody estimated.
    let clutter = occupancy
        .and_then(|o| {
            let own = ObjectBox::new(mesh, &target.pose, options.target_margin);
            o.obstacle(|c| inside(own.as_ref(), c))
        })
        .map(|o| o.with_margin(options.estimate_margin));
    let around: Vec<Obstacle> = others
        .iter()
        .filter_map(|o| obstacle(o, geometry, options))
        .chain(clutter)
        .collect();
    let with_target = obstacle(target, geometry, options).into_iter();
    let worlds = GraspWorlds {
        clear: Arc::new(cell.collision.with(
            &cell.robot,
            around.iter().cloned().chain(with_target),
            [],
        )),
        touching: Arc::new(cell.collision.with(&cell.robot, around.iter().cloned(), [])),
    };
    if let Some(o) = occupancy
        && supports_something(o, mesh, &target.pose, options)
    {
        return Err(AttemptOutcome::Supporting);
    }
    let grasps = antipodal_grasps(mesh, &options.grasp);
    let (mut any_grasp, mut any_free, mut failure) = (false, false, None);
    let reachable = plan_grasps(cell, &worlds, &target.pose, &grasps, &options.grasp)
        .enumerate()
        .skip(input.skip_grasps)
        .take(GRASPS_TRIED);
    for (grasp_index, grasp) in reachable {
        any_grasp = true;
        // Carrying: the object moves with the tool, checked against the cell and the others.
        let attached = LinkShape {
            link: cell.tool,
            origin: grasp.grasp.tool_in_object.inverse(),
            shape: body.shape.clone(),
            radius: bounding_radius(mesh),
        };
        let carrying = Arc::new(cell.collision.with(
            &cell.robot,
            around.iter().cloned(),
            [attached],
        ));
        for spot in input.spots {
            let (release_pose, preplace, place) =
                match placement_joints(input, &carrying, &grasp, spot, mesh, body) {
                    Ok(found) => found,
                    Err(SpotRefused::Unreachable) => {
                        any_free = true;
                        continue;
                    }
                    Err(SpotRefused::Occupied | SpotRefused::AlreadyThere) => continue,
                };
            any_free = true;
            let poses = (&grasp, preplace.as_slice(), place.as_slice());
            match motions(cell, input.start, &worlds, &carrying, poses, options) {
                Ok(motions) => {
                    return Ok(PickPlan {
                        placement: spot.name.clone(),
                        release_pose,
                        grasp_index,
                        motions,
                    });
                }
                Err(reason) => failure = Some(reason),
            }
        }
    }
    Err(match (any_grasp, any_free, failure) {
        (false, _, _) => AttemptOutcome::NoGrasp,
        (true, _, Some(reason)) => AttemptOutcome::MotionFailed { reason },
        (true, false, None) => AttemptOutcome::PlacementOccupied,
        (true, true, None) => AttemptOutcome::NoPlacement,
    })
}

/// Whether the camera saw something above the object at `pose` (over its footprint, from
/// `target_margin` above its top to 30 cm): at least a voxel's worth of points.
pub(crate) fn supports_something(
    occupancy: &Occupancy,
    mesh: &Mesh,
    pose: &Isometry3<f64>,
    options: &PickOptions,
) -> bool {
    let (lo, hi) = world_bounds(mesh, pose);
    let above = occupancy
        .points
        .iter()
        .filter(|p| {
            p.x >= lo.x
                && p.x <= hi.x
                && p.y >= lo.y
                && p.y <= hi.y
                && p.z > hi.z + options.target_margin
                && p.z < hi.z + 0.3
        })
        .count();
    above >= occupancy.min_points
}

/// The world-axis box of `mesh` at `pose`.
fn world_bounds(mesh: &Mesh, pose: &Isometry3<f64>) -> (Point3<f64>, Point3<f64>) {
    let mut lo = Point3::from(Vector3::repeat(f64::INFINITY));
    let mut hi = Point3::from(Vector3::repeat(f64::NEG_INFINITY));
    for p in &mesh.positions {
        let w = pose * vertex(p);
        lo = lo.inf(&w);
        hi = hi.sup(&w);
    }
    (lo, hi)
}

/// The turns about the vertical tried at `spot`, rad: the one that gives the asked heading,
/// or four quarter turns of the object as it lies.
fn turns(spot: &Spot, surface: &Isometry3<f64>, object: &Isometry3<f64>) -> Vec<f64> {
    use std::f64::consts::{FRAC_PI_2, PI};
    match spot.yaw {
        None => vec![0.0, FRAC_PI_2, -FRAC_PI_2, PI],
        Some(yaw) => {
            let x = surface.rotation.inverse() * (object.rotation * Vector3::x());
            vec![yaw - x.y.atan2(x.x)]
        }
    }
}

/// Where the object is released (`T_world_object`) and the arm joints at the pre-place and
/// place poses.
type Placement = (Isometry3<f64>, Vec<f64>, Vec<f64>);

/// The release pose of the target over `spot` and the arm joints at the pre-place and place
/// poses, or why the spot does not take it.
fn placement_joints(
    input: &PlanInput<'_>,
    carrying: &Arc<CollisionModel>,
    grasp: &PlannedGrasp,
    spot: &Spot,
    mesh: &Mesh,
    body: &PhysicsBody,
) -> Result<Placement, SpotRefused> {
    let PlanInput {
        cell,
        target,
        options,
        ..
    } = *input;
    let surface = cell.config.surface_pose;
    let at = surface * Point3::new(spot.position[0], spot.position[1], 0.0);
    let bounds = mesh.bounds().ok_or(SpotRefused::Unreachable)?;
    let centre = Point3::from((bounds.min.coords + bounds.max.coords) / 2.0);
    let ik = IkSolver::new(&cell.robot, cell.tool);
    let mut checker = CollisionChecker::new(cell.robot.clone(), carrying.clone());
    let mut refused = SpotRefused::Unreachable;
    for (k, turn) in turns(spot, &surface, &target.pose).into_iter().enumerate() {
        let rotation =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn) * target.pose.rotation;
        // The object's lowest point `release_height` above the surface, its bounding-box
        // centre over the spot.
        let lowest = mesh
            .positions
            .iter()
            .map(|p| (rotation * vertex(p)).z)
            .fold(f64::INFINITY, f64::min);
        let offset = rotation * centre;
        let translation = Vector3::new(
            at.x - offset.x,
            at.y - offset.y,
            at.z + options.release_height - lowest,
        );
        let release = Isometry3::from_parts(Translation3::from(translation), rotation);
        if (release.translation.vector.xy() - target.pose.translation.vector.xy()).norm()
            < ALREADY_THERE
        {
            return Err(SpotRefused::AlreadyThere);
        }
        if !room_at(input, &release, mesh, body) {
            refused = SpotRefused::Occupied;
            continue;
        }
        let tool = release * grasp.grasp.tool_in_object;
        let above = Isometry3::from_parts(
            Translation3::from(tool.translation.vector + Vector3::z() * options.lift),
            tool.rotation,
        );
        // The same checker for both: the object is in the gripper all the way down.
        let mut second = checker.clone();
        if let Some((pre, place)) = reach_in_two(
            cell,
            &ik,
            (&above, &mut checker),
            (&tool, &mut second),
            100 + k as u64,
        ) {
            return Ok((release, pre, place));
        }
        refused = SpotRefused::Unreachable;
    }
    Err(refused)
}

/// Whether the object released at `release` keeps `placement_clearance` from every other
/// estimated object and from everything the camera saw there (the target's own points
/// excepted).
fn room_at(
    input: &PlanInput<'_>,
    release: &Isometry3<f64>,
    mesh: &Mesh,
    body: &PhysicsBody,
) -> bool {
    let PlanInput {
        target,
        others,
        occupancy,
        geometry,
        options,
        ..
    } = *input;
    let clear_of_objects = others.iter().all(|o| {
        let Some(other) = geometry.bodies.get(&o.object_id) else {
            return true;
        };
        separation(body, release, other, &o.pose).is_some_and(|d| d >= options.placement_clearance)
    });
    // Occupied voxels, as the arm's obstacles are: sparse returns (the flying pixels a depth
    // edge throws along the camera's rays) do not take a placement.
    let clear_of_seen = occupancy.is_none_or(|o| {
        let own = ObjectBox::new(mesh, &target.pose, options.target_margin);
        let there = ObjectBox::new(mesh, release, options.placement_clearance);
        o.centres(|p| inside(own.as_ref(), p) || !inside(there.as_ref(), p))
            .is_empty()
    });
    clear_of_objects && clear_of_seen
}

/// Every motion of the pick-and-place, planned from arm joints `start`, collision-checked.
fn motions(
    cell: &Cell,
    start: &[f64],
    worlds: &GraspWorlds,
    carrying: &Arc<CollisionModel>,
    (grasp, preplace, place): (&PlannedGrasp, &[f64], &[f64]),
    options: &PickOptions,
) -> Result<Motions, String> {
    let ik = IkSolver::new(&cell.robot, cell.tool);
    let mut clear = cell.planner_in(worlds.clear.clone());
    let mut touching = cell.planner_in(worlds.touching.clone());
    let mut carry = cell.planner_in(carrying.clone());
    let step = |what: &str, r: Result<JointTrajectory, crate::robot::PlanError>| {
        r.map_err(|e| format!("{what}: {e}"))
    };
    let to_pregrasp = step(
        "to the pre-grasp",
        cell.plan_move(&mut clear, start, &grasp.pregrasp_joints),
    )?;
    let approach = step(
        "approach",
        touching.plan_cartesian(&ik, &grasp.pregrasp_joints, &grasp.tool_pose),
    )?;
    let lifted = Isometry3::from_parts(
        Translation3::from(grasp.tool_pose.translation.vector + Vector3::z() * options.lift),
        grasp.tool_pose.rotation,
    );
    // Straight up: the object leaves its contacts, so the lift is checked without it.
    let lift = step(
        "lift",
        touching.plan_cartesian(&ik, &grasp.grasp_joints, &lifted),
    )?;
    let transfer = step(
        "transfer",
        cell.plan_move(&mut carry, lift.last_position(), preplace),
    )?;
    let place_pose = cell.tool_pose(place);
    let placing = step("place", carry.plan_cartesian(&ik, preplace, &place_pose))?;
    let retreat = step(
        "retreat",
        touching.plan_cartesian(
            &ik,
            placing.last_position(),
            &backed_off(&place_pose, options.lift),
        ),
    )?;
    let home = step(
        "home",
        cell.plan_move(&mut touching, retreat.last_position(), &cell.home),
    )?;
    let abort_back = step(
        "back off a missed grasp",
        touching.plan_cartesian(
            &ik,
            &grasp.grasp_joints,
            &backed_off(&grasp.tool_pose, options.grasp.pregrasp_distance),
        ),
    )?;
    let abort_home = step(
        "home after a missed grasp",
        cell.plan_move(&mut clear, abort_back.last_position(), &cell.home),
    )?;
    Ok(Motions {
        to_pregrasp,
        approach,
        lift,
        transfer,
        place: placing,
        retreat,
        home,
        abort: (abort_back, abort_home),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::box_mesh;

    fn occupancy(points: Vec<Point3<f64>>) -> Occupancy {
        Occupancy {
            voxel: 0.02,
            min_points: 3,
            points,
        }
    }

    #[test]
    fn an_object_with_something_seen_above_it_supports_it() {
        // A 10 × 6 × 4 cm box resting on the table at (0.5, 0, 0.02).
        let mesh = box_mesh([0.10, 0.06, 0.04], [0, 0, 0]);
        let pose = Isometry3::translation(0.5, 0.0, 0.02);
        let options = PickOptions::for_opening(0.14);
        let grid = |x: f64, y: f64, z: f64| -> Vec<Point3<f64>> {
            (0..4)
                .map(|i| Point3::new(x + 0.005 * f64::from(i), y, z))
                .collect()
        };
        // Its own top face does not count, nor what lies beside it.
        let own = grid(0.49, 0.0, 0.04);
        let beside = grid(0.60, 0.0, 0.08);
        assert!(!supports_something(
            &occupancy([own.clone(), beside.clone()].concat()),
            &mesh,
            &pose,
            &options
        ));
        // Something resting on it does.
        let on_top = grid(0.49, 0.01, 0.07);
        assert!(supports_something(
            &occupancy([own, beside, on_top].concat()),
            &mesh,
            &pose,
            &options
        ));
    }

    #[test]
    fn a_spot_with_a_heading_turns_the_object_to_it() {
        use std::f64::consts::FRAC_PI_2;
        let spot = |yaw| Spot {
            name: "s".into(),
            position: [0.0, 0.0],
            yaw,
        };
        let surface = Isometry3::translation(0.5, 0.0, 0.0);
        // Lying with its x axis along world y (heading ½π): heading 0 is a quarter turn back.
        let object = Isometry3::from_parts(
            Translation3::new(0.4, 0.1, 0.02),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2),
        );
        let turn = turns(&spot(Some(0.0)), &surface, &object);
        assert_eq!(turn.len(), 1);
        assert!((turn[0] + FRAC_PI_2).abs() < 1e-12);
        let turned = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn[0]) * object.rotation;
        assert!(((turned * Vector3::x()) - Vector3::x()).norm() < 1e-12);
        assert_eq!(turns(&spot(None), &surface, &object).len(), 4);
    }
}
