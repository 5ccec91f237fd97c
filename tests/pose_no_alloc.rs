//! After warm-up, trimmed ICP and LCP scoring allocate nothing: the scene search refines and
//! scores thousands of hypotheses per scene and the allocator must stay out of that loop.
//!
//! One test in its own binary, so no other test's allocations reach the counter.

use std::sync::atomic::Ordering;

use nalgebra::{Isometry3, Vector3};
use physcell::pose::icp::{IcpOptions, IcpWorkspace, trimmed_icp};
use physcell::pose::lcp::lcp;
use physcell::pose::model::ModelIndex;

#[path = "pose/shapes.rs"]
mod common;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::{ALLOCATIONS, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn icp_and_lcp_do_not_allocate_after_warm_up() {
    let shape = common::Shape::NotchedBox;
    let m = ModelIndex::new(&common::model(shape)).unwrap();
    let v = common::view(shape, 3, common::ViewSpec::default());
    let scene = &v.segment.points;
    let start = Isometry3::new(
        Vector3::new(0.004, -0.003, 0.005),
        Vector3::new(0.03, 0.0, -0.02),
    ) * v.truth;
    let options = IcpOptions::default();
    let mut ws = IcpWorkspace::new();
    let warm = trimmed_icp(&m, scene, &start, &options, &mut ws).unwrap();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut score = 0.0;
    for k in 0..20 {
        let s = Isometry3::translation(0.0005 * k as f64, 0.0, 0.0) * start;
        let r = trimmed_icp(&m, &scene[..scene.len() - k], &s, &options, &mut ws).unwrap();
        score += lcp(&m, scene, &r.transform, 0.005);
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert_eq!(
        after - before,
        0,
        "{} allocations in 20 refinements",
        after - before
    );
    assert!(warm.fitness > 0.5 && score > 10.0);
}
