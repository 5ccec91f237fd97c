//! Procedural models and synthetic partial views for the pose tests, benches and the Table 1
//! example: shapes sampled with exact normals, posed ~0.6 m in front of a pinhole camera, culled
//! to what the camera sees (front-facing and not occluded, by a z-buffer on 2 × 2-pixel cells),
//! with 1 mm Gaussian noise and 20 % outlier points from a neighbouring object.
#![allow(dead_code)] // Each test binary uses a different part.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, Vector4};
use physcell::config::{CameraIntrinsics, Distortion};
use physcell::pose::cloud::PointCloud;
use physcell::pose::rigid::geodesic_distance;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Axis-aligned box `[lo, hi]`.
#[derive(Clone, Copy, Debug)]
pub struct Aabb {
    pub lo: Vector3<f64>,
    pub hi: Vector3<f64>,
}

impl Aabb {
    pub fn new(lo: [f64; 3], hi: [f64; 3]) -> Self {
        Self {
            lo: Vector3::from(lo),
            hi: Vector3::from(hi),
        }
    }

    fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|a| p[a] > self.lo[a] && p[a] < self.hi[a])
    }
}

/// The test shapes, in metres, centred on their bounding box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// 12 × 8 × 4 cm box (4 proper symmetries).
    Box,
    /// Cylinder r = 4 cm, h = 10 cm, axis z (continuous symmetry).
    Cylinder,
    /// L-shaped prism, legs 10 and 7 cm, 3 cm wide, 4 cm thick (asymmetric: legs differ).
    LPrism,
    /// 12 × 8 × 4 cm box with a 4.5 × 4 cm notch cut through its thickness at one corner
    /// (asymmetric). A notch through only the top half would be invisible from below, and the
    /// flipped pose then explains a view exactly as well as the true one (measured LCP 0.787
    /// vs 0.786): no matcher could tell them apart.
    NotchedBox,
}

impl Shape {
    pub const ALL: [Shape; 4] = [
        Shape::Box,
        Shape::Cylinder,
        Shape::LPrism,
        Shape::NotchedBox,
    ];
    pub const ASYMMETRIC: [Shape; 2] = [Shape::LPrism, Shape::NotchedBox];

    pub fn name(self) -> &'static str {
        match self {
            Shape::Box => "box",
            Shape::Cylinder => "cylinder",
            Shape::LPrism => "L-prism",
            Shape::NotchedBox => "notched box",
        }
    }

    /// Solid as a union of boxes minus subtracted boxes (empty for the cylinder).
    fn csg(self) -> (Vec<Aabb>, Vec<Aabb>) {
        match self {
            Shape::Box => (
                vec![Aabb::new([-0.06, -0.04, -0.02], [0.06, 0.04, 0.02])],
                vec![],
            ),
            Shape::LPrism => (
                vec![
                    Aabb::new([-0.05, -0.035, -0.02], [0.05, -0.005, 0.02]),
                    Aabb::new([-0.05, -0.035, -0.02], [-0.02, 0.035, 0.02]),
                ],
                vec![],
            ),
            Shape::NotchedBox => (
                vec![Aabb::new([-0.06, -0.04, -0.02], [0.06, 0.04, 0.02])],
                vec![Aabb::new([0.015, 0.0, -0.03], [0.07, 0.05, 0.03])],
            ),
            Shape::Cylinder => (vec![], vec![]),
        }
    }

    /// `n` points with outward normals, uniform over the surface.
    pub fn sample(self, n: usize, seed: u64) -> PointCloud {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (pts, nrm) = match self {
            Shape::Cylinder => sample_cylinder(0.04, 0.10, n, &mut rng),
            _ => {
                let (add, sub) = self.csg();
                sample_csg(&add, &sub, n, &mut rng)
            }
        };
        PointCloud::with_normals(pts, nrm).expect("same lengths")
    }

    /// Rotation error under the shape's proper symmetries (the plain geodesic distance for the
    /// asymmetric shapes).
    pub fn rotation_error(self, a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
        match self {
            Shape::Box => {
                let syms = [
                    UnitQuaternion::identity(),
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
                    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI),
                ];
                syms.iter()
                    .map(|s| geodesic_distance(&(a * s), b))
                    .fold(f64::INFINITY, f64::min)
            }
            Shape::Cylinder => {
                // Only the axis matters, up to the 180° flip.
                let za = a * Vector3::z();
                let zb = b * Vector3::z();
                za.dot(&zb).abs().min(1.0).acos()
            }
            Shape::LPrism | Shape::NotchedBox => geodesic_distance(a, b),
        }
    }
}

fn inside(add: &[Aabb], sub: &[Aabb], p: &Vector3<f64>) -> bool {
    add.iter().any(|b| b.contains(p)) && !sub.iter().any(|b| b.contains(p))
}

