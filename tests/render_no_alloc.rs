//! After warm-up, rendering allocates nothing: the search renders thousands of frames per
//! scene and the allocator must stay out of its hot loop.
//!
//! One test in its own binary, so no other test's allocations reach the counter.

use std::sync::atomic::Ordering;

use physcell::render::{Renderer, Roi};

#[path = "render/common.rs"]
mod common;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::{ALLOCATIONS, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn rendering_does_not_allocate_after_warm_up() {
    let k = common::camera();
    let meshes = common::scene_meshes();
    let scene = common::scene_instances(&meshes);
    let lighting = common::scene_lighting();
    let roi = Roi {
        x0: 150,
        y0: 180,
        x1: 270,
        y1: 300,
    };
    let mut r = Renderer::new();
    let frame = |r: &mut Renderer| {
        r.render_depth(&k, &scene, None).unwrap();
        r.render_rgb(&k, &scene, &lighting, None).unwrap();
        r.render_depth(&k, &scene, Some(roi)).unwrap();
        r.render_rgb(&k, &scene[..1], &lighting, Some(roi)).unwrap();
    };
    frame(&mut r);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..5 {
        frame(&mut r);
    }
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed) - before, 0);
    assert!(r.ids().contains(&1));
}
