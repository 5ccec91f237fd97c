//! Grasps planned on the built-in cell: an object on the table is grasped from above, the
//! arm reaches the grasp and pre-grasp without collision, and an object out of reach gets
//! no grasp.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::geometry::primitives::box_mesh;
use physcell::pick::grasp::{GraspOptions, GraspWorlds, antipodal_grasps, plan_grasp};

#[test]
fn a_box_on_the_table_is_grasped_from_above_within_reach() {
    let f = crate::common::builtin_world();
    let cell = &f.cell;
    let opening = 2.0 * cell.robot.variables[cell.gripper_variable].upper;
    let options = GraspOptions::for_opening(opening);
    let mesh = box_mesh([0.05, 0.03, 0.12], [10, 120, 200]);
    let grasps = antipodal_grasps(&mesh, &options);
    assert!(!grasps.is_empty());
    // Lying on its side on the table, in the middle of the resting area.
    let surface = cell.config.surface_pose;
    let pose = surface
        * Isometry3::from_parts(
            Translation3::new(0.02, -0.05, 0.015),
            UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.3),
        );
    let planned = plan_grasp(
        cell,
        &GraspWorlds::static_only(cell),
        &pose,
        &grasps,
        &options,
    )
    .expect("a reachable grasp");
    let approach = planned.tool_pose.rotation * Vector3::z();
    assert!(approach.z < -0.99, "from above: {approach}");
    for (joints, target) in [
        (&planned.grasp_joints, planned.tool_pose),
        (&planned.pregrasp_joints, {
            let mut t = planned.tool_pose;
            t.translation.vector -= approach * options.pregrasp_distance;
            t
        }),
    ] {
        let reached = cell
            .robot
            .link_pose(&cell.full_configuration(joints), cell.tool);
        assert!((reached.translation.vector - target.translation.vector).norm() < 1e-4);
        assert!(reached.rotation.angle_to(&target.rotation) < 1e-3);
        assert!(
            cell.collision_checker()
                .check(&cell.full_configuration(joints))
                .is_none()
        );
    }
    assert!(planned.grasp.width <= opening - 2.0 * options.clearance);

    let far = Isometry3::translation(3.0, 0.0, 0.02);
    assert!(
        plan_grasp(
            cell,
            &GraspWorlds::static_only(cell),
            &far,
            &grasps,
            &options
        )
        .is_none(),
        "out of reach"
    );
}
