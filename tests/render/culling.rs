//! Back-face culling.

use nalgebra::{Isometry3, Vector3};
use physcell::render::{Instance, Renderer};

use super::common::{box_span, camera, cuboid, quad};

#[test]
fn culling_a_closed_box_seen_from_outside_changes_nothing() {
    let k = camera();
    let mesh = cuboid([0.06, 0.04, 0.05], 4);
    let pose = Isometry3::new(Vector3::new(0.01, 0.02, 0.4), Vector3::new(0.6, 0.4, -0.2));
    let culled = Instance::new(&mesh, pose, 1);
    let mut r = Renderer::new();
    r.render_depth(&k, &[culled], None).unwrap();
    let (depth, ids) = (r.depth().to_vec(), r.ids().to_vec());
    r.render_depth(
        &k,
        &[Instance {
            cull_back_faces: false,
            ..culled
        }],
        None,
    )
    .unwrap();
    assert_eq!(r.depth(), depth.as_slice());
    assert_eq!(r.ids(), ids.as_slice());
    assert!(ids.iter().filter(|&&i| i == 1).count() > 10_000);
}

#[test]
fn from_inside_a_box_culling_hides_it_and_two_sided_rendering_surrounds_the_camera() {
    let k = camera();
    let h = [0.2_f32, 0.15, 0.25];
    let mesh = cuboid(h, 3);
    let pose = Isometry3::new(
        Vector3::new(0.03, -0.02, 0.05),
        Vector3::new(0.0, 0.1, 0.05),
    );
    let mut r = Renderer::new();
    r.render_depth(&k, &[Instance::new(&mesh, pose, 1)], None)
        .unwrap();
    assert!(r.ids().iter().all(|&i| i == 0));
    assert!(r.depth().iter().all(|&z| z == 0.0));
    // The side faces run behind the camera: this also exercises near-plane clipping.
    r.render_depth(
        &k,
        &[Instance {
            cull_back_faces: false,
            ..Instance::new(&mesh, pose, 1)
        }],
        None,
    )
    .unwrap();
    for y in 0..k.height {
        for x in 0..k.width {
            let i = (y * k.width + x) as usize;
            let (_, exit) = box_span(&k, &pose, h, x, y).unwrap();
            let z = f64::from(r.depth()[i]);
            assert_eq!(r.ids()[i], 1);
            assert!(
                ((z - exit) / exit).abs() < 1e-4,
                "pixel {x},{y}: {z} vs {exit}"
            );
        }
    }
}

#[test]
fn a_quad_seen_from_behind_is_culled_unless_two_sided() {
    let k = camera();
    // Counter-clockwise seen from +z: its front faces away from the camera.
    let q = quad([
        [-0.1, -0.1, 0.5],
        [0.1, -0.1, 0.5],
        [0.1, 0.1, 0.5],
        [-0.1, 0.1, 0.5],
    ]);
    let inst = Instance::new(&q, Isometry3::identity(), 4);
    let mut r = Renderer::new();
    r.render_depth(&k, &[inst], None).unwrap();
    assert!(r.ids().iter().all(|&i| i == 0));
    r.render_depth(
        &k,
        &[Instance {
            cull_back_faces: false,
            ..inst
        }],
        None,
    )
    .unwrap();
    assert_eq!(r.ids().iter().filter(|&&i| i == 4).count(), 240 * 240);
}
