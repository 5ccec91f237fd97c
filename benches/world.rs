//! Simulated-world benchmarks: physics settle and drop.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::world::{PhysicsBody, PhysicsOptions, PhysicsWorld, Support, box_body};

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

criterion_group!(benches, physics);
criterion_main!(benches);
