//! (f) Cloud preprocessing: RANSAC plane under outliers, voxel downsampling, statistical
//! outlier removal, normals, and the depth back-projection convention.

use std::collections::HashSet;

use super::shapes::gaussian;
use nalgebra::{Point3, Vector3};
use physcell::config::{CameraIntrinsics, Distortion};
use physcell::pose::cloud::{CloudError, PointCloud};
use physcell::pose::plane::{PlaneFitError, RansacPlaneOptions, fit_plane_ransac};
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn ransac_recovers_a_plane_under_30_percent_outliers() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // Plane through (0, 0, 0.7) with normal tilted towards the camera.
    let normal = Vector3::new(0.1, -0.6, -1.0).normalize();
    let u = normal.cross(&Vector3::x()).normalize();
    let v = normal.cross(&u);
    let origin = Point3::new(0.0, 0.0, 0.7);
    let mut pts: Vec<Point3<f64>> = (0..1400)
        .map(|_| {
            origin
                + u * rng.random_range(-0.2..0.2)
                + v * rng.random_range(-0.2..0.2)
                + normal * 0.001 * gaussian(&mut rng)
        })
        .collect();
    // 600 outliers (30 %): a box-shaped clutter above the plane and uniform noise.
    pts.extend((0..600).map(|_| {
        Point3::new(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            rng.random_range(0.3..0.65),
        )
    }));
    let cloud = PointCloud::new(pts);
    let fit = fit_plane_ransac(&cloud, &RansacPlaneOptions::default()).unwrap();
    let angle = fit
        .plane
        .normal
        .dot(&normal)
        .abs()
        .min(1.0)
        .acos()
        .to_degrees();
    assert!(angle < 0.5, "normal off by {angle}°");
    // The normal faces the camera (origin side) and the plane passes through `origin`.
    assert!(fit.plane.signed_distance(&Point3::origin()) > 0.0);
    assert!(fit.plane.signed_distance(&origin).abs() < 5e-4);
    let inliers: HashSet<usize> = fit.inliers.iter().copied().collect();
    let true_in = (0..1400).filter(|i| inliers.contains(i)).count();
    let false_in = (1400..2000).filter(|i| inliers.contains(i)).count();
    assert!(true_in >= 1390, "{true_in}");
    assert!(false_in <= 15, "{false_in}");
    // Removing the plane leaves (mostly) the clutter.
    let rest = cloud.without(&fit.inliers);
    assert_eq!(rest.len(), 2000 - fit.inliers.len());
    // Same seed, same answer.
    assert_eq!(
        fit,
        fit_plane_ransac(&cloud, &RansacPlaneOptions::default()).unwrap()
    );
}

#[test]
fn ransac_rejects_degenerate_input() {
    let line = PointCloud::new(
        (0..50)
            .map(|i| Point3::new(i as f64 * 0.01, 0.0, 0.5))
            .collect(),
    );
    assert!(matches!(
        fit_plane_ransac(&line, &RansacPlaneOptions::default()),
        Err(PlaneFitError::Degenerate { .. })
    ));
    let two = PointCloud::new(vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0)]);
    assert_eq!(
        fit_plane_ransac(&two, &RansacPlaneOptions::default()),
        Err(PlaneFitError::TooFewPoints { got: 2 })
    );
}

#[test]
fn voxel_downsampling_keeps_one_point_per_occupied_voxel() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let pts: Vec<Point3<f64>> = (0..5000)
        .map(|_| {
            Point3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.05..0.05),
                rng.random_range(0.5..0.55),
            )
        })
        .collect();
    let voxel = 0.01;
    let key = |p: &Point3<f64>| {
        [
            (p.x / voxel).floor() as i64,
            (p.y / voxel).floor() as i64,
            (p.z / voxel).floor() as i64,
        ]
    };
    let occupied: HashSet<[i64; 3]> = pts.iter().map(key).collect();
    let down = PointCloud::new(pts).voxel_downsample(voxel).unwrap();
    assert_eq!(down.len(), occupied.len());
    // Each output point is the centroid of its voxel, so it lies in it; no voxel twice.
    let out: HashSet<[i64; 3]> = down.points.iter().map(key).collect();
    assert_eq!(out, occupied);
    assert!(matches!(
        PointCloud::new(vec![Point3::origin()]).voxel_downsample(0.0),
        Err(CloudError::InvalidParameter {
            name: "voxel_size",
            ..
        })
    ));
}

