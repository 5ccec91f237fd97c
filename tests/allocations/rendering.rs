//! After warm-up, rendering allocates nothing: the search renders thousands of frames per
//! scene and the allocator must stay out of its hot loop.

use std::sync::atomic::Ordering;

use physcell::render::{Renderer, Roi};

use crate::counting::ALLOCATIONS;

pub fn rendering_does_not_allocate_after_warm_up() {
    let k = crate::render_scene::camera();
    let meshes = crate::render_scene::scene_meshes();
    let scene = crate::render_scene::scene_instances(&meshes);
    let lighting = crate::render_scene::scene_lighting();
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
