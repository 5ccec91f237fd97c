//! Geometric queries on a [`Mesh`]: bounds, exact diameter, surface sampling, surface colour and
//! validation.
//!
//! They live in a trait ([`MeshOps`]) rather than on the type so that `mesh.rs` stays the plain
//! data type every stage shares. All results are in the mesh's own frame and units (metres),
//! computed in `f64` from the stored `f32` values.

use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::mesh::{Mesh, Texture};

/// Size limits a mesh must respect. A file beyond them is reported instead of being loaded, so
/// that a corrupt header (or a model in the wrong units) cannot exhaust memory or time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshLimits {
    /// Most triangles accepted. Default 50 million: the largest scanned models in BOP have a few
    /// million; beyond this a file is almost certainly corrupt.
    pub max_triangles: usize,
    /// Most vertices accepted. Default 50 million (a point cloud has no triangles to bound it).
    pub max_vertices: usize,
    /// Largest bounding-box side accepted, metres. Default 100 m: a table-top object is under a
    /// metre, so a larger model is in the wrong units (mm read as m) or corrupt.
    pub max_extent: f64,
    /// Largest texture width or height accepted, pixels. Default 16384.
    pub max_texture_side: u32,
}

impl Default for MeshLimits {
    fn default() -> Self {
        MeshLimits {
            max_triangles: 50_000_000,
            max_vertices: 50_000_000,
            max_extent: 100.0,
            max_texture_side: 16_384,
        }
    }
}

/// What a consumer needs from a mesh, checked by [`MeshOps::validate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshRequirements {
    /// Whether the mesh must have triangles (a renderer or physics engine does; a point-cloud
    /// consumer does not).
    pub triangles: bool,
    /// Size limits.
    pub limits: MeshLimits,
}

impl MeshRequirements {
    /// A surface: at least one triangle, default limits (rendering, physics, BOP export).
    pub fn surface() -> Self {
        MeshRequirements {
            triangles: true,
            limits: MeshLimits::default(),
        }
    }

    /// Points only: triangles optional, default limits.
    pub fn points() -> Self {
        MeshRequirements {
            triangles: false,
            limits: MeshLimits::default(),
        }
    }
}

/// Why a mesh is unusable. [`MeshError::Invalid`](super::mesh_io::MeshError::Invalid) adds the
/// file it came from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MeshProblem {
    /// There are no vertices at all.
    #[error("no vertices")]
    NoVertices,
    /// There are no triangles, and the consumer needs a surface.
    #[error("no triangles (a point cloud), but a surface with triangles is required")]
    NoTriangles,
    /// A triangle refers to a vertex that does not exist.
    #[error("triangle {triangle} uses vertex {index}, but there are only {vertex_count} vertices")]
    IndexOutOfRange {
        /// Index of the triangle (after polygons are split into triangles).
        triangle: usize,
        /// The offending vertex index.
        index: i64,
        /// Number of vertices.
        vertex_count: usize,
    },
    /// A vertex attribute is NaN or infinite.
    #[error("vertex {vertex} has a non-finite {attribute}: {value}")]
    NonFinite {
        /// Index of the vertex.
        vertex: usize,
        /// `position`, `normal` or `uv`.
        attribute: &'static str,
        /// The value as read.
        value: String,
    },
    /// A normal is neither unit length nor zero (zero marks "no normal known").
    #[error("vertex {vertex} has a normal of length {length}, neither 1 nor 0")]
    NotUnitNormal {
        /// Index of the vertex.
        vertex: usize,
        /// Its length.
        length: f32,
    },
    /// A per-vertex attribute does not have one entry per vertex.
    #[error("{attribute} has {len} entries for {vertex_count} vertices")]
    AttributeLength {
        /// `normals`, `uvs` or `colors`.
        attribute: &'static str,
        /// Entries present.
        len: usize,
        /// Vertices present.
        vertex_count: usize,
    },
    /// The texture's byte count does not match its size.
    #[error("texture is {width}x{height} but holds {len} bytes (expected {expected})")]
    TextureSize {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// Bytes present.
        len: usize,
        /// `width * height * 3`.
        expected: usize,
    },
    /// Every vertex is at the same point.
    #[error("degenerate: all {count} vertices are at one point")]
    AllCoincident {
        /// Number of vertices.
        count: usize,
    },
    /// The triangles have no area at all.
    #[error("degenerate: all {count} triangles have zero area")]
    ZeroArea {
        /// Number of triangles.
        count: usize,
    },
    /// Beyond a [`MeshLimits`] value.
    #[error("too large: {what} is {value}, the limit is {limit}")]
    TooLarge {
        /// What was measured (`triangles`, `vertices`, the bounding box side, ...).
        what: &'static str,
        /// Its value.
        value: String,
        /// The limit.
        limit: String,
    },
}

