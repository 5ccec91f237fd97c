//! Super4PCS and clustering on synthetic partial views: recovery rates on the asymmetric
//! shapes, determinism, and input errors.

use std::time::Duration;

use super::shapes::{Shape, ViewSpec, model, view};
use nalgebra::{Point3, Vector3};
use physcell::pose::cloud::PointCloud;
use physcell::pose::cluster::{ClusterOptions, cluster_candidates};
use physcell::pose::model::ModelIndex;
use physcell::pose::report::{hypothesis_report, pose_error};
use physcell::pose::super4pcs::{
    EarlyStop, MatchError, PairTable, StopReason, Super4pcsOptions, match_segment,
};

/// The deterministic configuration of the rate tests (the one of BENCHMARKS.md's "Pose
/// hypotheses core"): no wall-clock budget, stop at 2000 candidates or 3000 bases, no early stop
/// (with it, measured on 2026-12-24: the L-prism's 5° coverage falls from 38/40 to 36/40,
/// its 10° rates stay at 38/40).
fn test_options(seed: u64) -> Super4pcsOptions {
    Super4pcsOptions {
        time_budget: None,
        max_bases: Some(3000),
        max_candidates: 2000,
        early_stop: None,
        seed,
        ..Super4pcsOptions::default()
    }
}

const CASES: u64 = 40;

/// Recovery over `cases` seeded random views of `shape`: views whose best-LCP candidate is
/// within 10° / 2 cm, that have a candidate within 5°, and whose ~25 clustered hypotheses
/// keep one within 10° / 2 cm (rotations up to the shape's symmetries); and the hypotheses
/// per view.
struct Recovery {
    best: u64,
    any_within_5: u64,
    clustered: u64,
    hypotheses_per_view: f64,
}

fn recovery(shape: Shape, cases: u64) -> Recovery {
    let m = ModelIndex::new(&model(shape)).unwrap();
    let table = PairTable::new(&m, test_options(0).model_spacing()).unwrap();
    let (mut best, mut any_within_5, mut clustered) = (0, 0, 0);
    let mut hypotheses = 0;
    for case in 0..cases {
        let v = view(shape, 1000 + case, ViewSpec::default());
        let r = match_segment(&m, &table, &v.segment, &test_options(case)).unwrap();
        if r.candidates.is_empty() {
            continue;
        }
        let rot = |a: &_, b: &_| shape.rotation_error(a, b);
        let copts = ClusterOptions {
            seed: case,
            ..ClusterOptions::default()
        };
        let c = cluster_candidates(&r.candidates, &copts, rot).unwrap();
        hypotheses += c.hypotheses.len();
        let rep = hypothesis_report(&r.candidates, &c.hypotheses, &v.truth, rot).unwrap();
        if rep.all_max_lcp.rotation < 10f64.to_radians() && rep.all_max_lcp.translation < 0.02 {
            best += 1;
        }
        if rep.all_min_rotation.rotation < 5f64.to_radians() {
            any_within_5 += 1;
        }
        if c.hypotheses.iter().any(|h| {
            let e = pose_error(&h.pose, &v.truth, rot);
            e.rotation < 10f64.to_radians() && e.translation < 0.02
        }) {
            clustered += 1;
        }
    }
    let r = Recovery {
        best,
        any_within_5,
        clustered,
        hypotheses_per_view: hypotheses as f64 / cases as f64,
    };
    println!(
        "{}: best-LCP within 10°/2 cm {}/{cases}, a candidate within 5° {}/{cases}, \
         clustered within 10°/2 cm {}/{cases}, {:.1} hypotheses per view",
        shape.name(),
        r.best,
        r.any_within_5,
        r.clustered,
        r.hypotheses_per_view
    );
    r
}

/// (a) best-LCP within 10° / 2 cm on ≥ 85 % and a candidate within 5° on ≥ 95 % of 40 random
/// views per asymmetric shape; (b) the ~25 clustered hypotheses keep one within 10° / 2 cm on
/// ≥ 95 %.
#[test]
fn asymmetric_shapes_are_recovered_from_partial_cluttered_views() {
    for shape in Shape::ASYMMETRIC {
        let r = recovery(shape, CASES);
        let name = shape.name();
        assert!(r.best * 100 >= 85 * CASES, "{name}: best-LCP {}", r.best);
        assert!(
            r.any_within_5 * 100 >= 95 * CASES,
            "{name}: {}",
            r.any_within_5
        );
        assert!(r.clustered * 100 >= 95 * CASES, "{name}: {}", r.clustered);
        assert!(r.hypotheses_per_view <= 25.0);
    }
}

