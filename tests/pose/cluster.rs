//! Two-level clustering and the Table 1 report on hand-made candidate sets.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::pose::cluster::{ClusterError, ClusterOptions, Representative, cluster_candidates};
use physcell::pose::report::{ReportError, hypothesis_report};
use physcell::pose::rigid::{fit_rigid, geodesic_distance};
use physcell::pose::super4pcs::Candidate;
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `n` candidates scattered around each of the given modes (≤ 3 mm, ≤ 3°).
fn modes(
    centres: &[(Vector3<f64>, UnitQuaternion<f64>, f64)],
    n: usize,
    seed: u64,
) -> Vec<Candidate> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for (t, r, lcp) in centres {
        for _ in 0..n {
            let dt = Vector3::from_fn(|_, _| rng.random_range(-0.003..0.003));
            let dr = UnitQuaternion::from_scaled_axis(Vector3::from_fn(|_, _| {
                rng.random_range(-0.03..0.03)
            }));
            out.push(Candidate {
                pose: Isometry3::from_parts(Translation3::from(t + dt), dr * r),
                lcp: lcp - rng.random_range(0.0..0.2),
            });
        }
    }
    out
}

#[test]
fn clusters_find_every_translation_and_rotation_mode() {
    let r0 = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
    let r1 = r0 * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    let centres = [
        (Vector3::new(0.0, 0.0, 0.6), r0, 0.9),
        (Vector3::new(0.0, 0.0, 0.6), r1, 0.8),
        (Vector3::new(0.1, 0.0, 0.6), r0, 0.5),
        (Vector3::new(-0.1, 0.05, 0.65), r1, 0.4),
    ];
    let cands = modes(&centres, 300, 1);
    let opts = ClusterOptions {
        translation_clusters: 3,
        rotation_clusters: 2,
        ..ClusterOptions::default()
    };
    for representative in [Representative::Medoid, Representative::MaxLcp] {
        let c = cluster_candidates(
            &cands,
            &ClusterOptions {
                representative,
                ..opts.clone()
            },
            geodesic_distance,
        )
        .unwrap();
        assert!(c.hypotheses.len() <= 6);
        assert_eq!(
            c.hypotheses.iter().map(|h| h.size).sum::<usize>(),
            cands.len()
        );
        for (t, r, _) in &centres {
            let hit = c.hypotheses.iter().any(|h| {
                (h.pose.translation.vector - t).norm() < 0.01
                    && geodesic_distance(&h.pose.rotation, r) < 0.1
            });
            assert!(hit, "{representative:?}: mode at {t} missed");
        }
        // Best first.
        assert!(
            c.hypotheses
                .windows(2)
                .all(|w| w[0].best_lcp >= w[1].best_lcp)
        );
        assert!(
            (c.hypotheses[0].best_lcp - cands.iter().map(|c| c.lcp).fold(0.0, f64::max)).abs()
                < 1e-12
        );
    }
}

#[test]
fn a_symmetry_aware_distance_merges_symmetric_modes() {
    let r0 = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
    let flip = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    let centres = [
        (Vector3::new(0.0, 0.0, 0.6), r0, 0.9),
        (Vector3::new(0.0, 0.0, 0.6), r0 * flip, 0.9),
    ];
    let cands = modes(&centres, 200, 2);
    // Distance modulo the 180° turn about the model z axis.
    let sym = |a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>| {
        geodesic_distance(a, b).min(geodesic_distance(&(a * flip), b))
    };
    let opts = ClusterOptions {
        translation_clusters: 1,
        rotation_clusters: 2,
        ..ClusterOptions::default()
    };
    let plain = cluster_candidates(&cands, &opts, geodesic_distance).unwrap();
    let aware = cluster_candidates(&cands, &opts, sym).unwrap();
    // Plain: the two flips are two clusters of 200. Aware: they are one mode, split arbitrarily.
    let mut sizes: Vec<usize> = plain.hypotheses.iter().map(|h| h.size).collect();
    sizes.sort_unstable();
    assert_eq!(sizes, vec![200, 200]);
    for h in &aware.hypotheses {
        let r = h.pose.rotation;
        assert!(sym(&r, &r0) < 0.1);
    }
}

