//! Renderer throughput on the three-object scene (sphere, cylinder, box; ~10,300 triangles)
//! at 640×480, the load the pose search puts on it per hypothesis.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use physcell::render::{Renderer, Roi};

#[path = "../tests/render/common.rs"]
mod common;

fn bench(c: &mut Criterion) {
    let k = common::camera();
    let meshes = common::scene_meshes();
    let scene = common::scene_instances(&meshes);
    let lighting = common::scene_lighting();
    // 120×120 around the sphere, which the search would be scoring.
    let roi = Roi {
        x0: 120,
        y0: 200,
        x1: 240,
        y1: 320,
    };
    let mut r = Renderer::new();

    c.bench_function("depth_640x480_3obj", |b| {
        b.iter(|| r.render_depth(&k, black_box(&scene), None).unwrap());
    });
    c.bench_function("rgb_640x480_3obj_textured_2lights", |b| {
        b.iter(|| {
            r.render_rgb(&k, black_box(&scene), &lighting, None)
                .unwrap()
        });
    });
    c.bench_function("depth_roi_120x120_3obj", |b| {
        b.iter(|| r.render_depth(&k, black_box(&scene), Some(roi)).unwrap());
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