/// The box and the cylinder, up to their symmetries (the box's half turns, the cylinder's
/// turns about its axis): BENCHMARKS.md's 40/40 on every count, here on 16 views each.
#[test]
fn symmetric_shapes_are_recovered_up_to_their_symmetries() {
    const VIEWS: u64 = 16;
    for shape in [Shape::Box, Shape::Cylinder] {
        let r = recovery(shape, VIEWS);
        let name = shape.name();
        assert_eq!(r.best, VIEWS, "{name}: best-LCP");
        assert_eq!(r.any_within_5, VIEWS, "{name}: 5° coverage");
        assert_eq!(r.clustered, VIEWS, "{name}: clustered coverage");
        assert!(r.hypotheses_per_view <= 25.0);
    }
}

/// (d) The same seed and caps give the same candidates, bit for bit.
#[test]
fn same_seed_and_caps_give_identical_candidates() {
    let m = ModelIndex::new(&model(Shape::NotchedBox)).unwrap();
    let v = view(Shape::NotchedBox, 7, ViewSpec::default());
    let opts = Super4pcsOptions {
        max_candidates: 500,
        ..Super4pcsOptions::deterministic(200, 3)
    };
    let table = PairTable::new(&m, opts.model_spacing()).unwrap();
    let a = match_segment(&m, &table, &v.segment, &opts).unwrap();
    let b = match_segment(&m, &table, &v.segment, &opts).unwrap();
    assert!(!a.candidates.is_empty());
    assert_eq!(a.candidates, b.candidates);
    assert_eq!(a.stats.bases_tried, b.stats.bases_tried);
    let other = match_segment(
        &m,
        &table,
        &v.segment,
        &Super4pcsOptions { seed: 4, ..opts },
    )
    .unwrap();
    assert_ne!(a.candidates, other.candidates, "the seed must matter");
}

/// Bases run on every core, yet the candidates are those of one thread, bit for bit.
#[test]
fn candidates_do_not_depend_on_the_thread_count() {
    let m = ModelIndex::new(&model(Shape::LPrism)).unwrap();
    let v = view(Shape::LPrism, 21, ViewSpec::default());
    let opts = Super4pcsOptions::deterministic(120, 5);
    let table = PairTable::new(&m, opts.model_spacing()).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| match_segment(&m, &table, &v.segment, &opts).unwrap())
    };
    let (one, three) = (run(1), run(3));
    assert!(!one.candidates.is_empty());
    assert_eq!(one.candidates, three.candidates);
    assert_eq!(one.stats.bases_tried, three.stats.bases_tried);
    assert_eq!(one.stats.congruent_sets, three.stats.congruent_sets);
}

/// Once the best LCP stops rising the run ends early, after at least `min_bases` and at
/// least twice the bases its best took; without the rule it tries them all.
#[test]
fn a_converged_run_stops_early() {
    let m = ModelIndex::new(&model(Shape::NotchedBox)).unwrap();
    let v = view(Shape::NotchedBox, 3, ViewSpec::default());
    let rule = EarlyStop::default();
    let on = Super4pcsOptions {
        early_stop: Some(rule),
        ..Super4pcsOptions::deterministic(400, 0)
    };
    let table = PairTable::new(&m, on.model_spacing()).unwrap();
    let early = match_segment(&m, &table, &v.segment, &on).unwrap();
    assert_eq!(early.stats.stop, StopReason::Converged);
    assert!(early.stats.bases_tried >= rule.min_bases && early.stats.bases_tried < 400);
    let all = Super4pcsOptions {
        early_stop: None,
        ..on.clone()
    };
    let full = match_segment(&m, &table, &v.segment, &all).unwrap();
    assert_eq!(full.stats.bases_tried, 400);
    assert_eq!(full.stats.stop, StopReason::MaxBases);
    // The early run's candidates are the full run's first ones (the same bases, in order).
    assert_eq!(
        early.candidates[..],
        full.candidates[..early.candidates.len()]
    );
}

