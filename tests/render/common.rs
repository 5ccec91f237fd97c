//! Meshes, cameras and analytic references shared by the tests and benches.
//!
//! Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use nalgebra::{Isometry3, Point3, Vector3};
use physcell::config::CameraIntrinsics;
use physcell::geometry::mesh::{Mesh, Texture};
use physcell::render::{Instance, Lighting, PointLight};

/// A 640×480 camera like the wrist RGB-D sensor's colour stream, its optical axis through the
/// corner between the four middle pixels.
pub fn camera() -> CameraIntrinsics {
    CameraIntrinsics::pinhole(640, 480, [600.0, 600.0], [319.5, 239.5])
}

/// View ray with z = 1 through the image position `(u, v)` (pixel `(x, y)`'s centre is at
/// `(x, y)`, the calibration's convention).
pub fn ray_at(k: &CameraIntrinsics, u: f64, v: f64) -> Vector3<f64> {
    let (x, y) = k.pixel_ray(u, v);
    Vector3::new(x, y, 1.0)
}

/// View ray with z = 1 through the centre of pixel `(x, y)`.
pub fn ray(k: &CameraIntrinsics, x: u32, y: u32) -> Vector3<f64> {
    ray_at(k, x as f64, y as f64)
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f32; 3]) -> [f32; 3] {
    let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    a.map(|c| c / l)
}

fn empty_mesh() -> Mesh {
    Mesh {
        positions: Vec::new(),
        normals: Vec::new(),
        uvs: Some(Vec::new()),
        colors: None,
        triangles: Vec::new(),
        texture: None,
        base_color: [200, 180, 160],
    }
}

