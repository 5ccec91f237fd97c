//! The loaded cell: camera poses from FK · hand-eye, solved viewpoints, IPC-safe name.

use physcell::cell::Cell;
use physcell::geometry::pose_error;

#[test]
fn camera_pose_is_flange_fk_times_hand_eye_and_matches_the_urdf_optical_frame() {
    let cell = Cell::load(&crate::common::repo().join("sim/cell.toml")).unwrap();
    let optical = cell.robot.link_id("camera_optical_frame").unwrap();
    for view in &cell.views {
        let camera = cell.camera_pose(&view.joints);
        let (dp, dr) = pose_error(&camera, &view.camera_pose);
        assert!(
            dp < 1e-6 && dr < 1e-6,
            "view {}: {dp} m {dr} rad off",
            view.name
        );
        // The calibration is the URDF's nominal mount: both give the same camera pose.
        let from_urdf = cell
            .robot
            .link_pose(&cell.full_configuration(&view.joints), optical);
        let (dp, dr) = pose_error(&camera, &from_urdf);
        assert!(
            dp < 1e-9 && dr < 1e-9,
            "view {}: hand-eye and URDF disagree by {dp} m {dr} rad",
            view.name
        );
        // The optical axis points at the resting surface.
        let z = camera.rotation * nalgebra::Vector3::z();
        assert!(z.z < -0.5, "view {} looks {z:?}", view.name);
    }
}

#[test]
fn viewpoint_solutions_are_collision_free() {
    let cell = Cell::load(&crate::common::repo().join("sim/cell.toml")).unwrap();
    let mut checker = cell.collision_checker();
    for view in &cell.views {
        assert!(
            checker
                .check(&cell.full_configuration(&view.joints))
                .is_none(),
            "{}",
            view.name
        );
    }
}