/// An axis-aligned bounding box, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Smallest coordinates.
    pub min: Point3<f64>,
    /// Largest coordinates.
    pub max: Point3<f64>,
}

impl Aabb {
    /// Side lengths along x, y, z.
    pub fn extents(&self) -> Vector3<f64> {
        self.max - self.min
    }

    /// Centre point.
    pub fn center(&self) -> Point3<f64> {
        nalgebra::center(&self.min, &self.max)
    }
}

/// A point on a mesh's surface, as [`MeshOps::sample_surface`] returns it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// Position, metres.
    pub position: Point3<f64>,
    /// Unit normal of the triangle it lies on (the geometric surface normal, not the
    /// interpolated vertex normal: registration and scoring want the true surface).
    pub normal: Vector3<f64>,
    /// Index of that triangle.
    pub triangle: usize,
    /// Barycentric coordinates in that triangle (sum to 1).
    pub barycentric: [f64; 3],
}

/// Geometric queries on a [`Mesh`].
pub trait MeshOps {
    /// Bounding box of all vertices; `None` when there are none.
    fn bounds(&self) -> Option<Aabb>;

    /// The exact largest distance between two vertices, metres (the BOP "diameter"); 0 for
    /// fewer than two vertices.
    ///
    /// Computed by a branch-and-bound over pairs of k-d tree boxes, pruning pairs whose
    /// farthest corners are no farther apart than the best pair found; nothing is approximated,
    /// so the result equals the brute-force maximum, in about `O(n log n)` time for object
    /// models.
    fn diameter(&self) -> f64;

    /// Total triangle area, m².
    fn surface_area(&self) -> f64;

    /// `count` points spread uniformly over the surface (triangles chosen with probability
    /// proportional to their area, uniform inside each), reproducibly from `seed`.
    ///
    /// Fails with [`MeshProblem::NoTriangles`] or [`MeshProblem::ZeroArea`] when there is no
    /// surface to sample.
    fn sample_surface(&self, count: usize, seed: u64) -> Result<Vec<SurfacePoint>, MeshProblem>;

    /// Colour of the surface at a point of `triangle` given by barycentric coordinates: the
    /// texture (bilinear, wrapping like OBJ) where there is one, else the interpolated vertex
    /// colour, else `base_color`. `None` when `triangle` is out of range.
    fn surface_color(&self, triangle: usize, barycentric: [f64; 3]) -> Option<[u8; 3]>;

    /// Colour of vertex `vertex` by the same rule as [`MeshOps::surface_color`]; `None` when
    /// out of range.
    fn vertex_color(&self, vertex: usize) -> Option<[u8; 3]>;

    /// Checks that the mesh is consistent and usable as `requirements` asks: attribute lengths,
    /// finite values, indices in range, unit (or zero) normals, texture size, limits, and not
    /// degenerate (all vertices at one point; all triangles of zero area).
    fn validate(&self, requirements: &MeshRequirements) -> Result<(), MeshProblem>;
}

impl MeshOps for Mesh {
    fn bounds(&self) -> Option<Aabb> {
        let first = self.positions.first()?;
        let mut min = Point3::new(first[0] as f64, first[1] as f64, first[2] as f64);
        let mut max = min;
        for p in &self.positions {
            for k in 0..3 {
                min[k] = min[k].min(p[k] as f64);
                max[k] = max[k].max(p[k] as f64);
            }
        }
        Some(Aabb { min, max })
    }