/// Caps and the budget end a run and say why.
#[test]
fn caps_and_budget_stop_the_run() {
    let m = ModelIndex::new(&model(Shape::Box)).unwrap();
    let v = view(Shape::Box, 11, ViewSpec::default());
    let base = Super4pcsOptions::deterministic(5, 0);
    let table = PairTable::new(&m, base.model_spacing()).unwrap();
    let r = match_segment(&m, &table, &v.segment, &base).unwrap();
    assert_eq!(r.stats.bases_tried, 5);
    assert_eq!(r.stats.stop, StopReason::MaxBases);
    let capped = Super4pcsOptions {
        max_candidates: 10,
        ..Super4pcsOptions::deterministic(1000, 0)
    };
    let r = match_segment(&m, &table, &v.segment, &capped).unwrap();
    assert_eq!(r.candidates.len(), 10);
    assert_eq!(r.stats.stop, StopReason::MaxCandidates);
    let timed = Super4pcsOptions {
        time_budget: Some(Duration::from_millis(30)),
        max_bases: Some(usize::MAX),
        early_stop: None,
        ..Super4pcsOptions::default()
    };
    let r = match_segment(&m, &table, &v.segment, &timed).unwrap();
    // What ended it is the budget (how soon after it is the benchmarks' concern).
    assert_eq!(r.stats.stop, StopReason::TimeBudget);
    assert!(r.stats.bases_tried > 0, "{:?}", r.stats);
}

/// (e) Bad input is an error, never a hang or an identity pose.
#[test]
fn bad_segments_are_rejected_with_clear_errors() {
    let m = ModelIndex::new(&model(Shape::Box)).unwrap();
    let opts = Super4pcsOptions::deterministic(10, 0);
    let table = PairTable::new(&m, opts.model_spacing()).unwrap();
    let v = view(Shape::Box, 3, ViewSpec::default());

    let empty = PointCloud::with_normals(vec![], vec![]).unwrap();
    assert_eq!(
        match_segment(&m, &table, &empty, &opts).unwrap_err(),
        MatchError::EmptySegment
    );

    let mut nan = v.segment.clone();
    nan.points[17].y = f64::NAN;
    assert_eq!(
        match_segment(&m, &table, &nan, &opts).unwrap_err(),
        MatchError::NonFinite { index: 17 }
    );

    let no_normals = PointCloud::new(v.segment.points.clone());
    assert_eq!(
        match_segment(&m, &table, &no_normals, &opts).unwrap_err(),
        MatchError::MissingNormals
    );

    // δ of 5 (metres, i.e. millimetres typed as metres) against a 20 cm segment.
    let mm = Super4pcsOptions {
        delta: 5.0,
        ..opts.clone()
    };
    assert!(matches!(
        match_segment(&m, &table, &v.segment, &mm).unwrap_err(),
        MatchError::DeltaOutOfScale { .. } | MatchError::PairTableMismatch { .. }
    ));
    let table_mm = PairTable::new(&m, 5.0).unwrap_err();
    assert!(
        matches!(
            table_mm,
            MatchError::InvalidOption {
                name: "spacing",
                ..
            }
        ),
        "{table_mm:?}"
    );
    // The same segment expressed in millimetres, δ in metres: δ < 1e-4 · extent.
    let in_mm = PointCloud::with_normals(
        v.segment.points.iter().map(|p| p * 1000.0).collect(),
        v.segment.normals.clone().unwrap(),
    )
    .unwrap();
    assert!(matches!(
        match_segment(&m, &table, &in_mm, &opts).unwrap_err(),
        MatchError::DeltaOutOfScale { .. }
    ));

    let few = PointCloud::with_normals(
        (0..10)
            .map(|i| Point3::new(i as f64 * 0.01, 0.0, 0.6))
            .collect(),
        vec![Vector3::z(); 10],
    )
    .unwrap();
    assert!(matches!(
        match_segment(&m, &table, &few, &opts).unwrap_err(),
        MatchError::TooFewPoints { .. }
    ));

    let bad = Super4pcsOptions {
        overlap: 0.0,
        ..opts.clone()
    };
    assert!(matches!(
        match_segment(&m, &table, &v.segment, &bad).unwrap_err(),
        MatchError::InvalidOption {
            name: "overlap",
            ..
        }
    ));
}

/// A segment of something else entirely yields no good candidate, not a made-up pose.
#[test]
fn unrelated_segment_gives_no_confident_candidate() {
    let m = ModelIndex::new(&model(Shape::LPrism)).unwrap();
    let opts = Super4pcsOptions::deterministic(100, 0);
    let table = PairTable::new(&m, opts.model_spacing()).unwrap();
    // A 30 cm flat patch: no placement of the L-prism explains most of it.
    let mut pts = Vec::new();
    for i in 0..60 {
        for j in 0..60 {
            pts.push(Point3::new(
                i as f64 * 0.005 - 0.15,
                j as f64 * 0.005 - 0.15,
                0.6,
            ));
        }
    }
    let mut seg = PointCloud::new(pts);
    seg.estimate_normals(20, &Point3::origin()).unwrap();
    let r = match_segment(&m, &table, &seg, &opts).unwrap();
    assert!(r.best().is_none_or(|b| b.lcp < 0.5), "{:?}", r.best());
}
