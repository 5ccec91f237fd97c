//! Meshes of the built-in objects, each with a *chart*: the map from a texture coordinate back
//! to the surface point it colours, so textures are painted in physical units (millimetres on
//! the object) and are not stretched by the uv layout.
//!
//! Two families: boxes (each face a subdivided grid in its own texture cell) and surfaces of
//! revolution ("lathe": a profile of (rx, ry, z) points turned about z; rx ≠ ry gives an
//! elliptic section). Both are watertight once seam and crease duplicates are welded, with
//! counter-clockwise triangles seen from outside, and centred on their bounding box.

use std::f64::consts::TAU;

use nalgebra::Vector3;

use crate::geometry::mesh::Mesh;

/// Which part of the surface a point is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Region {
    /// A box face: 0 +x, 1 −x, 2 +y, 3 −y, 4 +z, 5 −z.
    Face(usize),
    /// A lathe profile part (a run of the profile between creases), in profile order.
    Part(usize),
}

/// A surface point as a texture painter sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Site {
    /// Position, model frame, metres.
    pub p: Vector3<f64>,
    /// Outward unit normal.
    pub n: Vector3<f64>,
    pub region: Region,
    /// Coordinates in the region, metres: for a box face, from its lower-left corner seen from
    /// outside (x right, y up); for a lathe part, (arc length around at the part's largest
    /// radius, length along the profile from the part's start).
    pub local: [f64; 2],
    /// The region's extent in `local` units.
    pub size: [f64; 2],
}

/// A generated shape: its mesh (uvs set, no texture yet) and chart.
pub(super) struct Shape {
    pub mesh: Mesh,
    pub chart: Chart,
}

pub(super) enum Chart {
    Box(BoxChart),
    Lathe(LatheChart),
}

impl Chart {
    /// The surface point that texture coordinates `(u, v)` (OBJ convention) colour.
    pub fn site(&self, u: f64, v: f64) -> Site {
        match self {
            Chart::Box(c) => c.site(u, v),
            Chart::Lathe(c) => c.site(u, v),
        }
    }
}

/// Texture pixels kept between box face cells, so that sampling at a face's edge never reads
/// the next face.
const CELL_MARGIN_PX: f64 = 2.0;

