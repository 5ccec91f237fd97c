//! The simulated world end to end: the built-in objects drop onto the cell's table and rest
//! there, and the simulated camera sees them where geometry says.

use crate::common::builtin_world as fixture;
use physcell::physics::CellPhysics;
use physcell::sim::SimCell;

use std::sync::{Arc, RwLock};

use nalgebra::{Isometry3, Translation3};
use physcell::camera::Camera;
use physcell::cell::Cell;
use physcell::geometry::mesh_ops::MeshOps;
use physcell::physics::PhysicsWorld;
use physcell::sim::SimCamera;
use physcell::sim::drop::{DropSpec, Placement, random_drop, sim_scene};
use physcell::sim::scene::WorldLighting;

fn drop_spec(cell: &Cell) -> DropSpec {
    DropSpec {
        surface_pose: cell.config.surface_pose,
        extent: cell.config.surface.extent,
        drop_height: 0.15,
    }
}

#[test]
fn dropped_objects_rest_on_the_table_and_the_same_seed_repeats() {
    let f = fixture();
    let run = |seed| {
        let mut physics = PhysicsWorld::new(&f.cell.supports(), f.cell.physics_options());
        random_drop(
            &f.set,
            &mut physics,
            &drop_spec(&f.cell),
            4,
            &mut crate::common::rng(seed),
        )
        .unwrap()
    };
    // Over a few seeds, most dropped objects settle inside the resting area (a few roll off
    // its edge onto the surrounding table; those are reported as not resting).
    let all: Vec<Placement> = (0..3).flat_map(run).collect();
    let resting = all.iter().filter(|p| p.resting).count();
    assert!(
        resting * 10 >= all.len() * 6,
        "{resting}/{} resting: {all:?}",
        all.len()
    );
    for p in all.iter().filter(|p| p.resting) {
        // Nothing sinks into the table: the lowest vertex is at the table top (±5 mm).
        let mesh = &f.set.meshes[&p.object_id];
        let lowest = mesh
            .positions
            .iter()
            .map(|v| (p.pose * nalgebra::Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)).z)
            .fold(f64::INFINITY, f64::min);
        assert!(lowest > -0.005, "object {} sinks to {lowest}", p.object_id);
    }
    let placements = run(5);
    assert_eq!(placements, run(5));
    assert_ne!(placements, run(6));
}

#[test]
fn simulated_camera_sees_a_box_at_its_analytic_depth() {
    let f = fixture();
    let dove = f.library.by_name("dove_beauty_bar").unwrap();
    let extents = dove.mesh.bounds().unwrap().extents();
    // Flat on the table centre, its bounding box centre at half its height.
    let pose = f.cell.config.surface_pose
        * Isometry3::from_parts(
            Translation3::new(0.0, 0.0, extents[2] / 2.0),
            Default::default(),
        );
    let placements = [Placement {
        object_id: dove.id,
        pose,
        resting: true,
    }];
    let scene = Arc::new(RwLock::new(sim_scene(
        &f.set,
        &placements,
        &[f.cell.support()],
        WorldLighting::constant(&f.cell.config.surface_pose),
    )));
    let top = f.cell.view("top").unwrap().camera_pose;
    let mut camera = SimCamera::new(
        f.cell.config.camera,
        f.cell.camera_domain.clone(),
        scene,
        Box::new(move || Ok(top)),
        1,
        30.0,
    );
    let frame = camera.capture().unwrap();
    let k = &frame.intrinsics;
    // The optical axis hits the bar's top face: depth = camera height − bar height.
    let (cx, cy) = (k.cx.round() as u32, k.cy.round() as u32);
    let expected_top = top.translation.z - extents[2];
    let (clean_depth, ids) = camera.last_clean();
    let i = (cy * k.width + cx) as usize;
    assert!(
        (clean_depth[i] as f64 - expected_top).abs() < 1e-4,
        "clean {} vs {expected_top}",
        clean_depth[i]
    );
    assert_eq!(ids[i], 1);
    // With sensor noise: the median over a 9×9 window is within 3σ of the truth.
    let mut window: Vec<f64> = (0..81)
        .filter_map(|j| frame.depth_m(cx - 4 + j % 9, cy - 4 + j / 9))
        .collect();
    window.sort_by(f64::total_cmp);
    let sigma = f.cell.camera_domain.depth.noise_a
        + f.cell.camera_domain.depth.noise_b * expected_top.powi(2);
    assert!((window[window.len() / 2] - expected_top).abs() < 3.0 * sigma);
    // A corner of the image sees the table top at the camera's height.
    let corner = (5 * k.width + 5) as usize;
    assert!(
        (clean_depth[corner] as f64 - top.translation.z).abs() < 1e-3,
        "depth is z, not range"
    );
    assert_eq!(ids[corner], physcell::render::SUPPORT_INSTANCE);
    // The visible bar covers its projected top face (≈ fx·w/z by fx·h/z pixels).
    let visible = ids.iter().filter(|&&id| id == 1).count() as f64;
    let projected = (k.fx * extents[0] / expected_top) * (k.fy * extents[1] / expected_top);
    assert!(
        (visible / projected - 1.0).abs() < 0.15,
        "{visible} px vs {projected}"
    );
}

