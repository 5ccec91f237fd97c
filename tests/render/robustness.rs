//! Random scenes, poses anywhere around the camera (behind it, through the near plane, far
//! off-screen): renders never fail for valid input and their images stay self-consistent.

use nalgebra::{Isometry3, Vector3};
use physcell::render::{Instance, Renderer, Roi};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::common::{camera, cuboid, cylinder, sphere};

#[test]
fn random_scenes_give_consistent_images_and_roi_crops() {
    let k = camera();
    let meshes = [
        sphere(0.08, 12, 16),
        cylinder(0.05, 0.1, 16, 3),
        cuboid([0.1, 0.05, 0.2], 2),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut full, mut crop) = (Renderer::new(), Renderer::new());
    let mut seen = 0;
    for _ in 0..40 {
        let scene: Vec<Instance<'_>> = (0..4)
            .map(|i| {
                let t = Vector3::new(
                    rng.random_range(-0.4..0.4),
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.2..0.8),
                );
                let r = Vector3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                );
                Instance {
                    cull_back_faces: rng.random_bool(0.5),
                    ..Instance::new(&meshes[i % 3], Isometry3::new(t, r), i as u16 + 1)
                }
            })
            .collect();
        full.render_depth(&k, &scene, None).unwrap();
        for (&z, &id) in full.depth().iter().zip(full.ids()) {
            assert_eq!(z > 0.0, id != 0);
            // Nothing in the scene is further than ~1.1 m or nearer than the near plane.
            assert!(z == 0.0 || (0.00999..1.2).contains(&z), "{z}");
            assert!(id <= 4);
        }
        seen += full.ids().iter().filter(|&&i| i != 0).count();
        let (x0, y0) = (rng.random_range(0..600), rng.random_range(0..440));
        let roi = Roi {
            x0,
            y0,
            x1: x0 + rng.random_range(1..=40),
            y1: y0 + rng.random_range(1..=40),
        };
        crop.render_depth(&k, &scene, Some(roi)).unwrap();
        for y in 0..k.height {
            for x in 0..k.width {
                let i = (y * k.width + x) as usize;
                let inside = x >= roi.x0 && x < roi.x1 && y >= roi.y0 && y < roi.y1;
                let want = if inside {
                    (full.depth()[i], full.ids()[i])
                } else {
                    (0.0, 0)
                };
                assert_eq!((crop.depth()[i], crop.ids()[i]), want);
            }
        }
    }
    assert!(seen > 100_000, "{seen}");
}
