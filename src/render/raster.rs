//! Scan conversion of one screen-space triangle: exact coverage, interpolated inverse depth.
//!
//! Coverage is decided on a 1/256 px grid with integer edge functions, so it is exact: with the
//! top-left fill rule a pixel centre on an edge shared by two triangles belongs to exactly one
//! of them, and a closed mesh renders without cracks or double-drawn pixels. Interpolation
//! uses the unsnapped float positions instead, so depth matches the analytic surface rather
//! than the snapped one.

use super::camera::Projected;
use super::roi::Rect;

/// Sub-pixel bits of the coverage grid.
const SUBPIXEL_BITS: u32 = 8;
/// One pixel on the coverage grid.
const ONE: i64 = 1 << SUBPIXEL_BITS;
/// Half a pixel: pixel centres sit at `i·ONE + HALF`.
const HALF: i64 = ONE / 2;

/// A projected vertex as the rasteriser consumes it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct ScreenVertex {
    /// Position on the coverage grid (24.8 fixed point).
    pub x: i32,
    /// Row position on the coverage grid.
    pub y: i32,
    /// Unsnapped image position and inverse depth, for interpolation.
    pub u: f32,
    pub v: f32,
    pub inv_z: f32,
}

/// Rounds a continuous coordinate to the coverage grid (half away from zero). A plain cast
/// rather than `f32::round`, which is a libm call on baseline x86-64.
#[inline]
fn snap(c: f32) -> i32 {
    let s = c * ONE as f32;
    (s + 0.5_f32.copysign(s)) as i32
}

impl ScreenVertex {
    #[inline]
    pub fn new(p: Projected) -> Self {
        Self {
            x: snap(p.u),
            y: snap(p.v),
            u: p.u,
            v: p.v,
            inv_z: p.inv_z,
        }
    }
}

/// Edge function of the directed edge `a → b` at grid point `(px, py)`: positive on the side
/// where a front-facing triangle's third vertex lies.
#[inline]
fn edge_at(a: &ScreenVertex, b: &ScreenVertex, px: i64, py: i64) -> i64 {
    (px - i64::from(a.x)) * i64::from(b.y - a.y) - (py - i64::from(a.y)) * i64::from(b.x - a.x)
}

/// Twice the triangle's signed area on the coverage grid. Positive means front-facing: the
/// mesh's counter-clockwise-from-outside winding appears with this sign in an image whose y
/// axis points down. Zero means no pixel can be covered.
#[inline]
pub(crate) fn signed_area(t: &[ScreenVertex; 3]) -> i64 {
    edge_at(&t[0], &t[1], i64::from(t[2].x), i64::from(t[2].y))
}

/// The pixels of `clip` whose centres fall in the triangle's bounding box; `None` when there
/// are none, which also rejects sub-pixel triangles that fall between pixel centres.
#[inline]
pub(crate) fn pixel_bounds(t: &[ScreenVertex; 3], clip: &Rect) -> Option<Rect> {
    let (xs, ys) = (t.map(|v| i64::from(v.x)), t.map(|v| i64::from(v.y)));
    let lo = |c: [i64; 3]| (c[0].min(c[1]).min(c[2]) - HALF + ONE - 1) >> SUBPIXEL_BITS;
    let hi = |c: [i64; 3]| ((c[0].max(c[1]).max(c[2]) - HALF) >> SUBPIXEL_BITS) + 1;
    let x0 = lo(xs).max(i64::from(clip.x0));
    let y0 = lo(ys).max(i64::from(clip.y0));
    let x1 = hi(xs).min(i64::from(clip.x1));
    let y1 = hi(ys).min(i64::from(clip.y1));
    // The clamps put every bound inside `clip`, so the casts are lossless.
    (x0 < x1 && y0 < y1).then_some(Rect {
        x0: x0 as u32,
        y0: y0 as u32,
        x1: x1 as u32,
        y1: y1 as u32,
    })
}

/// An affine function of the image position, `at_origin + du·Δu + dv·Δv`, with `Δ` measured
/// from the interpolator's origin (vertex 0) to keep f32 evaluation free of cancellation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Plane {
    pub at_origin: f32,
    pub du: f32,
    pub dv: f32,
}

impl Plane {
    #[inline]
    pub fn at(&self, du: f32, dv: f32) -> f32 {
        self.at_origin + self.du * du + self.dv * dv
    }
}

/// The barycentric coordinates of vertices 1 and 2 as affine functions of the image position;
/// any per-vertex quantity that is affine in image space (inverse depth, attribute/z) becomes
/// a [`Plane`] from them.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Interpolator {
    /// Vertex 0's unsnapped position.
    pub origin: [f32; 2],
    grad1: [f64; 2],
    grad2: [f64; 2],
}

