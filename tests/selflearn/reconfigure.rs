//! Pick-and-place on the simulated cell: an object grasped where it really is is carried to a
//! free placement and settles there, with no collision found by the audit against the
//! simulator's truth; a grasp planned from a wrong pose closes on nothing and the object
//! stays where it was.

use nalgebra::{Isometry3, Translation3};
use physcell::objects::ObjectId;
use physcell::pick::audit::TruthAudit;
use physcell::pick::{
    AttemptOutcome, Hands, KnownObject, KnownScene, MotionAudit, ObjectGeometry, Phase, PickOptions,
};
use physcell::robot::motion::TrajectoryGenerator;
use physcell::robot::{Arm, Gripper};
use physcell::selflearn::reconfigure::{Reconfiguration, reconfigure};
use physcell::sim::backend::SimBackend;

fn truth(backend: &SimBackend) -> Vec<KnownObject> {
    backend
        .scene
        .read()
        .unwrap()
        .objects
        .iter()
        .map(|o| KnownObject {
            object_id: ObjectId(o.object_id),
            pose: o.pose,
        })
        .collect()
}

/// One reconfiguration of `backend`'s world knowing `known`, audited against the truth.
fn pick_and_place(
    cell: &physcell::cell::Cell,
    backend: &SimBackend,
    known: &[KnownObject],
    seed: u64,
) -> Reconfiguration {
    let truth = backend.truth();
    let mut audit = TruthAudit::new(cell, &truth, &backend.bodies);
    reconfigure(
        cell,
        &Hands {
            arm: backend.arm.as_ref(),
            gripper: backend.gripper.as_ref(),
        },
        &KnownScene {
            objects: known,
            occupancy: None,
        },
        &ObjectGeometry {
            meshes: &backend.meshes,
            bodies: &backend.bodies,
        },
        &PickOptions::for_opening(backend.gripper.max_width()),
        &mut crate::common::rng(seed),
        &mut audit,
    )
}

#[test]
fn an_object_is_carried_to_a_free_placement_without_collision() {
    let f = crate::common::builtin_world();
    let cell = &f.cell;
    let backend = SimBackend::start(cell, 4, 3).unwrap();
    let known = truth(&backend);
    let result = pick_and_place(cell, &backend, &known, 1);
    eprintln!("{}", serde_json::to_string(&result).unwrap());
    let placed = result.placed().expect("one object placed");
    let AttemptOutcome::Placed { release_pose, .. } = &placed.outcome else {
        unreachable!()
    };
    for a in &result.attempts {
        assert!(a.collisions.is_empty(), "{:?}", a.collisions);
    }
    // The object rests near where it was released, on the surface; the arm is home.
    let now = backend.scene.read().unwrap().objects.clone();
    let moved = now
        .iter()
        .find(|o| o.object_id == placed.object_id)
        .unwrap();
    let offset = (moved.pose.translation.vector - release_pose.translation.vector).xy();
    assert!(
        offset.norm() < 0.03,
        "settled {:.3} m from the release",
        offset.norm()
    );
    let drop = release_pose.translation.z - moved.pose.translation.z;
    assert!((0.0..0.03).contains(&drop), "fell {drop:.3} m");
    assert!(backend.hand.held().is_none());
    let home = backend.arm.state();
    for (q, h) in home.positions().iter().zip(&cell.home) {
        assert!((q - h).abs() < 1e-3);
    }
}

#[test]
fn a_grasp_from_a_wrong_pose_misses_and_leaves_the_object() {
    let f = crate::common::builtin_world();
    let cell = &f.cell;
    let backend = SimBackend::start(cell, 1, 5).unwrap();
    let before = backend.scene.read().unwrap().objects[0].pose;
    // The estimate is 10 cm off, towards the table's centre: the fingers close on air.
    let surface = cell.config.surface_pose.translation.vector;
    let towards = (surface - before.translation.vector).xy().normalize() * 0.10;
    let wrong = KnownObject {
        object_id: ObjectId(backend.scene.read().unwrap().objects[0].object_id),
        pose: Translation3::new(towards.x, towards.y, 0.0) * before,
    };
    let result = pick_and_place(cell, &backend, &[wrong], 2);
    eprintln!("{}", serde_json::to_string(&result).unwrap());
    assert_eq!(result.attempts.len(), 1);
    assert_eq!(result.attempts[0].outcome, AttemptOutcome::GraspMissed);
    let after: Isometry3<f64> = backend.scene.read().unwrap().objects[0].pose;
    assert!((after.translation.vector - before.translation.vector).norm() < 1e-9);
    assert!(!backend.gripper.status().holding);
}