#[test]
fn simulated_camera_follows_the_simulated_arm() {
    use physcell::robot::Arm;
    let f = fixture();
    let scene = Arc::new(RwLock::new(sim_scene(
        &f.set,
        &[],
        &[f.cell.support()],
        WorldLighting::constant(&f.cell.config.surface_pose),
    )));
    let arm: Arc<dyn Arm> = Arc::new(f.cell.spawn_sim_arm().unwrap());
    let mut camera = SimCamera::new(
        f.cell.config.camera,
        f.cell.camera_domain.clone(),
        scene,
        f.cell.camera_pose_source(arm.clone()),
        2,
        30.0,
    );
    let at_home = camera.capture().unwrap();
    assert!(
        physcell::geometry::pose_error(&at_home.camera_pose, &f.cell.camera_pose(&f.cell.home)).0
            < 1e-9
    );
    let view = f.cell.view("top").unwrap();
    let mut planner = f.cell.planner();
    let t = planner
        .plan(&[f.cell.home.clone(), view.joints.clone()])
        .unwrap();
    let timeout = std::time::Duration::from_secs_f64(t.duration() * 3.0 + 2.0);
    arm.execute(t).unwrap();
    arm.wait_until_at_rest(timeout).unwrap();
    let at_top = camera.capture().unwrap();
    let (dp, dr) = physcell::geometry::pose_error(&at_top.camera_pose, &view.camera_pose);
    assert!(dp < 1e-3 && dr < 1e-3, "{dp} m {dr} rad from the top view");
    assert_eq!((at_home.frame_id, at_top.frame_id), (0, 1));
    assert!(at_top.timestamp_ns > at_home.timestamp_ns);
}

/// A still camera over a still world renders its view once and draws only the noise per
/// frame: its frames are those of a camera that renders every frame afresh (bit for bit),
/// and a moved object is seen at once.
#[test]
fn a_still_view_is_rendered_once_and_gives_the_frames_a_fresh_render_gives() {
    let f = fixture();
    let dove = f.library.by_name("dove_beauty_bar").unwrap();
    let extents = dove.mesh.bounds().unwrap().extents();
    let at = |x: f64| {
        f.cell.config.surface_pose
            * Isometry3::from_parts(
                Translation3::new(x, 0.0, extents[2] / 2.0),
                Default::default(),
            )
    };
    let scene_with = |x: f64| {
        let placements = [Placement {
            object_id: dove.id,
            pose: at(x),
            resting: true,
        }];
        Arc::new(RwLock::new(sim_scene(
            &f.set,
            &placements,
            &[f.cell.support()],
            WorldLighting::constant(&f.cell.config.surface_pose),
        )))
    };
    let top = f.cell.view("top").unwrap().camera_pose;
    let camera_over = |scene: Arc<RwLock<physcell::sim::scene::SimScene>>| {
        SimCamera::new(
            f.cell.config.camera,
            f.cell.camera_domain.clone(),
            scene,
            Box::new(move || Ok(top)),
            7,
            30.0,
        )
    };
    // Camera `still` keeps its view; camera `fresh` renders another view between its
    // frames, so it renders every frame afresh.
    let still_scene = scene_with(0.0);
    let mut still = camera_over(still_scene.clone());
    let mut fresh = camera_over(scene_with(0.0));
    let elsewhere = top * Translation3::new(0.05, 0.0, 0.0);
    for _ in 0..3 {
        let a = still.capture().unwrap();
        fresh.render_clean(&elsewhere).unwrap();
        let b = fresh.capture().unwrap();
        assert!(a.rgb == b.rgb && a.depth == b.depth, "frame {}", a.frame_id);
    }
    // The still camera sees a move at once.
    let before = still.capture().unwrap();
    still_scene.write().unwrap().objects[0].pose = at(0.05);
    let after = still.capture().unwrap();
    let changed = before
        .depth
        .iter()
        .zip(&after.depth)
        .filter(|(p, q)| p.abs_diff(**q) > 5)
        .count();
    assert!(
        changed > 1000,
        "{changed} pixels changed after the object moved 5 cm"
    );
}
