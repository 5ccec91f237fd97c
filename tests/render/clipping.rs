//! Near-plane clipping: triangles through the camera plane keep their visible part.

use nalgebra::Isometry3;
use physcell::render::{Instance, Renderer};

use super::common::{camera, ray, ray_at, triangle};

/// Floor height below the camera (y is down), m.
const FLOOR: f64 = 0.05;
/// The floor triangle's corners in (x, z), m: two behind the camera, one 2 m ahead.
const CORNERS: [[f64; 2]; 3] = [[-1.0, -0.5], [1.0, -0.5], [0.0, 2.0]];

/// Whether the ray through `(u, v)` meets the floor triangle at depth `>= near`, and where.
fn expected(u: f64, v: f64, near: f64) -> Option<f64> {
    let d = ray_at(&camera(), u, v);
    if d.y <= 0.0 {
        return None;
    }
    let t = FLOOR / d.y;
    let p = [t * d.x, t];
    let inside = (0..3).all(|i| {
        let (a, b) = (CORNERS[i], CORNERS[(i + 1) % 3]);
        (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0
    });
    (inside && t >= near).then_some(t)
}

#[test]
fn a_floor_triangle_through_the_camera_plane_renders_its_visible_part() {
    let k = camera();
    let c = CORNERS.map(|[x, z]| [x as f32, FLOOR as f32, z as f32]);
    // Counter-clockwise seen from above (−y, where the camera is).
    let floor = triangle(c);
    for near in [0.01, 0.2] {
        let mut r = Renderer::new();
        r.set_near_plane(near).unwrap();
        r.render_depth(&k, &[Instance::new(&floor, Isometry3::identity(), 1)], None)
            .unwrap();
        let (mut checked, mut covered) = (0, 0);
        for y in 0..k.height {
            for x in 0..k.width {
                let (u, v) = (x as f64, y as f64);
                let want = expected(u, v, near);
                // Skip centres within 0.01 px of the outline, where snapping may decide.
                let e = 0.01;
                let stable = [(e, 0.0), (-e, 0.0), (0.0, e), (0.0, -e)]
                    .iter()
                    .all(|(du, dv)| expected(u + du, v + dv, near).is_some() == want.is_some());
                let i = (y * k.width + x) as usize;
                if stable {
                    checked += 1;
                    assert_eq!(
                        r.ids()[i] == 1,
                        want.is_some(),
                        "near {near}: pixel {x},{y}"
                    );
                }
                if let (Some(t), 1) = (want, r.ids()[i]) {
                    covered += 1;
                    let z = f64::from(r.depth()[i]);
                    assert!(
                        ((z - t) / t).abs() < 1e-4,
                        "near {near}: pixel {x},{y}: {z} vs {t}"
                    );
                }
            }
        }
        assert!(checked > 300_000 && covered > 50_000, "{checked} {covered}");
    }
}

/// A plane tessellated into many jittered triangles, crossing the near plane and reaching far
/// outside the image, covers every pixel it should: clipping and the fill rule leave no cracks
/// along shared edges, including edges cut by the near plane or the guard band.
#[test]
fn a_tessellated_plane_through_the_near_plane_has_no_cracks() {
    use physcell::geometry::mesh::Mesh;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    let k = camera();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // The plane y = FLOOR, x in [-3, 3], z in [-1, 4], as a 30 × 25 grid with random diagonals
    // and interior vertices jittered within the plane.
    let (nx, nz) = (30, 25);
    let mut mesh = triangle([[0.0; 3]; 3]);
    mesh.positions.clear();
    mesh.triangles.clear();
    for j in 0..=nz {
        for i in 0..=nx {
            let border = i == 0 || j == 0 || i == nx || j == nz;
            let jitter = |rng: &mut ChaCha8Rng| {
                if border {
                    0.0
                } else {
                    rng.random_range(-0.08..0.08)
                }
            };
            let x = -3.0 + 6.0 * i as f32 / nx as f32 + jitter(&mut rng);
            let z = -1.0 + 5.0 * j as f32 / nz as f32 + jitter(&mut rng);
            mesh.positions.push([x, FLOOR as f32, z]);
        }
    }
    let at = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    for j in 0..nz {
        for i in 0..nx {
            // Counter-clockwise seen from −y (the camera's side), as in the floor test.
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
            if rng.random_bool(0.5) {
                mesh.triangles.extend([[a, b, c], [a, c, d]]);
            } else {
                mesh.triangles.extend([[a, b, d], [b, c, d]]);
            }
        }
    }
    let n = mesh.positions.len();
    let mesh = Mesh {
        normals: vec![[0.0, -1.0, 0.0]; n],
        uvs: None,
        ..mesh
    };
    let mut r = Renderer::new();
    r.render_depth(&k, &[Instance::new(&mesh, Isometry3::identity(), 1)], None)
        .unwrap();
    let mut covered = 0;
    for y in 0..k.height {
        for x in 0..k.width {
            let d = ray(&k, x, y);
            let i = (y * k.width + x) as usize;
            if d.y <= 1e-3 {
                assert_eq!(r.ids()[i], 0, "pixel {x},{y} above the horizon");
                continue;
            }
            let t = FLOOR / d.y;
            let (hx, hz) = (t * d.x, t);
            if hx.abs() < 2.99 && hz < 3.99 {
                covered += 1;
                assert_eq!(r.ids()[i], 1, "crack at pixel {x},{y}");
                let z = f64::from(r.depth()[i]);
                assert!(((z - t) / t).abs() < 1e-4, "pixel {x},{y}: {z} vs {t}");
            }
        }
    }
    assert!(covered > 100_000, "{covered}");
}
