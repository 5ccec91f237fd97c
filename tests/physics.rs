//! The physics world: drops come to rest on supports where geometry says they must, settles
//! stack objects, and the same input gives the same output.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::physics::{
    PhysicsBody, PhysicsOptions, PhysicsWorld, Support, box_body, convex_decomposition,
};
use rand::RngExt;

fn table() -> Support {
    Support::Table {
        pose: Isometry3::translation(0.5, 0.0, 0.0),
        extent: [0.6, 0.6],
        thickness: 0.04,
    }
}

fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, y, z)
}

#[test]
fn box_dropped_flat_rests_on_the_table_top() {
    let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
    let b = box_body(Vector3::new(0.10, 0.06, 0.04), 0.3, 0.6);
    let out = world.drop_objects(&[(&b, at(0.5, 0.0, 0.10))]).unwrap();
    assert!(out.all_at_rest(), "{out:?}");
    let p = out.objects[0].pose;
    assert!(
        (p.translation.z - 0.02).abs() < 0.002,
        "resting height {}",
        p.translation.z
    );
    assert!((p.translation.x - 0.5).abs() < 0.01 && p.translation.y.abs() < 0.01);
    assert!(out.steps < world.options().drop_max_steps);
}

#[test]
fn randomly_oriented_boxes_land_on_a_face() {
    let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
    let size = Vector3::new(0.12, 0.07, 0.035);
    let b = box_body(size, 0.3, 0.6);
    let mut rng = crate::common::rng(40);
    for _ in 0..5 {
        let r = UnitQuaternion::from_euler_angles(
            rng.random_range(-3.1..3.1),
            rng.random_range(-1.5..1.5),
            rng.random_range(-3.1..3.1),
        );
        let pose = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.15), r);
        let out = world.drop_objects(&[(&b, pose)]).unwrap();
        let p = out.objects[0].pose;
        // Exactly one box axis is vertical, and the height is half the size along it.
        let axes = [
            p.rotation * Vector3::x(),
            p.rotation * Vector3::y(),
            p.rotation * Vector3::z(),
        ];
        let (k, up) = axes
            .iter()
            .enumerate()
            .map(|(k, a)| (k, a.z.abs()))
            .fold((0, 0.0), |best, c| if c.1 > best.1 { c } else { best });
        assert!(up > 0.99, "no axis vertical: {axes:?}");
        assert!(
            (p.translation.z - size[k] / 2.0).abs() < 0.003,
            "axis {k}: height {} vs {}",
            p.translation.z,
            size[k] / 2.0
        );
    }
}

#[test]
fn same_input_gives_the_same_output() {
    let run = || {
        let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
        let b = box_body(Vector3::new(0.08, 0.05, 0.05), 0.2, 0.5);
        let r = UnitQuaternion::from_euler_angles(0.4, 0.7, 0.1);
        let objs: Vec<(&PhysicsBody, Isometry3<f64>)> = (0..4)
            .map(|i| {
                (
                    &b,
                    Isometry3::from_parts(
                        Translation3::new(
                            0.45 + 0.03 * i as f64,
                            0.01 * i as f64,
                            0.1 + 0.06 * i as f64,
                        ),
                        r,
                    ),
                )
            })
            .collect();
        world.drop_objects(&objs).unwrap()
    };
    assert_eq!(run(), run());
}

#[test]
fn settle_stacks_an_object_on_a_fixed_one() {
    let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
    let bottom = box_body(Vector3::new(0.12, 0.12, 0.05), 0.4, 0.6);
    let top = box_body(Vector3::new(0.06, 0.06, 0.03), 0.1, 0.6);
    let fixed = [(&bottom, at(0.5, 0.0, 0.025))];
    let out = world.settle(&top, &at(0.5, 0.0, 0.075), &fixed).unwrap();
    assert!((out.pose.translation.z - 0.065).abs() < 0.003, "{out:?}");
    assert!(out.at_rest, "{out:?}");
    // The fixed object did not move and the world is clean for the next settle.
    let again = world.settle(&top, &at(0.5, 0.0, 0.075), &fixed).unwrap();
    assert_eq!(out, again);
    // Released in mid-air with nothing below it, it is not at rest after the settle budget.
    let falling = world.settle(&top, &at(1.5, 0.0, 2.0), &fixed).unwrap();
    assert!(!falling.at_rest && falling.pose.translation.z < 2.0);
}

