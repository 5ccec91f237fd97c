//! Colour: texture mapping, perspective-correct uvs, vertex and base colours, Lambert shading.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::geometry::mesh::Texture;
use physcell::render::{Instance, Lighting, PointLight, Renderer};

use super::common::{camera, cell_color, checker, quad};

fn ambient_only() -> Lighting {
    Lighting {
        ambient: [1.0; 3],
        lights: vec![],
    }
}

fn pixel(r: &Renderer, x: u32, y: u32) -> [u8; 3] {
    let i = 3 * (y * r.width() + x) as usize;
    r.rgb().unwrap()[i..i + 3].try_into().unwrap()
}

fn close(a: [u8; 3], b: [u8; 3], tol: u8) -> bool {
    a.iter().zip(b).all(|(&a, b)| a.abs_diff(b) <= tol)
}

/// A quad facing the camera at z = 0.5 covering pixels [160, 480) × [120, 360), with uv (0, 0)
/// at its bottom-left corner in the image.
fn screen_quad() -> physcell::geometry::mesh::Mesh {
    let (x, y, z) = (160.0 / 600.0 * 0.5, 120.0 / 600.0 * 0.5, 0.5);
    quad([[-x, y, z], [x, y, z], [x, -y, z], [-x, -y, z]])
}

#[test]
fn a_textured_quad_under_unit_ambient_shows_the_texture() {
    let k = camera();
    let mut mesh = screen_quad();
    mesh.texture = Some(checker(64, 4));
    let mut r = Renderer::new();
    r.render_rgb(
        &k,
        &[Instance::new(&mesh, Isometry3::identity(), 1)],
        &ambient_only(),
        None,
    )
    .unwrap();
    // Checker cell (i, j) spans 80 × 60 px; its texels are uniform away from its border.
    for j in 0..4 {
        for i in 0..4 {
            let (x, y) = (160 + 80 * i + 40, 120 + 60 * j + 30);
            assert_eq!(pixel(&r, x, y), cell_color(i, j), "cell {i},{j}");
            assert_eq!(pixel(&r, x - 30, y + 20), cell_color(i, j), "cell {i},{j}");
        }
    }
    assert_eq!(pixel(&r, 100, 100), [0; 3]);
    assert_eq!(r.ids()[100 * 640 + 100], 0);
}

#[test]
fn uvs_are_interpolated_perspective_correctly() {
    let k = camera();
    // Left half red, right half green; the quad recedes to the right, turned 60° about y.
    let mut rgb = Vec::new();
    for _ in 0..2 {
        rgb.extend([255, 0, 0, 0, 255, 0]);
    }
    let mut mesh = quad([
        [-0.1, 0.05, 0.0],
        [0.1, 0.05, 0.0],
        [0.1, -0.05, 0.0],
        [-0.1, -0.05, 0.0],
    ]);
    mesh.texture = Some(Texture {
        width: 2,
        height: 2,
        rgb,
    });
    let rot = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -60f64.to_radians());
    let pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.3), rot);
    let mut r = Renderer::new();
    r.render_rgb(&k, &[Instance::new(&mesh, pose, 1)], &ambient_only(), None)
        .unwrap();
    // The texture's midline u = 0.5 is the quad's 3-D midline, which projects to the image
    // column of the pose's origin, x = 320 — not to the midpoint of the quad's image.
    let row = 240;
    let boundary = (1..640)
        .find(|&x| pixel(&r, x, row)[1] > pixel(&r, x, row)[0])
        .unwrap();
    assert!(boundary.abs_diff(320) <= 1, "boundary at {boundary}");
    let covered: Vec<u32> = (0..640)
        .filter(|&x| r.ids()[(row * 640 + x) as usize] == 1)
        .collect();
    let mid = (covered[0] + covered[covered.len() - 1]) / 2;
    assert!(
        mid.abs_diff(320) > 20,
        "screen midpoint {mid} would hide an affine mapping"
    );
}

#[test]
fn vertex_colours_and_base_colour_are_used_without_a_texture() {
    let k = camera();
    let mut mesh = screen_quad();
    mesh.colors = Some(vec![[255, 0, 0], [255, 0, 0], [0, 0, 255], [0, 0, 255]]);
    let mut r = Renderer::new();
    r.render_rgb(
        &k,
        &[Instance::new(&mesh, Isometry3::identity(), 1)],
        &ambient_only(),
        None,
    )
    .unwrap();
    // Corners 0, 1 are the bottom edge (red), 2, 3 the top (blue); the middle row is a blend.
    assert!(close(pixel(&r, 320, 358), [255, 0, 0], 3));
    assert!(close(pixel(&r, 320, 121), [0, 0, 255], 3));
    assert!(close(pixel(&r, 320, 240), [128, 0, 127], 2));
    mesh.colors = None;
    mesh.base_color = [10, 200, 30];
    r.render_rgb(
        &k,
        &[Instance::new(&mesh, Isometry3::identity(), 1)],
        &ambient_only(),
        None,
    )
    .unwrap();
    assert_eq!(pixel(&r, 200, 300), [10, 200, 30]);
}

#[test]
fn a_face_towards_the_light_is_brighter_than_one_at_grazing_angle() {
    let k = camera();
    let mut mesh = quad([
        [-0.05, 0.05, 0.0],
        [0.05, 0.05, 0.0],
        [0.05, -0.05, 0.0],
        [-0.05, -0.05, 0.0],
    ]);
    mesh.base_color = [200, 200, 200];
    let facing = Isometry3::translation(-0.1, 0.0, 0.5);
    // Turned so that the light arrives at ~87° from the normal (cos ≈ 0.06).
    let grazing = Isometry3::from_parts(
        Translation3::new(0.1, 0.0, 0.5),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -65f64.to_radians()),
    );
    let lighting = Lighting {
        ambient: [0.05; 3],
        lights: vec![PointLight {
            position_camera: [-0.1, 0.0, 0.0],
            color: [1.0; 3],
            intensity: 0.9,
        }],
    };
    let mut r = Renderer::new();
    let scene = [
        Instance::new(&mesh, facing, 1),
        Instance::new(&mesh, grazing, 2),
    ];
    r.render_rgb(&k, &scene, &lighting, None).unwrap();
    let centre = |id: u16| {
        let px: Vec<usize> = (0..640 * 480).filter(|&i| r.ids()[i] == id).collect();
        px[px.len() / 2]
    };
    let value = |i: usize| r.rgb().unwrap()[3 * i];
    let (bright, dim) = (value(centre(1)), value(centre(2)));
    // Facing: the light is straight ahead at the quad's centre, cos ≈ 1.
    let expect = 200.0 * (0.05 + 0.9);
    assert!(
        (f32::from(bright) - expect).abs() <= 3.0,
        "{bright} vs {expect}"
    );
    assert!(bright > dim + 60, "{bright} vs {dim}");
    assert!(f32::from(dim) > 200.0 * 0.05 - 1.0);
}
