//! Simulated-world benchmarks: physics settle and drop.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::physics::{PhysicsBody, PhysicsOptions, PhysicsWorld, Support, box_body};

fn table() -> Support {
    Support::Table {
        pose: Isometry3::translation(0.5, 0.0, 0.0),
        extent: [0.6, 0.6],
        thickness: 0.04,
    }
}

fn physics(c: &mut Criterion) {
    let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
    let a = box_body(Vector3::new(0.12, 0.12, 0.05), 0.4, 0.6);
    let b = box_body(Vector3::new(0.10, 0.07, 0.04), 0.3, 0.6);
    let top = box_body(Vector3::new(0.06, 0.06, 0.03), 0.1, 0.6);
    let fixed = [
        (&a, Isometry3::translation(0.5, 0.0, 0.025)),
        (&b, Isometry3::translation(0.5, 0.15, 0.02)),
    ];
    // Released 5 mm above its resting place, slightly tilted: what the search's expansion does
    // after ICP.
    let start = Isometry3::from_parts(
        Translation3::new(0.5, 0.0, 0.07),
        UnitQuaternion::from_euler_angles(0.05, -0.03, 0.2),
    );
    c.bench_function("settle_one_on_two_fixed", |bch| {
        bch.iter(|| black_box(world.settle(&top, &start, &fixed).expect("settle")))
    });

    let bodies: Vec<PhysicsBody> = (0..5)
        .map(|i| box_body(Vector3::new(0.06 + 0.01 * i as f64, 0.05, 0.04), 0.2, 0.6))
        .collect();
    let drops: Vec<(&PhysicsBody, Isometry3<f64>)> = bodies
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let r = UnitQuaternion::from_euler_angles(0.3 * i as f64, 0.5, -0.2 * i as f64);
            (
                b,
                Isometry3::from_parts(
                    Translation3::new(0.4 + 0.05 * i as f64, -0.1 + 0.05 * i as f64, 0.08),
                    r,
                ),
            )
        })
        .collect();
    c.bench_function("drop_five_to_rest", |bch| {
        bch.iter(|| black_box(world.drop_objects(&drops).expect("drop")))
    });
}

/// The same with the built-in objects' convex decompositions (what the search and the
/// dataset generator simulate).
fn library_physics(c: &mut Criterion) {
    use physcell::objects::ObjectLibrary;
    use physcell::physics::ObjectSet;
    let lib = ObjectLibrary::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sim/objects"
    )))
    .expect("library");
    let set = ObjectSet::new(&lib, &physcell::physics::ConvexCache::default_location())
        .expect("decompositions");
    let body = |name: &str| &set.bodies[&lib.by_name(name).expect("object").id];
    let mut world = PhysicsWorld::new(&[table()], PhysicsOptions::default());
    // A tissue box and a coffee can held fixed; a soap bar released just above the box.
    let fixed = [
        (
            body("kleenex_tissue_box"),
            Isometry3::translation(0.5, 0.0, 0.064),
        ),
        (
            body("folgers_classic_roast_coffee"),
            Isometry3::translation(0.5, 0.15, 0.07),
        ),
    ];
    let start = Isometry3::from_parts(
        Translation3::new(0.5, 0.0, 0.1475),
        UnitQuaternion::from_euler_angles(0.03, -0.02, 0.4),
    );
    let soap = body("dove_beauty_bar");
    c.bench_function("settle_library_object_on_two_fixed", |bch| {
        bch.iter(|| black_box(world.settle(soap, &start, &fixed).expect("settle")))
    });
    let names = [
        "dove_beauty_bar",
        "expo_eraser",
        "folgers_classic_roast_coffee",
        "scotch_duct_tape",
        "jane_eyre_dvd",
    ];
    let drops: Vec<(&PhysicsBody, Isometry3<f64>)> = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            (
                body(n),
                Isometry3::from_parts(
                    Translation3::new(0.35 + 0.07 * i as f64, -0.15 + 0.07 * i as f64, 0.12),
                    UnitQuaternion::from_euler_angles(0.4 * i as f64, 0.3, 0.0),
                ),
            )
        })
        .collect();
    c.bench_function("drop_five_library_objects_to_rest", |bch| {
        bch.iter(|| black_box(world.drop_objects(&drops).expect("drop")))
    });
}

criterion_group!(benches, physics, library_physics);
criterion_main!(benches);