/// Box faces: outward normal, then the face's right and up directions seen from outside
/// (right × up = normal, so grid quads come out counter-clockwise).
const FACES: [[[f64; 3]; 3]; 6] = [
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
    [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
    [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
    [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
];

pub(super) struct BoxChart {
    half: Vector3<f64>,
    texture_side: f64,
}

impl BoxChart {
    /// Texture cell of face `f` in a 3 × 2 grid, shrunk by the margin: (u0, v0, u1, v1).
    fn cell(&self, f: usize) -> [f64; 4] {
        let m = CELL_MARGIN_PX / self.texture_side;
        let (col, row) = ((f % 3) as f64, (f / 3) as f64);
        [
            col / 3.0 + m,
            1.0 - (row + 1.0) / 2.0 + m,
            (col + 1.0) / 3.0 - m,
            1.0 - row / 2.0 - m,
        ]
    }

    fn axes(&self, f: usize) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>, [f64; 2]) {
        let [n, a, b] = FACES[f].map(Vector3::from);
        let extent = |d: &Vector3<f64>| 2.0 * d.abs().dot(&self.half);
        (n, a, b, [extent(&a), extent(&b)])
    }

    /// The point of face `f` at fractions `(s, t)` of its width and height.
    fn point(&self, f: usize, s: f64, t: f64) -> Vector3<f64> {
        let (n, a, b, size) = self.axes(f);
        n * n.abs().dot(&self.half) + a * (s - 0.5) * size[0] + b * (t - 0.5) * size[1]
    }

    fn site(&self, u: f64, v: f64) -> Site {
        let col = ((u * 3.0).floor() as usize).min(2);
        let row = (((1.0 - v) * 2.0).floor() as usize).min(1);
        let f = row * 3 + col;
        let [u0, v0, u1, v1] = self.cell(f);
        let s = ((u - u0) / (u1 - u0)).clamp(0.0, 1.0);
        let t = ((v - v0) / (v1 - v0)).clamp(0.0, 1.0);
        let (n, _, _, size) = self.axes(f);
        Site {
            p: self.point(f, s, t),
            n,
            region: Region::Face(f),
            local: [s * size[0], t * size[1]],
            size,
        }
    }
}

/// Grid segments along a box edge: about one per 2 cm (so lighting and texture interpolate
/// well), at least 2 and at most 8. Shared by every face using the edge, so faces meet
/// vertex to vertex.
fn box_segments(length: f64) -> usize {
    ((length / 0.02).ceil() as usize).clamp(2, 8)
}

/// A box of full `size` (metres) centred at the origin, faces in 3 × 2 texture cells.
pub(super) fn cuboid(size: [f64; 3], texture_side: u32) -> Shape {
    let chart = BoxChart {
        half: Vector3::from(size) / 2.0,
        texture_side: texture_side as f64,
    };
    let mut mesh = empty_mesh();
    for f in 0..6 {
        let (n, _, _, extent) = chart.axes(f);
        let (na, nb) = (box_segments(extent[0]), box_segments(extent[1]));
        let [u0, v0, u1, v1] = chart.cell(f);
        let base = mesh.positions.len() as u32;
        for j in 0..=nb {
            for i in 0..=na {
                let (s, t) = (i as f64 / na as f64, j as f64 / nb as f64);
                mesh.positions.push(to_f32(chart.point(f, s, t)));
                mesh.normals.push(to_f32(n));
                push_uv(&mut mesh, u0 + s * (u1 - u0), v0 + t * (v1 - v0));
            }
        }
        let at = |i: usize, j: usize| base + (j * (na + 1) + i) as u32;
        for j in 0..nb {
            for i in 0..na {
                let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
                mesh.triangles.push([a, b, c]);
                mesh.triangles.push([a, c, d]);
            }
        }
    }
    Shape {
        mesh,
        chart: Chart::Box(chart),
    }
}

/// A profile point: semi-axes along x and y and height, metres.
pub(super) type ProfilePoint = [f64; 3];

/// A surface of revolution about z. Consecutive parts meet at a crease (their shared point is
/// duplicated, each copy with its own part's normal); inside a part normals are smooth.
pub(super) struct LatheChart {
    parts: Vec<Vec<ProfilePoint>>,
    /// Profile arc length at each point of each part.
    arc: Vec<Vec<f64>>,
    total: f64,
}

/// The mean radius of a profile point (for arc length and unrolled coordinates).
fn mean_radius(p: &ProfilePoint) -> f64 {
    (p[0] + p[1]) / 2.0
}

fn profile_step(a: &ProfilePoint, b: &ProfilePoint) -> f64 {
    (mean_radius(b) - mean_radius(a)).hypot(b[2] - a[2])
}

impl LatheChart {
    fn new(parts: Vec<Vec<ProfilePoint>>) -> Self {
        let mut arc = Vec::with_capacity(parts.len());
        let mut s = 0.0;
        for part in &parts {
            let mut here = vec![s];
            for w in part.windows(2) {
                s += profile_step(&w[0], &w[1]);
                here.push(s);
            }
            arc.push(here);
        }
        LatheChart {
            parts,
            arc,
            total: s,
        }
    }

    /// Tangent of the profile at point `i` of part `k` (central difference inside the part).
    fn tangent(&self, k: usize, i: usize) -> [f64; 3] {
        let part = &self.parts[k];
        let (a, b) = (
            &part[i.saturating_sub(1)],
            &part[(i + 1).min(part.len() - 1)],
        );
        [b[0] - a[0], b[1] - a[1], b[2] - a[2]]
    }

    /// Position and outward normal at angle `theta` of profile point `p` with tangent `d`:
    /// the normal is ∂P/∂θ × ∂P/∂s of P = (rx cos θ, ry sin θ, z).
    fn surface(p: &ProfilePoint, d: &[f64; 3], theta: f64) -> (Vector3<f64>, Vector3<f64>) {
        let (sin, cos) = theta.sin_cos();
        let position = Vector3::new(p[0] * cos, p[1] * sin, p[2]);
        let normal = Vector3::new(
            p[1] * d[2] * cos,
            p[0] * d[2] * sin,
            -(p[0] * d[1] * sin * sin + p[1] * d[0] * cos * cos),
        );
        let normal = normal
            .try_normalize(1e-12)
            // On the axis the formula vanishes: the surface faces down where the profile
            // leaves the axis outwards (a bottom pole) and up where it returns.
            .unwrap_or_else(|| Vector3::new(0.0, 0.0, -(d[0] + d[1]).signum()));
        (position, normal)
    }

    fn site(&self, u: f64, v: f64) -> Site {
        let theta = TAU * u;
        let s = (v * self.total).clamp(0.0, self.total);
        // The part and segment containing arc length s.
        let k = self
            .arc
            .iter()
            .position(|a| s <= *a.last().unwrap_or(&0.0))
            .unwrap_or(self.parts.len() - 1);
        let (part, arc) = (&self.parts[k], &self.arc[k]);
        let i = arc
            .windows(2)
            .position(|w| s <= w[1])
            .unwrap_or(arc.len().saturating_sub(2));
        let (a, b) = (&part[i], &part[(i + 1).min(part.len() - 1)]);
        let span = arc[(i + 1).min(arc.len() - 1)] - arc[i];
        let f = if span > 0.0 { (s - arc[i]) / span } else { 0.0 };
        let p = [0, 1, 2].map(|c| a[c] + f * (b[c] - a[c]));
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let (position, normal) = Self::surface(&p, &d, theta);
        let widest = part.iter().map(mean_radius).fold(0.0, f64::max);
        let length = arc.last().unwrap_or(&0.0) - arc[0];
        Site {
            p: position,
            n: normal,
            region: Region::Part(k),
            local: [theta * widest, s - arc[0]],
            size: [TAU * widest, length],
        }
    }
}

/// A surface of revolution with `segments` around (a multiple of 4, so the bounding box is
/// symmetric). Texture: u around (θ / 2π), v along the whole profile by arc length.
/// Profile points with zero radius are poles, closed by fans.
pub(super) fn lathe(parts: Vec<Vec<ProfilePoint>>, segments: usize) -> Shape {
    let chart = LatheChart::new(parts);
    let mut mesh = empty_mesh();
    let total = chart.total;
    for (k, part) in chart.parts.iter().enumerate() {
        // Vertex index of each profile point's ring, and whether it is a pole.
        let mut rings: Vec<(u32, bool)> = Vec::with_capacity(part.len());
        for (i, p) in part.iter().enumerate() {
            let d = chart.tangent(k, i);
            let pole = p[0] == 0.0 && p[1] == 0.0;
            let v = chart.arc[k][i] / total;
            let first = mesh.positions.len() as u32;
            let count = if pole { segments } else { segments + 1 };
            for j in 0..count {
                // The seam column repeats column 0's position exactly (j % segments).
                let theta = TAU * (j % segments) as f64 / segments as f64;
                let (position, normal) = LatheChart::surface(p, &d, theta);
                mesh.positions.push(to_f32(position));
                mesh.normals.push(to_f32(normal));
                let u = if pole {
                    (j as f64 + 0.5) / segments as f64
                } else {
                    j as f64 / segments as f64
                };
                push_uv(&mut mesh, u, v);
            }
            rings.push((first, pole));
        }
        for w in rings.windows(2) {
            let ((r0, pole0), (r1, pole1)) = (w[0], w[1]);
            for j in 0..segments as u32 {
                match (pole0, pole1) {
                    (true, true) => {}
                    (true, false) => mesh.triangles.push([r0 + j, r1 + j + 1, r1 + j]),
                    (false, true) => mesh.triangles.push([r0 + j, r0 + j + 1, r1 + j]),
                    (false, false) => {
                        let (a, b, c, d) = (r0 + j, r0 + j + 1, r1 + j + 1, r1 + j);
                        mesh.triangles.push([a, b, c]);
                        mesh.triangles.push([a, c, d]);
                    }
                }
            }
        }
    }
    Shape {
        mesh,
        chart: Chart::Lathe(chart),
    }
}

/// `count + 1` evenly spaced points from `a` to `b`.
pub(super) fn segment(a: ProfilePoint, b: ProfilePoint, count: usize) -> Vec<ProfilePoint> {
    (0..=count)
        .map(|i| {
            let f = i as f64 / count as f64;
            [0, 1, 2].map(|c| a[c] + f * (b[c] - a[c]))
        })
        .collect()
}

/// Segments for a profile run of `length` metres at about `step` metres each (at least 1).
pub(super) fn steps(length: f64, step: f64) -> usize {
    ((length / step).ceil() as usize).max(1)
}

fn empty_mesh() -> Mesh {
    Mesh {
        positions: Vec::new(),
        normals: Vec::new(),
        uvs: Some(Vec::new()),
        colors: None,
        triangles: Vec::new(),
        texture: None,
        base_color: [0; 3],
    }
}

fn push_uv(mesh: &mut Mesh, u: f64, v: f64) {
    if let Some(uvs) = mesh.uvs.as_mut() {
        uvs.push([u as f32, v as f32]);
    }
}

fn to_f32(v: Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh_ops::{MeshOps, MeshRequirements};
    use std::collections::HashMap;

    /// Welds vertices at the same position (to the micrometre) and checks that every edge is
    /// used exactly twice, once in each direction: closed, manifold and consistently wound.
    pub(crate) fn assert_watertight(mesh: &Mesh) {
        let key = |i: u32| mesh.positions[i as usize].map(|v| (v as f64 * 1e6).round() as i64);
        let mut edges: HashMap<([i64; 3], [i64; 3]), i32> = HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                let (a, b) = (key(t[k]), key(t[(k + 1) % 3]));
                assert_ne!(a, b, "degenerate edge");
                *edges.entry((a, b)).or_default() += 1;
            }
        }
        for (&(a, b), &count) in &edges {
            assert_eq!(
                count, 1,
                "edge {a:?}->{b:?} used {count} times in one direction"
            );
            assert_eq!(
                edges.get(&(b, a)),
                Some(&1),
                "edge {a:?}->{b:?} has no opposite"
            );
        }
    }

    /// Signed volume (positive when triangles wind counter-clockwise seen from outside).
    pub(crate) fn volume(mesh: &Mesh) -> f64 {
        mesh.triangles
            .iter()
            .map(|t| {
                let [a, b, c] =
                    t.map(|i| Vector3::from(mesh.positions[i as usize].map(|v| v as f64)));
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// Every triangle's geometric normal agrees with its vertices' normals.
    pub(crate) fn assert_normals_outward(mesh: &Mesh) {
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| Vector3::from(mesh.positions[i as usize].map(|v| v as f64)));
            let n = (b - a).cross(&(c - a));
            assert!(n.norm() > 0.0, "zero-area triangle {t:?}");
            for &i in t {
                let vn = Vector3::from(mesh.normals[i as usize].map(|v| v as f64));
                assert!(n.dot(&vn) > 0.0, "vertex normal against the face at {t:?}");
            }
        }
    }

    #[test]
    fn box_is_closed_outward_centred_and_its_chart_inverts_the_uvs() {
        let size = [0.095, 0.071, 0.022];
        let shape = cuboid(size, 256);
        let mesh = &shape.mesh;
        mesh.validate(&MeshRequirements::surface()).unwrap();
        assert_watertight(mesh);
        assert_normals_outward(mesh);
        assert!((volume(mesh) - size.iter().product::<f64>()).abs() < 1e-9);
        let b = mesh.bounds().unwrap();
        assert!(b.center().coords.norm() < 1e-9);
        assert!((b.extents() - Vector3::from(size)).norm() < 1e-7);
        // The chart sends each vertex's uv back to the vertex.
        for (p, uv) in mesh.positions.iter().zip(mesh.uvs.as_ref().unwrap()) {
            let site = shape.chart.site(uv[0] as f64, uv[1] as f64);
            assert!(
                (site.p - Vector3::from(p.map(|v| v as f64))).norm() < 1e-6,
                "{p:?} {uv:?}"
            );
        }
        assert_eq!(mesh.triangles.len(), 2 * 2 * (5 * 4 + 5 * 2 + 4 * 2));
    }

    #[test]
    fn lathe_cylinder_sphere_and_ring_are_closed_with_the_right_volume() {
        let (r, h) = (0.05, 0.1);
        let cylinder = lathe(
            vec![
                segment([0.0, 0.0, -h / 2.0], [r, r, -h / 2.0], 3),
                segment([r, r, -h / 2.0], [r, r, h / 2.0], 10),
                segment([r, r, h / 2.0], [0.0, 0.0, h / 2.0], 3),
            ],
            64,
        );
        let sphere_profile: Vec<ProfilePoint> = (0..=24)
            .map(|i| {
                let phi = std::f64::consts::PI * i as f64 / 24.0;
                let (s, c) = phi.sin_cos();
                let radius = if i == 0 || i == 24 { 0.0 } else { r * s };
                [radius, radius, -r * c]
            })
            .collect();
        let sphere = lathe(vec![sphere_profile], 48);
        let (ri, ro) = (0.03, 0.05);
        let ring = lathe(
            vec![
                segment([ri, ri, -h / 2.0], [ro, ro, -h / 2.0], 2),
                segment([ro, ro, -h / 2.0], [ro, ro, h / 2.0], 5),
                segment([ro, ro, h / 2.0], [ri, ri, h / 2.0], 2),
                segment([ri, ri, h / 2.0], [ri, ri, -h / 2.0], 5),
            ],
            64,
        );
        let polygon = |n: f64| 0.5 * n * (TAU / n).sin(); // area of the unit-circumradius n-gon
        for (shape, expected, tol) in [
            (&cylinder, polygon(64.0) * r * r * h, 1e-9),
            (&ring, polygon(64.0) * (ro * ro - ri * ri) * h, 1e-9),
            // A 48 × 24 UV sphere is within 1 % of the ball.
            (
                &sphere,
                4.0 / 3.0 * std::f64::consts::PI * r.powi(3),
                0.01 * 5.3e-4,
            ),
        ] {
            let mesh = &shape.mesh;
            mesh.validate(&MeshRequirements::surface()).unwrap();
            assert_watertight(mesh);
            assert_normals_outward(mesh);
            let v = volume(mesh);
            assert!((v - expected).abs() < tol, "volume {v} vs {expected}");
            assert!(mesh.bounds().unwrap().center().coords.norm() < 1e-9);
            for (p, uv) in mesh.positions.iter().zip(mesh.uvs.as_ref().unwrap()) {
                let site = shape.chart.site(uv[0] as f64, uv[1] as f64);
                assert!(
                    (site.p - Vector3::from(p.map(|v| v as f64))).norm() < 1e-5,
                    "{p:?} {uv:?}"
                );
            }
        }
        // An elliptic section keeps the semi-axes.
        let flat = lathe(
            vec![
                segment([0.0, 0.0, 0.0], [0.03, 0.01, 0.0], 2),
                segment([0.03, 0.01, 0.0], [0.03, 0.01, 0.05], 2),
                segment([0.03, 0.01, 0.05], [0.0, 0.0, 0.05], 2),
            ],
            32,
        );
        assert_watertight(&flat.mesh);
        assert_normals_outward(&flat.mesh);
        let e = flat.mesh.bounds().unwrap().extents();
        assert!((e.x - 0.06).abs() < 1e-7 && (e.y - 0.02).abs() < 1e-7);
    }
}