#[test]
fn statistical_outlier_removal_drops_far_points() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut pts: Vec<Point3<f64>> = (0..2000)
        .map(|_| {
            Point3::new(
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
                0.6 + 0.001 * gaussian(&mut rng),
            )
        })
        .collect();
    let far = [
        Point3::new(0.3, 0.3, 0.9),
        Point3::new(-0.2, 0.1, 0.4),
        Point3::new(0.0, 0.0, 0.75),
        Point3::new(0.12, -0.1, 0.6),
    ];
    pts.extend(far);
    let r = PointCloud::new(pts)
        .remove_statistical_outliers(20, 2.0)
        .unwrap();
    for i in 2000..2004 {
        assert!(!r.kept.contains(&i), "far point {i} kept");
    }
    assert!(r.kept.len() >= 1950, "{}", r.kept.len());
    assert_eq!(r.cloud.len(), r.kept.len());
}

#[test]
fn normals_of_a_sphere_point_outwards_towards_the_camera() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let c = Point3::new(0.0, 0.0, 0.6);
    let pts: Vec<Point3<f64>> = (0..3000)
        .filter_map(|_| {
            let d = Vector3::from_fn(|_, _| gaussian(&mut rng)).normalize();
            // The camera-facing half.
            (d.z < 0.0).then(|| c + d * 0.05)
        })
        .collect();
    let mut cloud = PointCloud::new(pts);
    cloud.estimate_normals(15, &Point3::origin()).unwrap();
    for (p, n) in cloud.points.iter().zip(cloud.normals.as_ref().unwrap()) {
        let radial = (p - c).normalize();
        // Near the rim the outward normal turns away from a camera at finite distance (and
        // the neighbourhood is one-sided); check the part that faces the camera.
        if radial.z < -0.3 {
            assert!(n.dot(&radial) > 0.99, "{n} vs {radial}");
        }
    }
}

fn camera() -> CameraIntrinsics {
    CameraIntrinsics {
        fx: 610.5,
        fy: 600.25,
        cx: 321.7,
        cy: 238.1,
        width: 64,
        height: 48,
        depth_scale: 1.0,
        distortion: Distortion::default(),
    }
}

proptest! {
    #![proptest_config(crate::common::seeded(256))]

    /// Back-projecting a pixel (centres at integer coordinates, as calibration files and
    /// the segments use) and projecting the point again lands on that pixel.
    #[test]
    fn back_projection_round_trips(i in 0u32..64, j in 0u32..48, z in 0.1f64..5.0) {
        let k = camera();
        let (xn, yn) = k.pixel_ray(f64::from(i), f64::from(j));
        let (u, v) = k.project(&Point3::new(xn * z, yn * z, z)).unwrap();
        prop_assert!((u - f64::from(i)).abs() < 1e-9);
        prop_assert!((v - f64::from(j)).abs() < 1e-9);
    }

    /// Voxel downsampling never grows a cloud and never outputs two points in one voxel.
    #[test]
    fn voxel_downsampling_is_a_partition(
        pts in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 1..200),
        voxel in 0.05f64..0.5,
    ) {
        let cloud = PointCloud::new(pts.iter().map(|&(x, y, z)| Point3::new(x, y, z)).collect());
        let down = cloud.voxel_downsample(voxel).unwrap();
        prop_assert!(down.len() <= cloud.len());
        let key = |p: &Point3<f64>| [(p.x / voxel).floor() as i64, (p.y / voxel).floor() as i64, (p.z / voxel).floor() as i64];
        let keys: HashSet<[i64; 3]> = down.points.iter().map(key).collect();
        prop_assert_eq!(keys.len(), down.len());
    }
}
