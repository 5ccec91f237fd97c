//! Depth and ids of simple shapes: planes, a box, a tiny triangle, occlusion.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use physcell::render::{Instance, Renderer};

use super::common::{
    box_entry_depth, camera, convex_hull, cuboid, hull_distance, quad, ray, triangle,
};

#[test]
fn plane_perpendicular_to_the_axis_has_constant_depth() {
    let k = camera();
    let d = 0.537_f32;
    let wall = quad([
        [-1.0, -1.0, d],
        [-1.0, 1.0, d],
        [1.0, 1.0, d],
        [1.0, -1.0, d],
    ]);
    let mut r = Renderer::new();
    r.render_depth(&k, &[Instance::new(&wall, Isometry3::identity(), 3)], None)
        .unwrap();
    assert_eq!((r.width(), r.height()), (640, 480));
    for (&z, &id) in r.depth().iter().zip(r.ids()) {
        assert!(((z - d) / d).abs() < 1e-6, "{z}");
        assert_eq!(id, 3);
    }
}

#[test]
fn tilted_plane_matches_ray_plane_intersection_at_pixel_centres() {
    let k = camera();
    // A 2 m square around (0, 0, 0.6), turned 35° about y and 20° about x.
    let wall = quad([
        [-1.0, -1.0, 0.0],
        [-1.0, 1.0, 0.0],
        [1.0, 1.0, 0.0],
        [1.0, -1.0, 0.0],
    ]);
    let rot = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 35f64.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 20f64.to_radians());
    let pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.6), rot);
    let n = rot * Vector3::z();
    let p0 = pose.translation.vector;
    let inv = pose.inverse();
    let mut r = Renderer::new();
    r.render_depth(&k, &[Instance::new(&wall, pose, 1)], None)
        .unwrap();
    let (mut worst, mut covered) = (0.0_f64, 0);
    for y in 0..k.height {
        for x in 0..k.width {
            let d = ray(&k, x, y);
            let expected = n.dot(&p0) / n.dot(&d);
            // One corner is behind the camera (so this also runs the clipping path) and the
            // image corners see the plane just beyond the square: check coverage too.
            let local = inv * Point3::from(d * expected);
            let edge = local.x.abs().max(local.y.abs());
            let i = (y * k.width + x) as usize;
            if (edge - 1.0).abs() > 1e-4 {
                assert_eq!(r.ids()[i] == 1, edge < 1.0, "pixel {x},{y}");
            }
            if r.ids()[i] == 1 {
                covered += 1;
                let got = f64::from(r.depth()[i]);
                worst = worst.max(((got - expected) / expected).abs());
            }
        }
    }
    assert!(covered > 300_000, "{covered}");
    assert!(worst < 1e-4, "worst relative depth error {worst}");
}

#[test]
fn box_depth_and_silhouette_match_the_analytic_box() {
    let k = camera();
    let h = [0.05_f32, 0.04, 0.03];
    let mesh = cuboid(h, 2);
    for pose in [
        Isometry3::translation(0.02, -0.01, 0.5),
        Isometry3::new(
            Vector3::new(-0.03, 0.02, 0.45),
            Vector3::new(0.5, -0.7, 0.3),
        ),
    ] {
        let mut r = Renderer::new();
        r.render_depth(&k, &[Instance::new(&mesh, pose, 9)], None)
            .unwrap();
        let corners: Vec<[f64; 2]> = (0..8)
            .map(|c| {
                let s = |bit: usize, a: usize| {
                    if c >> bit & 1 == 1 {
                        h[a] as f64
                    } else {
                        -h[a] as f64
                    }
                };
                let p = pose * Point3::new(s(0, 0), s(1, 1), s(2, 2));
                let (u, v) = k.project(&p).unwrap();
                [u, v]
            })
            .collect();
        let hull = convex_hull(corners);
        let mut covered = 0;
        for y in 0..k.height {
            for x in 0..k.width {
                let i = (y * k.width + x) as usize;
                let dist = hull_distance(&hull, [x as f64, y as f64]);
                if dist.abs() > 0.01 {
                    assert_eq!(r.ids()[i] == 9, dist > 0.0, "pixel {x},{y}");
                }
                if r.ids()[i] == 9 {
                    covered += 1;
                    let z = f64::from(r.depth()[i]);
                    // Within 1/100 px of the outline the ray may just miss the analytic box.
                    if let Some(expected) = box_entry_depth(&k, &pose, h, x, y) {
                        assert!(
                            ((z - expected) / expected).abs() < 1e-4,
                            "pixel {x},{y}: {z} vs {expected}"
                        );
                    }
                } else {
                    assert_eq!(r.depth()[i], 0.0);
                }
            }
        }
        assert!(covered > 5000, "{covered}");
    }
    // Seen square on, the front face is the plane z = 0.5 − h_z.
    let mut r = Renderer::new();
    r.render_depth(
        &k,
        &[Instance::new(
            &mesh,
            Isometry3::translation(0.0, 0.0, 0.5),
            1,
        )],
        None,
    )
    .unwrap();
    assert!((r.depth()[240 * 640 + 320] - 0.47).abs() < 1e-6);
}