#[test]
fn clustering_is_deterministic_and_validates_input() {
    let cands = modes(
        &[(Vector3::new(0.0, 0.0, 0.6), UnitQuaternion::identity(), 0.9)],
        500,
        3,
    );
    let o = ClusterOptions::default();
    let a = cluster_candidates(&cands, &o, geodesic_distance).unwrap();
    let b = cluster_candidates(&cands, &o, geodesic_distance).unwrap();
    assert_eq!(a, b);
    assert!(a.hypotheses.len() <= 25);
    assert_eq!(
        cluster_candidates(&[], &o, geodesic_distance).unwrap_err(),
        ClusterError::NoCandidates
    );
    let nan = |_: &UnitQuaternion<f64>, _: &UnitQuaternion<f64>| f64::NAN;
    assert!(matches!(
        cluster_candidates(&cands, &o, nan),
        Err(ClusterError::BadDistance { .. })
    ));
    let zero = ClusterOptions {
        rotation_clusters: 0,
        ..o.clone()
    };
    assert!(matches!(
        cluster_candidates(&cands, &zero, geodesic_distance),
        Err(ClusterError::InvalidOption {
            name: "rotation_clusters",
            ..
        })
    ));
    // Fewer candidates than clusters: each its own hypothesis.
    let few = &cands[..3];
    let c = cluster_candidates(few, &o, geodesic_distance).unwrap();
    assert!(c.hypotheses.len() <= 3 && !c.hypotheses.is_empty());
}

#[test]
fn report_reads_off_the_table_1_rows() {
    let truth = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.6), UnitQuaternion::identity());
    let at = |x: f64, deg: f64, lcp: f64| Candidate {
        pose: Isometry3::from_parts(
            Translation3::new(x, 0.0, 0.6),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), deg.to_radians()),
        ),
        lcp,
    };
    let cands = [
        at(0.02, 1.0, 0.5),
        at(0.001, 30.0, 0.6),
        at(0.05, 90.0, 0.9),
    ];
    let clustered = cluster_candidates(
        &cands,
        &ClusterOptions {
            translation_clusters: 3,
            rotation_clusters: 1,
            ..ClusterOptions::default()
        },
        geodesic_distance,
    )
    .unwrap();
    let rep = hypothesis_report(&cands, &clustered.hypotheses, &truth, geodesic_distance).unwrap();
    assert!((rep.all_max_lcp.rotation.to_degrees() - 90.0).abs() < 1e-9);
    assert!((rep.all_min_rotation.rotation.to_degrees() - 1.0).abs() < 1e-9);
    assert!((rep.all_min_rotation.translation - 0.02).abs() < 1e-12);
    assert!((rep.all_min_translation.translation - 0.001).abs() < 1e-12);
    assert!((rep.all_min_translation.rotation.to_degrees() - 30.0).abs() < 1e-9);
    assert_eq!(rep.candidates, 3);
    assert_eq!(
        hypothesis_report(&[], &clustered.hypotheses, &truth, geodesic_distance).unwrap_err(),
        ReportError::NoCandidates
    );
}

proptest! {
    #![proptest_config(crate::common::seeded(256))]

    /// The 4-point closed-form fit recovers any rigid transform of a non-degenerate quad.
    #[test]
    fn fit_rigid_recovers_random_transforms(
        axis in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
        angle in 0.0f64..3.1,
        t in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
    ) {
        let axis = Vector3::new(axis.0, axis.1, axis.2);
        prop_assume!(axis.norm() > 1e-3);
        let truth = Isometry3::from_parts(
            Translation3::new(t.0, t.1, t.2),
            UnitQuaternion::from_scaled_axis(axis.normalize() * angle),
        );
        let from = [
            nalgebra::Point3::new(0.0, 0.0, 0.0),
            nalgebra::Point3::new(0.08, 0.01, 0.0),
            nalgebra::Point3::new(0.02, 0.06, 0.0),
            nalgebra::Point3::new(0.07, 0.05, 0.001),
        ];
        let to: Vec<_> = from.iter().map(|p| truth * p).collect();
        let fit = fit_rigid(&from, &to).unwrap();
        prop_assert!(fit.rms < 1e-9);
        prop_assert!(geodesic_distance(&fit.transform.rotation, &truth.rotation) < 1e-7);
        prop_assert!((fit.transform.translation.vector - truth.translation.vector).norm() < 1e-9);
    }

    /// The geodesic distance is a metric on rotations: symmetric, zero on equal rotations,
    /// and obeys the triangle inequality.
    #[test]
    fn geodesic_distance_is_a_metric(
        a in (-3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0),
        b in (-3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0),
        c in (-3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0),
    ) {
        let q = |v: (f64, f64, f64)| UnitQuaternion::from_scaled_axis(Vector3::new(v.0, v.1, v.2));
        let (qa, qb, qc) = (q(a), q(b), q(c));
        prop_assert!(geodesic_distance(&qa, &qa) < 1e-6);
        prop_assert!((geodesic_distance(&qa, &qb) - geodesic_distance(&qb, &qa)).abs() < 1e-12);
        prop_assert!(geodesic_distance(&qa, &qc) <= geodesic_distance(&qa, &qb) + geodesic_distance(&qb, &qc) + 1e-9);
    }
}
