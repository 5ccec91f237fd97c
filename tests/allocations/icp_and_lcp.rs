//! After warm-up, trimmed ICP and LCP scoring allocate nothing: the scene search refines and
//! scores thousands of hypotheses per scene and the allocator must stay out of that loop.

use std::sync::atomic::Ordering;

use nalgebra::{Isometry3, Vector3};
use physcell::pose::icp::{IcpOptions, IcpWorkspace, trimmed_icp};
use physcell::pose::lcp::lcp;
use physcell::pose::model::ModelIndex;

use crate::counting::ALLOCATIONS;

pub fn icp_and_lcp_do_not_allocate_after_warm_up() {
    let shape = crate::shapes::Shape::NotchedBox;
    let m = ModelIndex::new(&crate::shapes::model(shape)).unwrap();
    let v = crate::shapes::view(shape, 3, crate::shapes::ViewSpec::default());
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