#[test]
fn objects_dropped_into_a_bin_stay_inside() {
    let bin = Support::Bin {
        pose: at(0.5, 0.0, 0.0),
        inner: [0.30, 0.20, 0.12],
        wall: 0.01,
    };
    let mut world = PhysicsWorld::new(&[bin], PhysicsOptions::default());
    let b = box_body(Vector3::new(0.08, 0.05, 0.04), 0.2, 0.5);
    let objs: Vec<(&PhysicsBody, Isometry3<f64>)> = (0..5)
        .map(|i| {
            (
                &b,
                at(0.5 + 0.02 * (i as f64 - 2.0), 0.0, 0.08 + 0.05 * i as f64),
            )
        })
        .collect();
    let out = world.drop_objects(&objs).unwrap();
    for o in &out.objects {
        let t = o.pose.translation;
        assert!(
            (t.x - 0.5).abs() < 0.15 && t.y.abs() < 0.10 && t.z > 0.0 && t.z < 0.25,
            "{t:?}"
        );
    }
}

#[test]
fn bad_inputs_are_errors() {
    let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
    let b = box_body(Vector3::new(0.1, 0.1, 0.1), 0.2, 0.5);
    let nan = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert!(
        world
            .drop_objects(&[(&b, nan)])
            .unwrap_err()
            .to_string()
            .contains("object 0: pose is not finite")
    );
    let heavy = PhysicsBody {
        mass: -1.0,
        ..b.clone()
    };
    assert!(
        world
            .settle(&heavy, &at(0.5, 0.0, 0.1), &[])
            .unwrap_err()
            .to_string()
            .contains("mass = -1")
    );
}

/// A closed L-shaped prism: non-convex, so VHACD must split it.
fn l_prism() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let outline = [
        [0.0, 0.0],
        [0.12, 0.0],
        [0.12, 0.04],
        [0.04, 0.04],
        [0.04, 0.12],
        [0.0, 0.12],
    ];
    let mut pos = Vec::new();
    for z in [0.0f32, 0.04] {
        for p in outline {
            pos.push([p[0] - 0.06, p[1] - 0.06, z - 0.02]);
        }
    }
    let n = outline.len() as u32;
    // Caps as a fan from vertex 3 (the reflex corner sees every other vertex).
    let mut tris = Vec::new();
    for i in 0..n {
        let (a, b) = ((3 + i) % n, (4 + i) % n);
        if a != 3 && b != 3 {
            tris.push([3, b, a]);
            tris.push([n + 3, n + a, n + b]);
        }
    }
    for i in 0..n {
        let j = (i + 1) % n;
        tris.push([i, j, n + j]);
        tris.push([i, n + j, n + i]);
    }
    (pos, tris)
}

#[test]
fn convex_decomposition_splits_a_non_convex_object_and_it_rests() {
    let (pos, tris) = l_prism();
    let shape = convex_decomposition(&pos, &tris, 32, 8).expect("decomposition");
    let parts = shape.as_compound().unwrap().shapes().len();
    assert!(
        parts >= 2,
        "an L shape needs at least two convex parts, got {parts}"
    );
    let body = PhysicsBody {
        shape,
        mass: 0.2,
        friction: 0.6,
        restitution: 0.0,
    };
    let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
    let out = world.drop_objects(&[(&body, at(0.5, 0.0, 0.1))]).unwrap();
    assert!(out.all_at_rest(), "{out:?}");
    assert!(
        (out.objects[0].pose.translation.z - 0.02).abs() < 0.004,
        "{:?}",
        out.objects[0].pose.translation
    );
}

#[test]
fn convex_decompositions_are_cached_on_disk_and_survive_corruption() {
    use physcell::geometry::Mesh;
    use physcell::physics::{ConvexCache, DecompositionParams};
    let (positions, triangles) = l_prism();
    let mesh = Mesh {
        normals: vec![[0.0, 0.0, 1.0]; positions.len()],
        positions,
        uvs: None,
        colors: None,
        triangles,
        texture: None,
        base_color: [128; 3],
    };
    let dir = tempfile::tempdir().unwrap();
    let params = DecompositionParams {
        resolution: 32,
        max_hulls: 8,
    };
    let first = ConvexCache::on_disk(dir.path()).get(&mesh, params).unwrap();
    let files: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    // A new cache (a new process) reads the file: same parts, same simulation.
    let second = ConvexCache::on_disk(dir.path()).get(&mesh, params).unwrap();
    let parts = |s: &rapier3d::prelude::SharedShape| s.as_compound().unwrap().shapes().len();
    assert_eq!(parts(&first), parts(&second));
    let drop = |shape| {
        let body = PhysicsBody {
            shape,
            mass: 0.2,
            friction: 0.6,
            restitution: 0.0,
        };
        let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
        world
            .drop_objects(&[(&body, at(0.5, 0.0, 0.1))])
            .unwrap()
            .objects[0]
            .pose
            .translation
            .z
    };
    assert_eq!(
        drop(first),
        drop(second.clone()),
        "warm and cold cache simulate identically"
    );
    // A corrupt entry is recomputed, not trusted.
    std::fs::write(&files[0], b"PCHULL1\ngarbage").unwrap();
    let third = ConvexCache::on_disk(dir.path()).get(&mesh, params).unwrap();
    assert_eq!(parts(&third), parts(&second));
}