/// Adds a `n × n` grid patch `origin + a·s + b·t` (`a, b ∈ [0, 1]`) facing `s × t`.
fn patch(m: &mut Mesh, origin: [f32; 3], s: [f32; 3], t: [f32; 3], n: usize) {
    let normal = normalize(cross(s, t));
    let base = m.positions.len() as u32;
    for j in 0..=n {
        for i in 0..=n {
            let (a, b) = (i as f32 / n as f32, j as f32 / n as f32);
            m.positions
                .push(std::array::from_fn(|k| origin[k] + a * s[k] + b * t[k]));
            m.normals.push(normal);
            m.uvs.as_mut().unwrap().push([a, b]);
        }
    }
    let at = |i: usize, j: usize| base + (j * (n + 1) + i) as u32;
    for j in 0..n {
        for i in 0..n {
            m.triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            m.triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
}

/// A quad with corners `c` (counter-clockwise seen from its front) and uvs (0,0), (1,0),
/// (1,1), (0,1) at `c[0..4]`, split into two triangles.
pub fn quad(c: [[f32; 3]; 4]) -> Mesh {
    let mut m = empty_mesh();
    let normal = normalize(cross(sub(c[1], c[0]), sub(c[2], c[0])));
    m.positions = c.to_vec();
    m.normals = vec![normal; 4];
    m.uvs = Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
    m.triangles = vec![[0, 1, 2], [0, 2, 3]];
    m
}

/// A single triangle (counter-clockwise seen from its front).
pub fn triangle(c: [[f32; 3]; 3]) -> Mesh {
    let mut m = quad([c[0], c[1], c[2], c[2]]);
    m.positions.pop();
    m.normals.pop();
    m.uvs.as_mut().unwrap().pop();
    m.triangles.pop();
    m
}

/// A closed box centred on the origin with half extents `h`, each face an `n × n` grid
/// (12·n² triangles), counter-clockwise from outside.
pub fn cuboid(h: [f32; 3], n: usize) -> Mesh {
    let mut m = empty_mesh();
    for axis in 0..3 {
        for sign in [-1.0_f32, 1.0] {
            let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut normal = [0.0; 3];
            normal[axis] = sign;
            let mut s = [0.0; 3];
            s[a1] = 2.0 * h[a1];
            let t = cross(normal, s);
            let t = t.map(|c| c * h[a2] / h[a1]);
            let mut origin = [0.0; 3];
            origin[axis] = sign * h[axis];
            let origin: [f32; 3] = std::array::from_fn(|k| origin[k] - 0.5 * s[k] - 0.5 * t[k]);
            patch(&mut m, origin, s, t, n);
        }
    }
    m
}

/// A UV sphere: `2·slices·(stacks − 1)` triangles, texture seam duplicated.
pub fn sphere(radius: f32, stacks: usize, slices: usize) -> Mesh {
    let mut m = empty_mesh();
    let uvs = m.uvs.as_mut().unwrap();
    for i in 0..=stacks {
        let theta = std::f32::consts::PI * i as f32 / stacks as f32;
        for j in 0..=slices {
            let phi = std::f32::consts::TAU * j as f32 / slices as f32;
            let n = [
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            ];
            m.positions.push(n.map(|c| c * radius));
            m.normals.push(n);
            uvs.push([j as f32 / slices as f32, 1.0 - i as f32 / stacks as f32]);
        }
    }
    let at = |i: usize, j: usize| (i * (slices + 1) + j) as u32;
    for i in 0..stacks {
        for j in 0..slices {
            if i + 1 < stacks {
                m.triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            }
            if i > 0 {
                m.triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
    }
    m
}

/// A closed cylinder along z: `2·segments·rings` side triangles plus `2·segments` in caps.
pub fn cylinder(radius: f32, half_height: f32, segments: usize, rings: usize) -> Mesh {
    let mut m = empty_mesh();
    for k in 0..=rings {
        let z = -half_height + 2.0 * half_height * k as f32 / rings as f32;
        for j in 0..=segments {
            let phi = std::f32::consts::TAU * j as f32 / segments as f32;
            m.positions
                .push([radius * phi.cos(), radius * phi.sin(), z]);
            m.normals.push([phi.cos(), phi.sin(), 0.0]);
            m.uvs
                .as_mut()
                .unwrap()
                .push([j as f32 / segments as f32, k as f32 / rings as f32]);
        }
    }
    let at = |j: usize, k: usize| (k * (segments + 1) + j) as u32;
    for k in 0..rings {
        for j in 0..segments {
            m.triangles.push([at(j, k), at(j + 1, k), at(j + 1, k + 1)]);
            m.triangles.push([at(j, k), at(j + 1, k + 1), at(j, k + 1)]);
        }
    }
    for (z, nz) in [(half_height, 1.0_f32), (-half_height, -1.0)] {
        let centre = m.positions.len() as u32;
        m.positions.push([0.0, 0.0, z]);
        m.normals.push([0.0, 0.0, nz]);
        m.uvs.as_mut().unwrap().push([0.5, 0.5]);
        for j in 0..=segments {
            let phi = std::f32::consts::TAU * j as f32 / segments as f32;
            m.positions
                .push([radius * phi.cos(), radius * phi.sin(), z]);
            m.normals.push([0.0, 0.0, nz]);
            m.uvs
                .as_mut()
                .unwrap()
                .push([0.5 + 0.5 * phi.cos(), 0.5 + 0.5 * phi.sin()]);
        }
        for j in 0..segments as u32 {
            let (a, b) = (centre + 1 + j, centre + 2 + j);
            m.triangles.push(if nz > 0.0 {
                [centre, a, b]
            } else {
                [centre, b, a]
            });
        }
    }
    m
}

/// A `size × size` texture of `cells × cells` squares in distinct colours.
pub fn checker(size: u32, cells: u32) -> Texture {
    let mut rgb = Vec::with_capacity((size * size * 3) as usize);
    for y in 0..size {
        for x in 0..size {
            let (i, j) = (x * cells / size, y * cells / size);
            rgb.extend(cell_color(i, j));
        }
    }
    Texture {
        width: size,
        height: size,
        rgb,
    }
}

/// Colour of checker cell `(i, j)` (column, row from the top).
pub fn cell_color(i: u32, j: u32) -> [u8; 3] {
    [
        (40 + 50 * i) as u8,
        (30 + 60 * j) as u8,
        if (i + j).is_multiple_of(2) { 220 } else { 20 },
    ]
}

/// The three-object benchmark scene: a sphere, a cylinder and a box (~3,400 triangles each,
/// ~10,300 in all) about 0.5 m away, each 10–16 cm across, textured with a 256² checker.
pub fn scene_meshes() -> [Mesh; 3] {
    let mut meshes = [
        sphere(0.06, 40, 44),
        cylinder(0.045, 0.07, 64, 26),
        cuboid([0.06, 0.045, 0.035], 17),
    ];
    for m in &mut meshes {
        m.texture = Some(checker(256, 8));
    }
    meshes
}

/// Poses of the benchmark scene: side by side, partly overlapping, tilted.
pub fn scene_poses() -> [Isometry3<f64>; 3] {
    [
        Isometry3::new(Vector3::new(-0.12, 0.02, 0.52), Vector3::new(0.3, 0.2, 0.0)),
        Isometry3::new(Vector3::new(0.0, -0.03, 0.48), Vector3::new(1.2, 0.0, 0.3)),
        Isometry3::new(Vector3::new(0.13, 0.04, 0.55), Vector3::new(0.4, -0.5, 0.2)),
    ]
}

/// The benchmark scene's meshes as renderer instances (ids 1, 2, 3).
pub fn scene_instances(meshes: &[Mesh; 3]) -> Vec<Instance<'_>> {
    meshes
        .iter()
        .zip(scene_poses())
        .zip(1..)
        .map(|((m, p), id)| Instance::new(m, p, id))
        .collect()
}

/// The benchmark scene's lights: soft ambient, a white key light and a warm fill light.
pub fn scene_lighting() -> Lighting {
    Lighting {
        ambient: [0.25; 3],
        lights: vec![
            PointLight {
                position_camera: [0.3, -0.4, 0.0],
                color: [1.0; 3],
                intensity: 0.7,
            },
            PointLight {
                position_camera: [-0.4, 0.1, 0.1],
                color: [1.0, 0.9, 0.7],
                intensity: 0.4,
            },
        ],
    }
}

/// Depths at which the ray through pixel `(x, y)` enters and leaves the box with half
/// extents `h` at `pose` (slab method in the box frame), if the line meets it.
pub fn box_span(
    k: &CameraIntrinsics,
    pose: &Isometry3<f64>,
    h: [f32; 3],
    x: u32,
    y: u32,
) -> Option<(f64, f64)> {
    let inv = pose.inverse();
    let o = inv * Point3::origin();
    let d = inv * ray(k, x, y);
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for a in 0..3 {
        let (lo, hi) = ((-h[a] as f64 - o[a]) / d[a], (h[a] as f64 - o[a]) / d[a]);
        t0 = t0.max(lo.min(hi));
        t1 = t1.min(lo.max(hi));
    }
    // The ray has z = 1 in the camera frame, so its parameter is the depth.
    (t0 <= t1).then_some((t0, t1))
}

/// Depth at which the ray through pixel `(x, y)` enters the box, seen from outside.
pub fn box_entry_depth(
    k: &CameraIntrinsics,
    pose: &Isometry3<f64>,
    h: [f32; 3],
    x: u32,
    y: u32,
) -> Option<f64> {
    box_span(k, pose, h, x, y).and_then(|(t0, _)| (t0 > 0.0).then_some(t0))
}

/// Convex hull (counter-clockwise in a y-up sense; Andrew's monotone chain) of 2-D points.
pub fn convex_hull(mut p: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    p.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let chain = |points: &mut dyn Iterator<Item = [f64; 2]>| {
        let mut h: Vec<[f64; 2]> = Vec::new();
        for q in points {
            while h.len() >= 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
        h
    };
    let mut hull = chain(&mut p.iter().copied());
    hull.extend(chain(&mut p.iter().rev().copied()));
    hull
}

/// Signed distance, px, from `q` to the boundary of convex polygon `hull` (positive inside).
pub fn hull_distance(hull: &[[f64; 2]], q: [f64; 2]) -> f64 {
    (0..hull.len())
        .map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            ((q[1] - a[1]) * ex - (q[0] - a[0]) * ey) / (ex * ex + ey * ey).sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}