    fn diameter(&self) -> f64 {
        let points: Vec<[f64; 3]> = self
            .positions
            .iter()
            .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
            .collect();
        exact_diameter(&points)
    }

    fn surface_area(&self) -> f64 {
        (0..self.triangles.len())
            .filter_map(|t| triangle_corners(self, t))
            .map(|[a, b, c]| (b - a).cross(&(c - a)).norm() * 0.5)
            .sum()
    }

    fn sample_surface(&self, count: usize, seed: u64) -> Result<Vec<SurfacePoint>, MeshProblem> {
        if self.triangles.is_empty() {
            return Err(MeshProblem::NoTriangles);
        }
        // Cumulative areas; a triangle with a bad index contributes nothing.
        let mut cumulative = Vec::with_capacity(self.triangles.len());
        let mut total = 0.0;
        for t in 0..self.triangles.len() {
            if let Some([a, b, c]) = triangle_corners(self, t) {
                total += (b - a).cross(&(c - a)).norm() * 0.5;
            }
            cumulative.push(total);
        }
        if total.is_nan() || total <= 0.0 {
            return Err(MeshProblem::ZeroArea {
                count: self.triangles.len(),
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(count);
        while out.len() < count {
            let pick = rng.random_range(0.0..total);
            let t = cumulative
                .partition_point(|&c| c <= pick)
                .min(self.triangles.len() - 1);
            let Some([a, b, c]) = triangle_corners(self, t) else {
                continue;
            };
            let cross = (b - a).cross(&(c - a));
            let Some(normal) = cross.try_normalize(0.0) else {
                continue;
            };
            // Uniform in the triangle: the square-root warp of two uniforms.
            let r1: f64 = rng.random_range(0.0..1.0);
            let r2: f64 = rng.random_range(0.0..1.0);
            let s = r1.sqrt();
            let bary = [1.0 - s, s * (1.0 - r2), s * r2];
            let position =
                Point3::from(a.coords * bary[0] + b.coords * bary[1] + c.coords * bary[2]);
            out.push(SurfacePoint {
                position,
                normal,
                triangle: t,
                barycentric: bary,
            });
        }
        Ok(out)
    }

    fn surface_color(&self, triangle: usize, barycentric: [f64; 3]) -> Option<[u8; 3]> {
        let tri = self.triangles.get(triangle)?;
        let idx = tri.map(|i| i as usize);
        if idx.iter().any(|&i| i >= self.positions.len()) {
            return None;
        }
        if let (Some(uvs), Some(texture)) = (&self.uvs, &self.texture) {
            let mut uv = [0.0f64; 2];
            for (k, &i) in idx.iter().enumerate() {
                let t = uvs.get(i)?;
                uv[0] += barycentric[k] * t[0] as f64;
                uv[1] += barycentric[k] * t[1] as f64;
            }
            return Some(sample_texture(texture, uv));
        }
        if let Some(colors) = &self.colors {
            let mut c = [0.0f64; 3];
            for (k, &i) in idx.iter().enumerate() {
                let v = colors.get(i)?;
                for ch in 0..3 {
                    c[ch] += barycentric[k] * v[ch] as f64;
                }
            }
            return Some(c.map(|x| x.round().clamp(0.0, 255.0) as u8));
        }
        Some(self.base_color)
    }

    fn vertex_color(&self, vertex: usize) -> Option<[u8; 3]> {
        if vertex >= self.positions.len() {
            return None;
        }
        if let (Some(uvs), Some(texture)) = (&self.uvs, &self.texture) {
            let t = uvs.get(vertex)?;
            return Some(sample_texture(texture, [t[0] as f64, t[1] as f64]));
        }
        if let Some(colors) = &self.colors {
            return colors.get(vertex).copied();
        }
        Some(self.base_color)
    }

    fn validate(&self, requirements: &MeshRequirements) -> Result<(), MeshProblem> {
        let limits = &requirements.limits;
        let n = self.positions.len();
        if n > limits.max_vertices {
            return Err(too_large("vertices", n, limits.max_vertices));
        }
        if self.triangles.len() > limits.max_triangles {
            return Err(too_large(
                "triangles",
                self.triangles.len(),
                limits.max_triangles,
            ));
        }
        if n == 0 {
            return Err(MeshProblem::NoVertices);
        }
        if requirements.triangles && self.triangles.is_empty() {
            return Err(MeshProblem::NoTriangles);
        }
        check_len("normals", self.normals.len(), n)?;
        if let Some(uvs) = &self.uvs {
            check_len("uvs", uvs.len(), n)?;
        }
        if let Some(colors) = &self.colors {
            check_len("colors", colors.len(), n)?;
        }
        if let Some(t) = &self.texture {
            let expected = t.width as usize * t.height as usize * 3;
            if t.rgb.len() != expected || t.width == 0 || t.height == 0 {
                return Err(MeshProblem::TextureSize {
                    width: t.width,
                    height: t.height,
                    len: t.rgb.len(),
                    expected,
                });
            }
            let side = t.width.max(t.height);
            if side > limits.max_texture_side {
                return Err(too_large(
                    "texture side (px)",
                    side,
                    limits.max_texture_side,
                ));
            }
        }
        for (vertex, p) in self.positions.iter().enumerate() {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(non_finite(vertex, "position", p));
            }
        }
        for (vertex, nrm) in self.normals.iter().enumerate() {
            if !nrm.iter().all(|v| v.is_finite()) {
                return Err(non_finite(vertex, "normal", nrm));
            }
            let length = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
            if length != 0.0 && (length - 1.0).abs() > 1e-3 {
                return Err(MeshProblem::NotUnitNormal { vertex, length });
            }
        }
        if let Some(uvs) = &self.uvs {
            for (vertex, uv) in uvs.iter().enumerate() {
                if !uv.iter().all(|v| v.is_finite()) {
                    return Err(non_finite(vertex, "uv", uv));
                }
            }
        }
        for (triangle, tri) in self.triangles.iter().enumerate() {
            if let Some(&index) = tri.iter().find(|&&i| i as usize >= n) {
                return Err(MeshProblem::IndexOutOfRange {
                    triangle,
                    index: index as i64,
                    vertex_count: n,
                });
            }
        }
        let Some(bounds) = self.bounds() else {
            return Err(MeshProblem::NoVertices);
        };
        let side = bounds.extents().max();
        if side > limits.max_extent {
            return Err(MeshProblem::TooLarge {
                what: "bounding box side in metres (a millimetre file needs scale 0.001)",
                value: format!("{side}"),
                limit: format!("{}", limits.max_extent),
            });
        }
        if side == 0.0 {
            return Err(MeshProblem::AllCoincident { count: n });
        }
        if !self.triangles.is_empty() && self.surface_area() == 0.0 {
            return Err(MeshProblem::ZeroArea {
                count: self.triangles.len(),
            });
        }
        Ok(())
    }
}

fn too_large(
    what: &'static str,
    value: impl std::fmt::Display,
    limit: impl std::fmt::Display,
) -> MeshProblem {
    MeshProblem::TooLarge {
        what,
        value: value.to_string(),
        limit: limit.to_string(),
    }
}

fn non_finite(vertex: usize, attribute: &'static str, value: &[f32]) -> MeshProblem {
    MeshProblem::NonFinite {
        vertex,
        attribute,
        value: format!("{value:?}"),
    }
}

fn check_len(attribute: &'static str, len: usize, vertex_count: usize) -> Result<(), MeshProblem> {
    if len == vertex_count {
        Ok(())
    } else {
        Err(MeshProblem::AttributeLength {
            attribute,
            len,
            vertex_count,
        })
    }
}

/// The three corners of triangle `t` in f64, or `None` if an index is out of range.
fn triangle_corners(mesh: &Mesh, t: usize) -> Option<[Point3<f64>; 3]> {
    let tri = mesh.triangles.get(t)?;
    let corner = |i: u32| {
        mesh.positions
            .get(i as usize)
            .map(|p| Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
    };
    Some([corner(tri[0])?, corner(tri[1])?, corner(tri[2])?])
}

/// Area-weighted unit vertex normals: each vertex gets the normalised sum of the (twice-area
/// long) normals of the triangles using it, so large faces dominate slivers. A vertex that no
/// triangle with area uses gets a zero normal. Triangles with out-of-range indices are skipped
/// (validation reports them).
pub fn compute_vertex_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut sum = vec![Vector3::<f64>::zeros(); positions.len()];
    for tri in triangles {
        let Some(p) = tri
            .iter()
            .map(|&i| {
                positions
                    .get(i as usize)
                    .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            })
            .collect::<Option<Vec<_>>>()
        else {
            continue;
        };
        let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
        if !n.iter().all(|v| v.is_finite()) {
            continue;
        }
        for &i in tri {
            sum[i as usize] += n;
        }
    }
    sum.iter()
        .map(|s| match s.try_normalize(0.0) {
            Some(n) => [n.x as f32, n.y as f32, n.z as f32],
            None => [0.0; 3],
        })
        .collect()
}

/// Colour of `texture` at texture coordinates `uv` (OBJ convention: v = 0 at the bottom row),
/// bilinear between texel centres, wrapping outside [0, 1] as OBJ textures repeat.
pub fn sample_texture(texture: &Texture, uv: [f64; 2]) -> [u8; 3] {
    let (w, h) = (texture.width as i64, texture.height as i64);
    if w == 0 || h == 0 || texture.rgb.len() < (w * h * 3) as usize {
        return [0; 3];
    }
    let x = uv[0] * w as f64 - 0.5;
    let y = (1.0 - uv[1]) * h as f64 - 0.5;
    if !(x.is_finite() && y.is_finite()) {
        return [0; 3];
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let texel = |xi: i64, yi: i64| {
        let (xi, yi) = (xi.rem_euclid(w), yi.rem_euclid(h));
        let o = ((yi * w + xi) * 3) as usize;
        [
            texture.rgb[o] as f64,
            texture.rgb[o + 1] as f64,
            texture.rgb[o + 2] as f64,
        ]
    };
    let (x0, y0) = (x0 as i64, y0 as i64);
    let (c00, c10, c01, c11) = (
        texel(x0, y0),
        texel(x0 + 1, y0),
        texel(x0, y0 + 1),
        texel(x0 + 1, y0 + 1),
    );
    let mut out = [0u8; 3];
    for ch in 0..3 {
        let top = c00[ch] * (1.0 - fx) + c10[ch] * fx;
        let bottom = c01[ch] * (1.0 - fx) + c11[ch] * fx;
        out[ch] = (top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8;
    }
    out
}

/// A node of the k-d tree used by [`exact_diameter`]: a box around `points[start..end]`.
struct KdNode {
    min: [f64; 3],
    max: [f64; 3],
    start: usize,
    end: usize,
    /// Children (indices into the node list), `None` for a leaf.
    children: Option<(usize, usize)>,
}

const KD_LEAF: usize = 16;

fn build_kd(points: &mut [[f64; 3]], start: usize, end: usize, nodes: &mut Vec<KdNode>) -> usize {
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    for p in &points[start..end] {
        for k in 0..3 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    let id = nodes.len();
    nodes.push(KdNode {
        min,
        max,
        start,
        end,
        children: None,
    });
    let extent = [max[0] - min[0], max[1] - min[1], max[2] - min[2]];
    if end - start > KD_LEAF && extent.iter().any(|&e| e > 0.0) {
        let axis = (0..3)
            .max_by(|&a, &b| extent[a].total_cmp(&extent[b]))
            .unwrap_or(0);
        let mid = (start + end) / 2;
        points[start..end].select_nth_unstable_by(mid - start, |a, b| a[axis].total_cmp(&b[axis]));
        let left = build_kd(points, start, mid, nodes);
        let right = build_kd(points, mid, end, nodes);
        nodes[id].children = Some((left, right));
    }
    id
}

/// Largest squared distance between any point of box `a` and any point of box `b`.
fn max_box_distance_sq(a: &KdNode, b: &KdNode) -> f64 {
    (0..3)
        .map(|k| {
            let d = (a.max[k] - b.min[k]).abs().max((b.max[k] - a.min[k]).abs());
            d * d
        })
        .sum()
}

fn dist_sq(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// Exact largest pairwise distance of `points` (see [`MeshOps::diameter`]).
pub fn exact_diameter(points: &[[f64; 3]]) -> f64 {
    if points.len() < 2 || !points.iter().flatten().all(|v| v.is_finite()) {
        return 0.0;
    }
    let mut pts = points.to_vec();
    // A good first bound from a few rounds of "farthest point from the last farthest point";
    // it is a real pairwise distance, so the search below only ever raises it.
    let farthest = |from: &[f64; 3]| {
        pts.iter()
            .map(|p| (dist_sq(from, p), *p))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap_or((0.0, *from))
    };
    let mut best = 0.0f64;
    let mut anchor = pts[0];
    for _ in 0..4 {
        let (d, p) = farthest(&anchor);
        best = best.max(d);
        anchor = p;
    }
    let mut nodes = Vec::new();
    let n = pts.len();
    build_kd(&mut pts, 0, n, &mut nodes);
    let mut stack = vec![(0usize, 0usize)];
    while let Some((ia, ib)) = stack.pop() {
        let (a, b) = (&nodes[ia], &nodes[ib]);
        if max_box_distance_sq(a, b) <= best {
            continue;
        }
        match (a.children, b.children) {
            (None, None) => {
                for i in a.start..a.end {
                    let from = if ia == ib { i + 1 } else { b.start };
                    for j in from..b.end {
                        best = best.max(dist_sq(&pts[i], &pts[j]));
                    }
                }
            }
            _ if ia == ib => {
                let (l, r) = a.children.unwrap_or((ia, ia));
                stack.extend([(l, l), (l, r), (r, r)]);
            }
            (Some((l, r)), None) => stack.extend([(l, ib), (r, ib)]),
            (None, Some((l, r))) => stack.extend([(ia, l), (ia, r)]),
            (Some((al, ar)), Some((bl, br))) => {
                // Split the bigger box: it bounds the distance most loosely.
                let size = |n: &KdNode| dist_sq(&n.min, &n.max);
                if size(a) >= size(b) {
                    stack.extend([(al, ib), (ar, ib)]);
                } else {
                    stack.extend([(ia, bl), (ia, br)]);
                }
            }
        }
    }
    best.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force(points: &[[f64; 3]]) -> f64 {
        let mut best = 0.0f64;
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                best = best.max(dist_sq(&points[i], &points[j]));
            }
        }
        best.sqrt()
    }

    #[test]
    fn diameter_equals_brute_force_on_random_and_structured_clouds() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for n in [2usize, 3, 17, 100, 1000, 3000] {
            let cube: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    [
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-0.2..0.2),
                    ]
                })
                .collect();
            assert_eq!(exact_diameter(&cube), brute_force(&cube), "cube n={n}");
            // Points on a sphere: many pairs are nearly antipodal, the hard case for pruning.
            let sphere: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    let v = Vector3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    )
                    .try_normalize(1e-9)
                    .unwrap_or(Vector3::x());
                    [v.x, v.y, v.z]
                })
                .collect();
            assert_eq!(
                exact_diameter(&sphere),
                brute_force(&sphere),
                "sphere n={n}"
            );
        }
        // Many duplicates (a box's corners repeated) must not stall the tree.
        let corners: Vec<[f64; 3]> = (0..4000)
            .map(|i| [(i % 2) as f64, ((i / 2) % 2) as f64, 0.5])
            .collect();
        assert_eq!(exact_diameter(&corners), 2f64.sqrt());
    }

    fn unit_square() -> Mesh {
        Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            normals: vec![[0.0, 0.0, 1.0]; 4],
            uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
            colors: None,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            texture: Some(Texture {
                width: 2,
                height: 2,
                // Top row red, green; bottom row blue, white.
                rgb: vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255],
            }),
            base_color: [9, 9, 9],
        }
    }

    #[test]
    fn sampling_is_uniform_by_area_and_reproducible() {
        // Two triangles of areas 1 and 3: three quarters of the samples fall in the second.
        let mesh = Mesh {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 2.0, 0.0],
                [0.0, 0.0, 1.0],
                [3.0, 0.0, 1.0],
                [0.0, 2.0, 1.0],
            ],
            normals: vec![[0.0, 0.0, 1.0]; 6],
            uvs: None,
            colors: None,
            triangles: vec![[0, 1, 2], [3, 4, 5]],
            texture: None,
            base_color: [0; 3],
        };
        let a = mesh.sample_surface(20_000, 3).unwrap();
        assert_eq!(a, mesh.sample_surface(20_000, 3).unwrap());
        assert_ne!(a, mesh.sample_surface(20_000, 4).unwrap());
        let in_second = a.iter().filter(|s| s.triangle == 1).count() as f64 / a.len() as f64;
        assert!((in_second - 0.75).abs() < 0.015, "{in_second}");
        // Uniform inside a triangle: the mean of the samples is the centroid.
        let first: Vec<_> = a.iter().filter(|s| s.triangle == 0).collect();
        let mean = first
            .iter()
            .fold(Vector3::zeros(), |m, s| m + s.position.coords)
            / first.len() as f64;
        assert!(
            (mean - Vector3::new(1.0 / 3.0, 2.0 / 3.0, 0.0)).norm() < 0.02,
            "{mean}"
        );
        for s in &a {
            assert!((s.normal - Vector3::z()).norm() < 1e-12);
            let tri = mesh.triangles[s.triangle];
            let p = tri
                .iter()
                .zip(s.barycentric)
                .fold(Vector3::zeros(), |acc, (&i, b)| {
                    let v = mesh.positions[i as usize];
                    acc + Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64) * b
                });
            assert!((p - s.position.coords).norm() < 1e-12);
        }
        let mut cloud = mesh.clone();
        cloud.triangles.clear();
        assert_eq!(cloud.sample_surface(1, 0), Err(MeshProblem::NoTriangles));
    }

    #[test]
    fn surface_color_uses_texture_then_vertex_colours_then_base() {
        let mut mesh = unit_square();
        // uv (0.25, 0.75) is the centre of the top-left (red) texel.
        let at = |m: &Mesh, u: f64, v: f64| {
            // In triangle 1 (0, 2, 3): p = b0*(0,0) + b1*(1,1) + b2*(0,1).
            let b1 = u;
            let b2 = v - u;
            m.surface_color(1, [1.0 - b1 - b2, b1, b2]).unwrap()
        };
        assert_eq!(at(&mesh, 0.25, 0.75), [255, 0, 0]);
        // uv (0.75, 0.25) in triangle 0: the bottom-right (white) texel's centre.
        assert_eq!(
            mesh.surface_color(0, [0.25, 0.5, 0.25]).unwrap(),
            [255, 255, 255]
        );
        // Halfway between red (0.25, 0.75) and green (0.75, 0.75) horizontally.
        assert_eq!(
            sample_texture(mesh.texture.as_ref().unwrap(), [0.5, 0.75]),
            [128, 128, 0]
        );
        // Wrapping: u = 1.25 is u = 0.25.
        assert_eq!(
            sample_texture(mesh.texture.as_ref().unwrap(), [1.25, 0.75]),
            [255, 0, 0]
        );
        mesh.texture = None;
        mesh.colors = Some(vec![[0, 0, 0], [200, 0, 0], [0, 100, 0], [0, 0, 50]]);
        assert_eq!(mesh.surface_color(0, [0.5, 0.5, 0.0]).unwrap(), [100, 0, 0]);
        assert_eq!(mesh.vertex_color(3).unwrap(), [0, 0, 50]);
        mesh.colors = None;
        assert_eq!(mesh.surface_color(0, [1.0, 0.0, 0.0]).unwrap(), [9, 9, 9]);
        assert_eq!(mesh.surface_color(2, [1.0, 0.0, 0.0]), None);
    }

    #[test]
    fn validate_reports_each_problem() {
        let good = unit_square();
        assert_eq!(good.validate(&MeshRequirements::surface()), Ok(()));
        let mut m = good.clone();
        m.positions[2][1] = f32::NAN;
        assert!(matches!(
            m.validate(&MeshRequirements::points()),
            Err(MeshProblem::NonFinite {
                vertex: 2,
                attribute: "position",
                ..
            })
        ));
        let mut m = good.clone();
        m.triangles[1][2] = 4;
        assert_eq!(
            m.validate(&MeshRequirements::points()),
            Err(MeshProblem::IndexOutOfRange {
                triangle: 1,
                index: 4,
                vertex_count: 4
            })
        );
        let mut m = good.clone();
        m.triangles.clear();
        assert_eq!(m.validate(&MeshRequirements::points()), Ok(()));
        assert_eq!(
            m.validate(&MeshRequirements::surface()),
            Err(MeshProblem::NoTriangles)
        );
        let mut m = good.clone();
        m.positions = vec![[0.5, 0.5, 0.5]; 4];
        assert_eq!(
            m.validate(&MeshRequirements::points()),
            Err(MeshProblem::AllCoincident { count: 4 })
        );
        let mut m = good.clone();
        m.positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
        ];
        assert_eq!(
            m.validate(&MeshRequirements::points()),
            Err(MeshProblem::ZeroArea { count: 2 })
        );
        let mut m = good.clone();
        m.positions[2] = [150.0, 0.0, 0.0];
        assert!(matches!(
            m.validate(&MeshRequirements::points()),
            Err(MeshProblem::TooLarge {
                what: "bounding box side in metres (a millimetre file needs scale 0.001)",
                ..
            })
        ));
        let mut m = good.clone();
        m.normals[0] = [0.0, 0.0, 2.0];
        assert!(matches!(
            m.validate(&MeshRequirements::points()),
            Err(MeshProblem::NotUnitNormal { vertex: 0, .. })
        ));
        let mut m = good.clone();
        m.uvs.as_mut().unwrap().pop();
        assert_eq!(
            m.validate(&MeshRequirements::points()),
            Err(MeshProblem::AttributeLength {
                attribute: "uvs",
                len: 3,
                vertex_count: 4
            })
        );
        let mut m = good;
        m.texture.as_mut().unwrap().rgb.pop();
        assert!(matches!(
            m.validate(&MeshRequirements::points()),
            Err(MeshProblem::TextureSize { .. })
        ));
    }

    #[test]
    fn normals_are_area_weighted_and_unit() {
        // A big triangle in z = 0 and a sliver tilted out of it share vertex 0.
        let positions = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -0.01, 0.01],
            [0.5, 0.5, 7.0],
        ];
        let n = compute_vertex_normals(&positions, &[[0, 1, 2], [0, 3, 1]]);
        let len = |v: [f32; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!((len(n[0]) - 1.0).abs() < 1e-6);
        assert!(n[0][2] > 0.99, "dominated by the big face: {:?}", n[0]);
        assert_eq!(n[2], [0.0, 0.0, 1.0]);
        assert_eq!(n[4], [0.0; 3], "unused vertex");
        // Out-of-range triangles are skipped, not a panic.
        assert_eq!(
            compute_vertex_normals(&positions, &[[0, 1, 9]])[0],
            [0.0; 3]
        );
    }

    #[test]
    fn bounds_and_area() {
        let m = unit_square();
        let b = m.bounds().unwrap();
        assert_eq!(b.extents(), Vector3::new(1.0, 1.0, 0.0));
        assert_eq!(b.center(), Point3::new(0.5, 0.5, 0.0));
        assert!((m.surface_area() - 1.0).abs() < 1e-12);
        assert!((m.diameter() - 2f64.sqrt()).abs() < 1e-12);
    }
}
