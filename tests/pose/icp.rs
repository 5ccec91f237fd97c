//! (c) Trimmed point-to-plane ICP recovers known poses from ~5° / 1 cm off; trimming
//! tolerates 20 % outliers that bias untrimmed ICP.

use super::shapes::{Shape, ViewSpec, gaussian, view};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use physcell::pose::icp::{IcpError, IcpOptions, IcpWorkspace, RobustKernel, trimmed_icp};
use physcell::pose::model::ModelIndex;
use physcell::pose::report::pose_error;
use physcell::pose::rigid::geodesic_distance;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `truth` moved by `deg` degrees about a random axis through the object and `cm` in a random
/// direction.
fn perturbed(truth: &Isometry3<f64>, deg: f64, cm: f64, rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let axis = Unit::new_normalize(Vector3::from_fn(|_, _| gaussian(rng)));
    let dir = Vector3::from_fn(|_, _| gaussian(rng)).normalize();
    let r = UnitQuaternion::from_axis_angle(&axis, deg.to_radians());
    Isometry3::from_parts(
        Translation3::from(truth.translation.vector + dir * cm / 100.0),
        r * truth.rotation,
    )
}

/// The refinement model: 10 000 surface points (the scene search refines against the mesh's
/// dense sampling). With the matcher's 2000 points (~4 mm apart) scene points near an edge
/// find their nearest model point on the other face and bias the fit by ~1–2 mm.
fn dense_model(shape: Shape) -> physcell::pose::cloud::PointCloud {
    shape.sample(10_000, 0xabcdef ^ shape as u64)
}

/// Errors (degrees, millimetres) of ICP runs over `cases` views.
fn run(
    shape: Shape,
    spec: ViewSpec,
    options: &IcpOptions,
    cases: u64,
    corrupt: bool,
) -> Vec<(f64, f64)> {
    let m = ModelIndex::new(&dense_model(shape)).unwrap();
    let mut ws = IcpWorkspace::new();
    (0..cases)
        .map(|case| {
            let v = view(shape, 500 + case, spec);
            let mut rng = ChaCha8Rng::seed_from_u64(case);
            let mut scene = v.segment.points[..v.object_points].to_vec();
            if corrupt {
                // 20 % of the final cloud: points 5–12 mm behind the surface along the ray
                // (mixed pixels at depth edges, a surface just behind) — all within the
                // correspondence distance, so only trimming can reject them.
                let n = scene.len() / 4;
                for k in 0..n {
                    let p = scene[(k * 7) % scene.len()];
                    let shift = rng.random_range(0.005..0.012);
                    scene.push(Point3::from(p.coords * (1.0 + shift / p.coords.norm())));
                }
            }
            let start = perturbed(&v.truth, 5.0, 1.0, &mut rng);
            let r = trimmed_icp(&m, &scene, &start, options, &mut ws).unwrap();
            let e = pose_error(&r.transform, &v.truth, geodesic_distance);
            (e.rotation.to_degrees(), e.translation * 1000.0)
        })
        .collect()
}

fn worst(errs: &[(f64, f64)]) -> (f64, f64) {
    errs.iter()
        .fold((0.0, 0.0), |(r, t), e| (f64::max(r, e.0), f64::max(t, e.1)))
}

fn mean(errs: &[(f64, f64)]) -> (f64, f64) {
    let n = errs.len() as f64;
    let s = errs.iter().fold((0.0, 0.0), |(r, t), e| (r + e.0, t + e.1));
    (s.0 / n, s.1 / n)
}

#[test]
fn recovers_pose_from_5_degrees_and_1_cm_without_noise() {
    let clean = ViewSpec {
        noise: 0.0,
        outlier_fraction: 0.0,
        neighbour: false,
        ..ViewSpec::default()
    };
    // No outliers: TrICP's overlap parameter is 1 (see `IcpOptions::trim_ratio`).
    let options = IcpOptions {
        trim_ratio: 1.0,
        ..IcpOptions::default()
    };
    for shape in [Shape::LPrism, Shape::NotchedBox, Shape::Box] {
        let errs = run(shape, clean, &options, 16, false);
        let (r, t) = worst(&errs);
        println!("{} noise-free: worst {r:.3}° {t:.3} mm", shape.name());
        assert!(r < 1.0 && t < 2.0, "{}: {errs:?}", shape.name());
    }
}

#[test]
fn recovers_pose_to_the_noise_level_with_1mm_noise() {
    let noisy = ViewSpec {
        outlier_fraction: 0.0,
        neighbour: false,
        ..ViewSpec::default()
    };
    let options = IcpOptions {
        trim_ratio: 1.0,
        ..IcpOptions::default()
    };
    for shape in [Shape::LPrism, Shape::NotchedBox] {
        let errs = run(shape, noisy, &options, 16, false);
        let (r, t) = worst(&errs);
        let (mr, mt) = mean(&errs);
        println!(
            "{} 1 mm noise: mean {mr:.3}° {mt:.3} mm, worst {r:.3}° {t:.3} mm",
            shape.name()
        );
        // σ = 1 mm per coordinate: the pose is found to the noise level.
        assert!(r < 1.0 && t < 2.0, "{}: {errs:?}", shape.name());
    }
}