#[test]
fn a_tiny_triangle_lands_where_k_r_t_projects_it() {
    let k = camera();
    let rot = UnitQuaternion::from_euler_angles(0.3, -0.4, 1.1);
    let pose = Isometry3::from_parts(Translation3::new(0.031, -0.017, 0.43), rot);
    let p = Vector3::new(0.012, 0.021, -0.008);
    // K·(R·p + t) by hand.
    let pc = rot.to_rotation_matrix().matrix() * p + pose.translation.vector;
    let (u, v) = (k.fx * pc.x / pc.z + k.cx, k.fy * pc.y / pc.z + k.cy);
    // The pixel whose centre is nearest.
    let (px, py) = (u.round() as u32, v.round() as u32);
    // A triangle ~3 px across centred on p, facing the camera.
    let s = 0.002_f32;
    let inv = pose.rotation.inverse();
    let offset = |dx: f64, dy: f64| {
        let q = p + inv * Vector3::new(dx, dy, 0.0);
        [q.x as f32, q.y as f32, q.z as f32]
    };
    let s = s as f64;
    let tri = triangle([offset(-s, s), offset(s, s), offset(0.0, -s)]);
    let mut r = Renderer::new();
    r.render_depth(&k, &[Instance::new(&tri, pose, 5)], None)
        .unwrap();
    let covered: Vec<(u32, u32)> = (0..640 * 480u32)
        .filter(|&i| r.ids()[i as usize] == 5)
        .map(|i| (i % 640, i / 640))
        .collect();
    assert!(covered.contains(&(px, py)), "{u},{v}: {covered:?}");
    for &(x, y) in &covered {
        assert!((x as f64 - u).abs() < 3.0 && (y as f64 - v).abs() < 3.0);
    }
    let z = r.depth()[(py * 640 + px) as usize];
    assert!(((z as f64 - pc.z) / pc.z).abs() < 1e-4);
}

#[test]
fn the_nearer_object_wins_in_either_draw_order() {
    let k = camera();
    let near = cuboid([0.05, 0.05, 0.05], 3);
    let far = cuboid([0.08, 0.08, 0.08], 3);
    let a = Instance::new(&near, Isometry3::translation(0.03, 0.0, 0.4), 1);
    let b = Instance::new(&far, Isometry3::translation(-0.03, 0.02, 0.6), 2);
    let mut r = Renderer::new();
    r.render_depth(&k, &[a, b], None).unwrap();
    let (depth_ab, ids_ab) = (r.depth().to_vec(), r.ids().to_vec());
    r.render_depth(&k, &[b, a], None).unwrap();
    assert_eq!(r.depth(), depth_ab.as_slice());
    assert_eq!(r.ids(), ids_ab.as_slice());
    // The image centre is inside both silhouettes: the near box must own it.
    let c = 240 * 640 + 320;
    assert_eq!(ids_ab[c], 1);
    assert!((depth_ab[c] - 0.35).abs() < 1e-5);
    assert!(ids_ab.iter().filter(|&&i| i == 2).count() > 1000);
    alone_matches(&k, &a, &depth_ab, &ids_ab);
}

/// Where the near object is drawn in the pair, the pair's image equals its image alone.
fn alone_matches(
    k: &physcell::config::CameraIntrinsics,
    a: &Instance<'_>,
    depth: &[f32],
    ids: &[u16],
) {
    let mut r = Renderer::new();
    r.render_depth(k, &[*a], None).unwrap();
    for i in 0..depth.len() {
        if r.ids()[i] != 0 {
            assert_eq!((ids[i], depth[i]), (r.ids()[i], r.depth()[i]));
        }
    }
}