/// Candidate faces: every face of every box (normals flipped for subtracted boxes); a sample on
/// a face is kept if the solid is just behind it and not just in front, which leaves exactly
/// the boundary with uniform density.
fn sample_csg(
    add: &[Aabb],
    sub: &[Aabb],
    n: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    struct Face {
        axis: usize,
        value: f64,
        sign: f64,
        lo: Vector3<f64>,
        hi: Vector3<f64>,
    }
    let mut faces = Vec::new();
    for (boxes, outward) in [(add, 1.0), (sub, -1.0)] {
        for b in boxes {
            for axis in 0..3 {
                for (value, s) in [(b.lo[axis], -1.0), (b.hi[axis], 1.0)] {
                    faces.push(Face {
                        axis,
                        value,
                        sign: s * outward,
                        lo: b.lo,
                        hi: b.hi,
                    });
                }
            }
        }
    }
    let area = |f: &Face| {
        let (a, b) = ((f.axis + 1) % 3, (f.axis + 2) % 3);
        (f.hi[a] - f.lo[a]) * (f.hi[b] - f.lo[b])
    };
    let total: f64 = faces.iter().map(area).sum();
    let h = 1e-7;
    let mut pts = Vec::with_capacity(n);
    let mut nrm = Vec::with_capacity(n);
    while pts.len() < n {
        let mut x = rng.random_range(0.0..total);
        let f = faces
            .iter()
            .find(|f| {
                let a = area(f);
                if x < a {
                    true
                } else {
                    x -= a;
                    false
                }
            })
            .unwrap_or(&faces[faces.len() - 1]);
        let mut p = Vector3::zeros();
        for a in 0..3 {
            p[a] = if a == f.axis {
                f.value
            } else {
                rng.random_range(f.lo[a]..f.hi[a])
            };
        }
        let mut normal = Vector3::zeros();
        normal[f.axis] = f.sign;
        if inside(add, sub, &(p - normal * h)) && !inside(add, sub, &(p + normal * h)) {
            pts.push(Point3::from(p));
            nrm.push(normal);
        }
    }
    (pts, nrm)
}

fn sample_cylinder(
    r: f64,
    height: f64,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let side = 2.0 * PI * r * height;
    let cap = PI * r * r;
    let mut pts = Vec::with_capacity(n);
    let mut nrm = Vec::with_capacity(n);
    for _ in 0..n {
        let x = rng.random_range(0.0..side + 2.0 * cap);
        if x < side {
            let t = rng.random_range(0.0..2.0 * PI);
            let z = rng.random_range(-height / 2.0..height / 2.0);
            pts.push(Point3::new(r * t.cos(), r * t.sin(), z));
            nrm.push(Vector3::new(t.cos(), t.sin(), 0.0));
        } else {
            let rho = r * rng.random_range(0.0f64..1.0).sqrt();
            let t = rng.random_range(0.0..2.0 * PI);
            let top = x < side + cap;
            let z = if top { height / 2.0 } else { -height / 2.0 };
            pts.push(Point3::new(rho * t.cos(), rho * t.sin(), z));
            nrm.push(Vector3::new(0.0, 0.0, if top { 1.0 } else { -1.0 }));
        }
    }
    (pts, nrm)
}

/// A uniformly random rotation (normalised 4-D Gaussian).
pub fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    loop {
        let v = Vector4::from_fn(|_, _| gaussian(rng));
        if v.norm() > 1e-6 {
            return UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(v));
        }
    }
}

/// Standard normal sample (Box–Muller).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

pub fn camera() -> CameraIntrinsics {
    CameraIntrinsics {
        fx: 600.0,
        fy: 600.0,
        cx: 320.0,
        cy: 240.0,
        width: 640,
        height: 480,
        depth_scale: 1.0,
        distortion: Distortion::default(),
    }
}

/// A synthetic observation of one object.
pub struct View {
    /// The segment (camera frame) with estimated normals.
    pub segment: PointCloud,
    /// `T_camera_model` of the object.
    pub truth: Isometry3<f64>,
    /// Number of segment points that belong to the object (the first ones).
    pub object_points: usize,
}

/// How to synthesise a view.
#[derive(Clone, Copy, Debug)]
pub struct ViewSpec {
    /// Object points in the segment (before the outliers are added).
    pub object_points: usize,
    /// Outliers as a fraction of the final segment.
    pub outlier_fraction: f64,
    /// Gaussian noise per coordinate, metres.
    pub noise: f64,
    /// Whether the neighbouring object is in the scene (it may occlude the object).
    pub neighbour: bool,
}

impl Default for ViewSpec {
    fn default() -> Self {
        Self {
            object_points: 1600,
            outlier_fraction: 0.2,
            noise: 0.001,
            neighbour: true,
        }
    }
}