#[test]
fn trimming_tolerates_outliers_that_bias_plain_icp() {
    let clean = ViewSpec {
        noise: 0.0,
        outlier_fraction: 0.0,
        neighbour: false,
        ..ViewSpec::default()
    };
    let trimmed = IcpOptions::default();
    let untrimmed = IcpOptions {
        trim_ratio: 1.0,
        ..IcpOptions::default()
    };
    let huber = IcpOptions {
        trim_ratio: 1.0,
        kernel: RobustKernel::Huber { k: 0.002 },
        ..IcpOptions::default()
    };
    let shape = Shape::NotchedBox;
    let t_err = run(shape, clean, &trimmed, 16, true);
    let u_err = run(shape, clean, &untrimmed, 16, true);
    let h_err = run(shape, clean, &huber, 16, true);
    let (tm, um, hm) = (mean(&t_err), mean(&u_err), mean(&h_err));
    println!(
        "20 % outliers: trimmed mean {:.3}° {:.3} mm, untrimmed {:.3}° {:.3} mm, Huber {:.3}° {:.3} mm",
        tm.0, tm.1, um.0, um.1, hm.0, hm.1
    );
    let (tr, tt) = worst(&t_err);
    assert!(tr < 1.0 && tt < 2.0, "trimmed: {t_err:?}");
    assert!(
        um.1 > 2.0 * tm.1,
        "untrimmed should be clearly worse: {u_err:?} vs {t_err:?}"
    );
}

#[test]
fn icp_reports_fitness_and_rejects_bad_input() {
    let m = ModelIndex::new(&dense_model(Shape::Box)).unwrap();
    let v = view(
        Shape::Box,
        1,
        ViewSpec {
            noise: 0.0,
            outlier_fraction: 0.0,
            ..ViewSpec::default()
        },
    );
    let scene = &v.segment.points[..v.object_points];
    let mut ws = IcpWorkspace::new();
    let r = trimmed_icp(&m, scene, &v.truth, &IcpOptions::default(), &mut ws).unwrap();
    assert!(r.fitness > 0.99, "{r:?}");
    // Point-to-point distance to the nearest of 10 000 samples (~1.9 mm apart).
    assert!(r.inlier_rmse < 0.0015, "{r:?}");
    assert!(r.iterations <= IcpOptions::default().max_iterations);

    assert_eq!(
        trimmed_icp(&m, &[], &v.truth, &IcpOptions::default(), &mut ws).unwrap_err(),
        IcpError::EmptyScene
    );
    let nan = [Point3::new(0.0, f64::NAN, 0.6)];
    assert_eq!(
        trimmed_icp(&m, &nan, &v.truth, &IcpOptions::default(), &mut ws).unwrap_err(),
        IcpError::NonFinite { index: 0 }
    );
    let bad = IcpOptions {
        trim_ratio: 0.0,
        ..IcpOptions::default()
    };
    assert!(matches!(
        trimmed_icp(&m, scene, &v.truth, &bad, &mut ws).unwrap_err(),
        IcpError::InvalidOption {
            name: "trim_ratio",
            ..
        }
    ));
    // Nothing within reach: the pose comes back unchanged with zero fitness, no error.
    let far: Vec<Point3<f64>> = scene
        .iter()
        .map(|p| p + Vector3::new(1.0, 0.0, 0.0))
        .collect();
    let r = trimmed_icp(&m, &far, &v.truth, &IcpOptions::default(), &mut ws).unwrap();
    assert_eq!(r.fitness, 0.0);
    assert_eq!(r.iterations, 0);
    assert!((r.transform.to_homogeneous() - v.truth.to_homogeneous()).norm() < 1e-12);
}

/// The model's correspondence query (the closest-point grid within its reach, the k-d tree
/// beyond) returns the k-d tree's nearest point, to 1e-9 m, for random queries in and around
/// every test model, and nothing for queries out of range.
#[test]
fn model_nearest_within_matches_the_tree() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    for shape in Shape::ALL {
        for cloud in [super::shapes::model(shape), dense_model(shape)] {
            let m = ModelIndex::new(&cloud).unwrap();
            let (mut lo, mut hi) = (m.points()[0], m.points()[0]);
            for p in m.points() {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
            let mut found = 0;
            for k in 0..5000 {
                // Half the queries near the surface (a model point plus up to 1 cm), half
                // anywhere in the bounding box grown by 2 cm.
                let q = if k % 2 == 0 {
                    let p = m.points()[rng.random_range(0..m.points().len())];
                    p + Vector3::from_fn(|_, _| rng.random_range(-0.01..0.01))
                } else {
                    Point3::from(Vector3::from_fn(|a, _| {
                        rng.random_range(lo[a] - 0.02..hi[a] + 0.02)
                    }))
                };
                // Mostly within the grid's reach; one in ten beyond it, where the tree answers.
                let radius = if k % 10 == 0 {
                    rng.random_range(0.015..0.04)
                } else {
                    rng.random_range(0.0005..=m.grid().reach())
                };
                let truth = m.tree().nearest(&q);
                match m.nearest_within(&q, radius) {
                    Some(n) => {
                        found += 1;
                        let d = (m.points()[n.index] - q).norm();
                        assert!(
                            (d - truth.distance_squared.sqrt()).abs() < 1e-9
                                && (n.distance_squared.sqrt() - d).abs() < 1e-12,
                            "{}: {q:?} r {radius}: {n:?} vs {truth:?}",
                            shape.name()
                        );
                    }
                    None => assert!(
                        truth.distance_squared > radius * radius,
                        "{}: {q:?} r {radius}: missed {truth:?}",
                        shape.name()
                    ),
                }
            }
            assert!(found > 2000, "{}: only {found} found", shape.name());
            let far = [
                Point3::new(hi.x + 0.016, 0.0, 0.0),
                Point3::new(0.0, lo.y - 0.5, 0.0),
                Point3::new(3.0, -2.0, 1.0),
            ];
            for q in far {
                assert_eq!(m.nearest_within(&q, m.grid().reach()), None, "{q:?}");
            }
        }
    }
}