#[test]
fn the_observed_occupancy_covers_every_object_and_not_the_empty_table() {
    use physcell::perception::multiview::SurfaceBounds;
    use physcell::pick::occupancy::{Occupancy, OccupancyOptions};
    use physcell::sim::scene::WorldLighting;

    let f = crate::common::builtin_world();
    let cell = &f.cell;
    let backend = SimBackend::start(cell, 5, 7).unwrap();
    let world = backend.scene.read().unwrap().clone();
    let lighting = WorldLighting::constant(&cell.config.surface_pose);
    let frames: Vec<_> = crate::common::render_views(cell, &world, &lighting)
        .iter()
        .enumerate()
        .map(|(i, image)| image.to_frame(&cell.config.camera, i as u64))
        .collect();
    let surface = SurfaceBounds {
        pose: cell.config.surface_pose,
        extent: cell.config.surface.extent,
    };
    let options = OccupancyOptions::default();
    let occupancy = Occupancy::observed(&frames.iter().collect::<Vec<_>>(), &surface, &options);
    let centres = occupancy.centres(|_| false);
    assert!(!centres.is_empty());
    // Every object on the surface has occupied voxels inside its box; every voxel is near
    // some object (the table and the sensor's noise leave none).
    let near = |c: &nalgebra::Point3<f64>, o: &physcell::sim::scene::PlacedObject, margin: f64| {
        use physcell::geometry::mesh_ops::MeshOps;
        let b = o.mesh.bounds().unwrap();
        let p = o.pose.inverse() * c;
        (0..3).all(|k| p[k] >= b.min[k] - margin && p[k] <= b.max[k] + margin)
    };
    let on_surface: Vec<_> = world
        .objects
        .iter()
        .filter(|o| {
            let local = cell.config.surface_pose.inverse()
                * nalgebra::Point3::from(o.pose.translation.vector);
            local.x.abs() < 0.25 && local.y.abs() < 0.3 && local.z > -0.01
        })
        .collect();
    assert!(!on_surface.is_empty());
    for o in &on_surface {
        let inside = centres.iter().filter(|c| near(c, o, 0.0)).count();
        assert!(inside > 0, "object {} has no occupied voxel", o.object_id);
    }
    let stray: Vec<_> = centres
        .iter()
        .filter(|c| {
            !world
                .objects
                .iter()
                .any(|o| near(c, o, 2.0 * options.voxel))
        })
        .collect();
    assert!(
        stray.is_empty(),
        "{} voxels far from every object: {stray:?}",
        stray.len()
    );
    // Leaving out one object's points leaves its neighbours' voxels.
    let first = &on_surface[0];
    let without = occupancy.centres(|p| near(p, first, 0.008));
    assert!(without.len() < centres.len());
    for o in on_surface.iter().skip(1) {
        let own = |c: &&nalgebra::Point3<f64>| near(c, o, 0.0);
        assert_eq!(
            without.iter().filter(own).count() > 0,
            centres.iter().filter(own).count() > 0,
            "object {} kept its voxels",
            o.object_id
        );
    }
    assert!(occupancy.obstacle(|_| true).is_none());
    assert!(occupancy.obstacle(|_| false).is_some());
}

/// The audit is what backs "no collision" above, so it must see one: an object put where the
/// gripper passes halfway through a motion is reported by name, in a phase that does not
/// touch it and even when it is the target of a phase that does not touch it; back on the
/// table, the same motion is clean.
#[test]
fn the_audit_reports_an_object_in_the_arms_way() {
    let f = crate::common::builtin_world();
    let cell = &f.cell;
    let backend = SimBackend::start(cell, 2, 7).unwrap();
    let view = cell.views.first().expect("a view").joints.clone();
    let motion = TrajectoryGenerator::new(cell.limits.clone(), cell.control_dt())
        .point_to_point(&cell.home, &view)
        .unwrap();
    let halfway = motion.position(motion.len() / 2).to_vec();
    let tool = cell.tool_pose(&halfway);
    let (object_id, instance, on_table) = {
        let scene = backend.scene.read().unwrap();
        let o = &scene.objects[1];
        (o.object_id, o.instance, o.pose)
    };
    let truth = backend.truth();
    let mut audit = TruthAudit::new(cell, &truth, &backend.bodies);
    let other = ObjectId(backend.scene.read().unwrap().objects[0].object_id);
    assert_eq!(audit.check(Phase::Transfer, other, &motion), None);

    backend.scene.write().unwrap().objects[1].pose.translation = tool.translation;
    let name = format!("object {object_id} (instance {instance})");
    for (phase, target) in [
        (Phase::Transfer, other),
        (Phase::Home, other),
        (Phase::Transfer, ObjectId(object_id)),
    ] {
        let hit = audit.check(phase, target, &motion);
        assert!(
            hit.as_deref().is_some_and(|h| h.contains(&name)),
            "{phase:?}, target {target:?}: {hit:?}"
        );
    }
    // A phase that touches its target lets the fingers meet it.
    assert_eq!(
        audit.check(Phase::Approach, ObjectId(object_id), &motion),
        None
    );

    backend.scene.write().unwrap().objects[1].pose = on_table;
    assert_eq!(audit.check(Phase::Transfer, other, &motion), None);
}