impl Interpolator {
    pub fn new(t: &[ScreenVertex; 3]) -> Self {
        // f64: a sliver triangle's determinant loses most of its digits to cancellation.
        let d = |i: usize| {
            (
                f64::from(t[i].u) - f64::from(t[0].u),
                f64::from(t[i].v) - f64::from(t[0].v),
            )
        };
        let ((d1u, d1v), (d2u, d2v)) = (d(1), d(2));
        let det = d1u * d2v - d1v * d2u;
        let inv = if det == 0.0 { 0.0 } else { 1.0 / det };
        Self {
            origin: [t[0].u, t[0].v],
            grad1: [d2v * inv, -d2u * inv],
            grad2: [-d1v * inv, d1u * inv],
        }
    }

    /// The affine function taking value `q[i]` at vertex `i`.
    pub fn plane(&self, q: [f32; 3]) -> Plane {
        let (a, b) = (f64::from(q[1] - q[0]), f64::from(q[2] - q[0]));
        Plane {
            at_origin: q[0],
            du: (a * self.grad1[0] + b * self.grad2[0]) as f32,
            dv: (a * self.grad1[1] + b * self.grad2[1]) as f32,
        }
    }
}

/// One edge's function stepped across the pixel grid.
#[derive(Clone, Copy)]
struct Edge {
    step_x: i64,
    step_y: i64,
    /// Value at the first pixel centre, biased so that `>= 0` means covered.
    start: i64,
}

impl Edge {
    fn new(a: &ScreenVertex, b: &ScreenVertex, px: i64, py: i64) -> Self {
        // Gradient of `edge_at` along x and y.
        let (dx, dy) = (i64::from(b.y - a.y), i64::from(a.x - b.x));
        // Top-left rule: a pixel centre exactly on an edge is covered only if the edge is a
        // left edge (interior to its right: value grows with x) or a top edge (horizontal,
        // interior below: value grows with y). Shared edges have opposite gradients in their
        // two triangles, so exactly one of them owns the centre.
        let top_left = dx > 0 || (dx == 0 && dy > 0);
        Self {
            step_x: dx * ONE,
            step_y: dy * ONE,
            start: edge_at(a, b, px, py) - i64::from(!top_left),
        }
    }
}

