//! Benchmarks behind BENCHMARKS.md ("Pose hypotheses core"): matching + clustering per
//! object, trimmed ICP on 1000 points × 10 iterations, LCP scoring, pair-table construction
//! and the k-d tree queries.
//!
//! `cargo bench --bench pose` (single-threaded throughout: nothing here spawns threads).

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Vector3};
use physcell::pose::cluster::{ClusterOptions, cluster_candidates};
use physcell::pose::icp::{IcpOptions, IcpWorkspace, trimmed_icp};
use physcell::pose::lcp::lcp;
use physcell::pose::model::ModelIndex;
use physcell::pose::rigid::geodesic_distance;
use physcell::pose::super4pcs::{PairTable, Super4pcsOptions, match_segment};

#[path = "../tests/pose/shapes.rs"]
mod common;
use common::{Shape, ViewSpec, model, view};

/// The deterministic configuration of the rate tests: stop at 2000 candidates.
fn matching_options(seed: u64) -> Super4pcsOptions {
    Super4pcsOptions {
        time_budget: None,
        max_bases: Some(3000),
        max_candidates: 2000,
        seed,
        ..Super4pcsOptions::default()
    }
}

fn matching(c: &mut Criterion) {
    let mut g = c.benchmark_group("match_and_cluster");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    for shape in Shape::ALL {
        let m = ModelIndex::new(&model(shape)).unwrap();
        let table = PairTable::new(&m, matching_options(0).model_spacing()).unwrap();
        // Four views, matched in turn, so one lucky or unlucky view does not set the figure.
        let views: Vec<_> = (0..4)
            .map(|k| view(shape, 1000 + k, ViewSpec::default()))
            .collect();
        let mut k = 0;
        g.bench_function(shape.name(), |b| {
            b.iter(|| {
                let v = &views[k % views.len()];
                k += 1;
                let r = match_segment(&m, &table, &v.segment, &matching_options(k as u64)).unwrap();
                let rot = |a: &_, b: &_| shape.rotation_error(a, b);
                let h = cluster_candidates(&r.candidates, &ClusterOptions::default(), rot).unwrap();
                black_box((r.candidates.len(), h.hypotheses.len()))
            })
        });
    }
    g.finish();
}

fn model_preparation(c: &mut Criterion) {
    let mut g = c.benchmark_group("model_preparation");
    g.sample_size(10);
    let cloud = model(Shape::NotchedBox);
    let m = ModelIndex::new(&cloud).unwrap();
    g.bench_function("model_index_2000", |b| {
        b.iter(|| black_box(ModelIndex::new(&cloud).unwrap().diameter()))
    });
    g.bench_function("pair_table_notched_box", |b| {
        b.iter(|| {
            black_box(
                PairTable::new(&m, matching_options(0).model_spacing())
                    .unwrap()
                    .pair_count(),
            )
        })
    });
    g.finish();
}

fn refinement(c: &mut Criterion) {
    let mut g = c.benchmark_group("icp");
    let shape = Shape::NotchedBox;
    let v = view(shape, 3, ViewSpec::default());
    let scene: Vec<_> = v.segment.points.iter().take(1000).copied().collect();
    let start = Isometry3::new(
        Vector3::new(0.004, -0.003, 0.005),
        Vector3::new(0.03, 0.0, -0.02),
    ) * v.truth;
    // Exactly 10 iterations: no convergence test can stop it early.
    let options = IcpOptions {
        max_iterations: 10,
        relative_fitness: 0.0,
        relative_rmse: 0.0,
        ..IcpOptions::default()
    };
    for n in [2000, 10_000] {
        let m = ModelIndex::new(&shape.sample(n, 77)).unwrap();
        let mut ws = IcpWorkspace::new();
        let r = trimmed_icp(&m, &scene, &start, &options, &mut ws).unwrap();
        assert_eq!(r.iterations, 10);
        g.bench_function(format!("1000_points_10_iterations_model_{n}"), |b| {
            b.iter(|| {
                black_box(
                    trimmed_icp(&m, &scene, &start, &options, &mut ws)
                        .unwrap()
                        .fitness,
                )
            })
        });
    }
    g.finish();
}

fn scoring(c: &mut Criterion) {
    let mut g = c.benchmark_group("lcp");
    let shape = Shape::NotchedBox;
    let m = ModelIndex::new(&model(shape)).unwrap();
    let v = view(shape, 3, ViewSpec::default());
    let seg: Vec<_> = v
        .segment
        .points
        .iter()
        .step_by(v.segment.len() / 300)
        .take(300)
        .copied()
        .collect();
    let wrong = Isometry3::new(Vector3::new(0.03, 0.0, 0.0), Vector3::new(0.0, 0.0, 1.0)) * v.truth;
    g.bench_function("300_points_true_pose", |b| {
        b.iter(|| black_box(lcp(&m, &seg, &v.truth, 0.005)))
    });
    g.bench_function("300_points_wrong_pose", |b| {
        b.iter(|| black_box(lcp(&m, &seg, &wrong, 0.005)))
    });
    g.finish();

    let mut g = c.benchmark_group("kdtree_2000");
    let inv = v.truth.inverse();
    let near: Vec<_> = v
        .segment
        .points
        .iter()
        .take(1000)
        .map(|p| inv * p)
        .collect();
    let far: Vec<_> = near
        .iter()
        .map(|p| p + Vector3::new(0.0, 0.0, 0.08))
        .collect();
    for (name, qs) in [("near", &near), ("far", &far)] {
        g.bench_function(format!("nearest_{name}_1000"), |b| {
            b.iter(|| {
                qs.iter()
                    .map(|q| m.tree().nearest(q).distance_squared)
                    .sum::<f64>()
            })
        });
        for r in [0.0015, 0.005] {
            g.bench_function(format!("nearest_within_{r}_{name}_1000"), |b| {
                b.iter(|| {
                    qs.iter()
                        .filter(|q| m.tree().nearest_within(q, r).is_some())
                        .count()
                })
            });
        }
    }
    g.finish();
    black_box(geodesic_distance);
}

criterion_group!(benches, matching, model_preparation, refinement, scoring);
criterion_main!(benches);