/// Renders `shape` at a random pose ~0.6 m away with a neighbouring object beside it and
/// returns the object's segment: its visible points plus the neighbour's visible points
/// closest to it in the image (a detection box bleeding onto the neighbour).
pub fn view(shape: Shape, seed: u64, spec: ViewSpec) -> View {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let truth = Isometry3::from_parts(
        Translation3::new(
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.05..0.05),
            rng.random_range(0.55..0.65),
        ),
        random_rotation(&mut rng),
    );
    let neighbour_shape = if shape == Shape::Cylinder {
        Shape::Box
    } else {
        Shape::Cylinder
    };
    let side = if rng.random_range(0.0..1.0) < 0.5 {
        -1.0
    } else {
        1.0
    };
    let neighbour_pose = Isometry3::from_parts(
        Translation3::from(
            truth.translation.vector
                + Vector3::new(
                    side * 0.11,
                    rng.random_range(-0.03..0.03),
                    rng.random_range(-0.02..0.04),
                ),
        ),
        random_rotation(&mut rng),
    );
    // ~1 point per mm² so every 2 × 2-pixel cell (2 mm at 0.6 m) holds several points.
    let dense = |s: Shape, seed| s.sample(40_000, seed);
    let obj = dense(shape, seed.wrapping_mul(31).wrapping_add(7)).transformed(&truth);
    let nb =
        dense(neighbour_shape, seed.wrapping_mul(37).wrapping_add(11)).transformed(&neighbour_pose);
    let k = camera();
    const CELL: f64 = 2.0;
    let w = (k.width as f64 / CELL) as usize;
    let h = (k.height as f64 / CELL) as usize;
    let mut zbuf = vec![f64::INFINITY; w * h];
    let cell_of = |p: &Point3<f64>| -> Option<usize> {
        let (u, v) = k.project(p)?;
        let (i, j) = ((u / CELL).floor(), (v / CELL).floor());
        (i >= 0.0 && j >= 0.0 && (i as usize) < w && (j as usize) < h)
            .then(|| j as usize * w + i as usize)
    };
    let facing = |c: &PointCloud| -> Vec<(usize, Point3<f64>)> {
        let n = c.normals.as_ref().expect("normals");
        c.points
            .iter()
            .zip(n)
            .filter(|(p, n)| n.dot(&(-p.coords)) > 0.0)
            .filter_map(|(p, _)| cell_of(p).map(|cell| (cell, *p)))
            .collect()
    };
    let obj_f = facing(&obj);
    let nb_f = if spec.neighbour {
        facing(&nb)
    } else {
        Vec::new()
    };
    for (cell, p) in obj_f.iter().chain(&nb_f) {
        zbuf[*cell] = zbuf[*cell].min(p.z);
    }
    let visible = |v: &[(usize, Point3<f64>)]| -> Vec<Point3<f64>> {
        v.iter()
            .filter(|(c, p)| p.z <= zbuf[*c] + 0.003)
            .map(|(_, p)| *p)
            .collect()
    };
    let mut obj_vis = visible(&obj_f);
    let mut nb_vis = visible(&nb_f);
    shuffle(&mut obj_vis, &mut rng);
    obj_vis.truncate(spec.object_points);
    let n_out = ((spec.outlier_fraction / (1.0 - spec.outlier_fraction)) * obj_vis.len() as f64)
        .round() as usize;
    // The neighbour's points nearest (in the image) to the object's centre.
    let centre =
        obj_vis.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / obj_vis.len().max(1) as f64;
    let image = |p: &Point3<f64>| {
        let (u, v) = k.project(p).expect("in front");
        nalgebra::Vector2::new(u, v)
    };
    let cuv = image(&Point3::from(centre));
    nb_vis.sort_by(|a, b| {
        let da = (image(a) - cuv).norm();
        let db = (image(b) - cuv).norm();
        da.total_cmp(&db)
    });
    nb_vis.truncate(n_out);
    let object_points = obj_vis.len();
    let mut pts: Vec<Point3<f64>> = obj_vis.into_iter().chain(nb_vis).collect();
    for p in &mut pts {
        *p += Vector3::from_fn(|_, _| spec.noise * gaussian(&mut rng));
    }
    let mut segment = PointCloud::new(pts);
    segment
        .estimate_normals(40, &Point3::origin())
        .expect("normals");
    View {
        segment,
        truth,
        object_points,
    }
}

fn shuffle<T>(v: &mut [T], rng: &mut ChaCha8Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}

/// The model of a shape as the matcher gets it: ~2000 points sampled from the surface, with
/// exact normals, independent of any view's samples.
pub fn model(shape: Shape) -> PointCloud {
    shape.sample(2000, 0xabcdef ^ shape as u64)
}