/// Calls `fragment(x, y, inv_z)` for each pixel in `bounds` (from [`pixel_bounds`]) whose
/// centre the triangle covers. The triangle must have a positive [`signed_area`].
#[inline]
pub(crate) fn rasterize(
    t: &[ScreenVertex; 3],
    bounds: &Rect,
    interp: &Interpolator,
    mut fragment: impl FnMut(u32, u32, f32),
) {
    let px = i64::from(bounds.x0) * ONE + HALF;
    let py = i64::from(bounds.y0) * ONE + HALF;
    let edges = [(1, 2), (2, 0), (0, 1)].map(|(a, b)| Edge::new(&t[a], &t[b], px, py));
    let w = interp.plane(t.map(|v| v.inv_z));
    // Inverse depth is affine over the triangle, so it lies between its vertex values; the
    // clamp only removes extrapolation at pixel centres just outside the unsnapped triangle.
    let w_min = t[0].inv_z.min(t[1].inv_z).min(t[2].inv_z);
    let w_max = t[0].inv_z.max(t[1].inv_z).max(t[2].inv_z);
    // Offsets from vertex 0 to pixel centres are computed from the pixel coordinates alone
    // (an exact integer minus a per-triangle constant), never accumulated from where `bounds`
    // starts, so a pixel gets the bit-identical depth whatever region it is rendered in.
    let (u_half, v_half) = (interp.origin[0] - 0.5, interp.origin[1] - 0.5);
    let mut row = edges.map(|e| e.start);
    for y in bounds.y0..bounds.y1 {
        let [mut e0, mut e1, mut e2] = row;
        let w_row = w.at_origin + w.dv * (y as f32 - v_half);
        let mut xf = bounds.x0 as f32;
        let mut entered = false;
        for x in bounds.x0..bounds.x1 {
            if (e0 | e1 | e2) >= 0 {
                entered = true;
                let w = w_row + w.du * (xf - u_half);
                // Compare-and-select rather than `f32::max/min`, whose NaN handling costs
                // several instructions in the hottest loop (w is never NaN here).
                let w = if w < w_min {
                    w_min
                } else if w > w_max {
                    w_max
                } else {
                    w
                };
                fragment(x, y, w);
            } else if entered {
                // The triangle is convex: once a row leaves it, it does not come back.
                break;
            }
            e0 += edges[0].step_x;
            e1 += edges[1].step_x;
            e2 += edges[2].step_x;
            xf += 1.0;
        }
        for (r, e) in row.iter_mut().zip(&edges) {
            *r += e.step_y;
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn vertex(u: f32, v: f32) -> ScreenVertex {
        ScreenVertex::new(Projected { u, v, inv_z: 1.0 })
    }

    /// Coverage count per pixel of a `w × h` image after rasterising `tris` (either winding).
    fn coverage(tris: &[[ScreenVertex; 3]], w: u32, h: u32) -> Vec<u32> {
        let clip = Rect {
            x0: 0,
            y0: 0,
            x1: w,
            y1: h,
        };
        let mut count = vec![0; (w * h) as usize];
        for t in tris {
            let t = if signed_area(t) < 0 {
                [t[0], t[2], t[1]]
            } else {
                *t
            };
            if signed_area(&t) == 0 {
                continue;
            }
            if let Some(b) = pixel_bounds(&t, &clip) {
                rasterize(&t, &b, &Interpolator::new(&t), |x, y, _| {
                    count[(y * w + x) as usize] += 1;
                });
            }
        }
        count
    }

    /// A jittered grid triangulated with random diagonals tiles its rectangle: every pixel
    /// centre inside is covered exactly once, none outside. Jitter on a half-pixel lattice puts
    /// many pixel centres exactly on edges and vertices, where only the fill rule decides.
    #[test]
    fn shared_edges_neither_crack_nor_double_draw() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (n, cell, x0, y0) = (12_usize, 6.0_f32, 5.0_f32, 7.0_f32);
        for _ in 0..20 {
            let mut grid = vec![[0.0_f32; 2]; (n + 1) * (n + 1)];
            for j in 0..=n {
                for i in 0..=n {
                    let border = i == 0 || j == 0 || i == n || j == n;
                    let jitter = |rng: &mut ChaCha8Rng| {
                        if border {
                            0.0
                        } else {
                            rng.random_range(-4_i32..=4) as f32 * 0.5
                        }
                    };
                    grid[j * (n + 1) + i] = [
                        x0 + i as f32 * cell + jitter(&mut rng),
                        y0 + j as f32 * cell + jitter(&mut rng),
                    ];
                }
            }
            let at = |i: usize, j: usize| {
                let g = grid[j * (n + 1) + i];
                vertex(g[0], g[1])
            };
            let mut tris = Vec::new();
            for j in 0..n {
                for i in 0..n {
                    let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
                    if rng.random_bool(0.5) {
                        tris.extend([[a, b, c], [a, c, d]]);
                    } else {
                        tris.extend([[a, b, d], [b, c, d]]);
                    }
                }
            }
            let (w, h) = (90, 90);
            let count = coverage(&tris, w, h);
            let extent = n as f32 * cell;
            for y in 0..h {
                for x in 0..w {
                    let (u, v) = (x as f32 + 0.5, y as f32 + 0.5);
                    let inside = u > x0 && u < x0 + extent && v > y0 && v < y0 + extent;
                    assert_eq!(
                        count[(y * w + x) as usize],
                        u32::from(inside),
                        "pixel {x},{y}"
                    );
                }
            }
        }
    }

    #[test]
    fn pixel_centre_convention_and_top_left_ownership() {
        // A 2×2 px square on integer corners covers exactly the 4 pixels whose centres it holds.
        let (a, b, c, d) = (
            vertex(2.0, 3.0),
            vertex(4.0, 3.0),
            vertex(4.0, 5.0),
            vertex(2.0, 5.0),
        );
        let count = coverage(&[[a, b, c], [a, c, d]], 8, 8);
        let covered: Vec<_> = (0..64)
            .filter(|&i| count[i] == 1)
            .map(|i| (i % 8, i / 8))
            .collect();
        assert_eq!(covered, vec![(2, 3), (3, 3), (2, 4), (3, 4)]);
        // Edges through pixel centres: the left and top ones own them, right and bottom don't.
        let (a, b, c, d) = (
            vertex(1.5, 1.5),
            vertex(3.5, 1.5),
            vertex(3.5, 3.5),
            vertex(1.5, 3.5),
        );
        let count = coverage(&[[a, b, c], [a, c, d]], 8, 8);
        let covered: Vec<_> = (0..64)
            .filter(|&i| count[i] == 1)
            .map(|i| (i % 8, i / 8))
            .collect();
        assert_eq!(covered, vec![(1, 1), (2, 1), (1, 2), (2, 2)]);
    }

    #[test]
    fn sub_pixel_triangles_between_centres_are_rejected() {
        let t = [vertex(3.6, 3.6), vertex(4.4, 3.6), vertex(4.0, 4.4)];
        let clip = Rect {
            x0: 0,
            y0: 0,
            x1: 8,
            y1: 8,
        };
        assert_eq!(pixel_bounds(&t, &clip), None);
        let t = [vertex(3.2, 3.2), vertex(3.9, 3.3), vertex(3.4, 3.9)];
        assert!(pixel_bounds(&t, &clip).is_some());
    }

    #[test]
    fn inverse_depth_is_interpolated_affinely() {
        let mk = |u, v, inv_z| ScreenVertex::new(Projected { u, v, inv_z });
        let t = [mk(0.3, 0.2, 1.0), mk(20.7, 1.1, 2.0), mk(2.2, 18.9, 4.0)];
        let t = if signed_area(&t) < 0 {
            [t[0], t[2], t[1]]
        } else {
            t
        };
        let interp = Interpolator::new(&t);
        let plane = interp.plane(t.map(|v| v.inv_z));
        for (i, v) in t.iter().enumerate() {
            let du = v.u - interp.origin[0];
            let dv = v.v - interp.origin[1];
            assert!((plane.at(du, dv) - v.inv_z).abs() < 1e-5, "vertex {i}");
        }
    }
}
