//! Sutherland–Hodgman clipping of a triangle in camera space, for the few triangles that cross
//! the near plane or leave the guard band.
//!
//! Clipping happens before the perspective divide, where it is exact and where attributes are
//! linear along each edge. The intersection on an edge is always computed from its inside
//! endpoint towards its outside one, so the two triangles sharing the edge produce the
//! bit-identical point and stay watertight after snapping.

use super::frustum::Frustum;

/// A polygon corner: camera-frame position and `N` attributes interpolated with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ClipVertex<const N: usize> {
    pub p: [f32; 3],
    pub attrs: [f32; N],
}

/// A triangle clipped by the near plane and four guard planes has at most 3 + 5 corners.
const MAX_CORNERS: usize = 8;

/// A convex polygon of at most [`MAX_CORNERS`] corners, stored inline (no allocation).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Polygon<const N: usize> {
    corners: [ClipVertex<N>; MAX_CORNERS],
    len: usize,
}

impl<const N: usize> Polygon<N> {
    fn empty(fill: ClipVertex<N>) -> Self {
        Self {
            corners: [fill; MAX_CORNERS],
            len: 0,
        }
    }

    pub fn corners(&self) -> &[ClipVertex<N>] {
        &self.corners[..self.len]
    }

    fn push(&mut self, v: ClipVertex<N>) {
        self.corners[self.len] = v;
        self.len += 1;
    }

    /// Keeps the part where `distance >= 0`; `exact` (when set) receives the plane's defining
    /// coordinate value so points on the near plane get exactly `z = near`.
    fn clip(&self, distance: impl Fn(&[f32; 3]) -> f32, exact: Option<f32>) -> Self {
        let mut out = Self::empty(self.corners[0]);
        let c = self.corners();
        for (i, cur) in c.iter().enumerate() {
            let next = &c[(i + 1) % c.len()];
            let (dc, dn) = (distance(&cur.p), distance(&next.p));
            if dc >= 0.0 {
                out.push(*cur);
            }
            if (dc >= 0.0) != (dn >= 0.0) {
                let (inside, outside, di, dout) = if dc >= 0.0 {
                    (cur, next, dc, dn)
                } else {
                    (next, cur, dn, dc)
                };
                let t = di / (di - dout);
                let mut v = ClipVertex {
                    p: std::array::from_fn(|k| inside.p[k] + t * (outside.p[k] - inside.p[k])),
                    attrs: std::array::from_fn(|k| {
                        inside.attrs[k] + t * (outside.attrs[k] - inside.attrs[k])
                    }),
                };
                if let Some(z) = exact {
                    v.p[2] = z;
                }
                out.push(v);
            }
        }
        out
    }
}

/// The part of triangle `tri` inside the near plane and the guard band.
pub(crate) fn clip_triangle<const N: usize>(
    tri: [ClipVertex<N>; 3],
    frustum: &Frustum,
) -> Polygon<N> {
    let mut poly = Polygon::empty(tri[0]);
    for v in tri {
        poly.push(v);
    }
    let near = frustum.near;
    poly = poly.clip(|p| p[2] - near, Some(near));
    for plane in 0..4 {
        if poly
            .corners()
            .iter()
            .any(|v| frustum.outside_guard(plane, &v.p))
        {
            poly = poly.clip(|p| frustum.guard_distance(plane, p), None);
        }
    }
    poly
}

#[cfg(test)]
mod tests {
    use super::super::camera::Projector;
    use super::super::frustum::GUARD_BAND;
    use super::super::roi::Rect;
    use super::*;

    fn frustum(near: f32) -> (Projector, Frustum) {
        // Principal point at (50, 50) in the rasteriser's pixel-edge coordinates.
        let k = Projector::new(&crate::config::CameraIntrinsics::pinhole(
            100,
            100,
            [100.0, 100.0],
            [49.5, 49.5],
        ));
        let full = Rect {
            x0: 0,
            y0: 0,
            x1: 100,
            y1: 100,
        };
        (k, Frustum::new(&k, 100, 100, full, near))
    }

    fn cv(p: [f32; 3], a: f32) -> ClipVertex<1> {
        ClipVertex { p, attrs: [a] }
    }

    #[test]
    fn near_plane_cuts_off_a_corner_with_linear_attributes() {
        let (_, f) = frustum(0.5);
        let poly = clip_triangle(
            [
                cv([0.0, 0.0, 0.0], 0.0),
                cv([0.0, 1.0, 1.0], 1.0),
                cv([1.0, 0.0, 1.0], 1.0),
            ],
            &f,
        );
        let c = poly.corners();
        assert_eq!(c.len(), 4);
        for v in c {
            assert!(v.p[2] >= 0.5);
            // The attribute equals z on this triangle, so it must stay equal along cut edges.
            assert!((v.attrs[0] - v.p[2]).abs() < 1e-6);
        }
        assert_eq!(c.iter().filter(|v| v.p[2] == 0.5).count(), 2);
    }

    #[test]
    fn fully_behind_is_empty_and_fully_inside_is_unchanged() {
        let (_, f) = frustum(0.5);
        let behind = [
            cv([0.0, 0.0, 0.1], 0.0),
            cv([0.1, 0.0, 0.2], 0.0),
            cv([0.0, 0.1, 0.3], 0.0),
        ];
        assert!(clip_triangle(behind, &f).corners().is_empty());
        let inside = [
            cv([0.0, 0.0, 1.0], 0.0),
            cv([0.1, 0.0, 1.0], 0.0),
            cv([0.0, 0.1, 1.0], 0.0),
        ];
        assert_eq!(clip_triangle(inside, &f).corners(), &inside);
    }

    #[test]
    fn shared_edge_cut_points_are_bit_identical() {
        let (_, f) = frustum(0.01);
        let (a, b) = (cv([0.013, -0.2, 0.003], 0.0), cv([0.27, 0.31, 0.9], 1.0));
        let left = clip_triangle([a, b, cv([-0.4, 0.1, 0.7], 0.0)], &f);
        let right = clip_triangle([b, a, cv([0.5, -0.3, 0.6], 0.0)], &f);
        let on_plane = |p: &Polygon<1>| -> Vec<[f32; 3]> {
            p.corners()
                .iter()
                .filter(|v| v.p[2] == 0.01)
                .map(|v| v.p)
                .collect()
        };
        let shared: Vec<_> = on_plane(&left)
            .into_iter()
            .filter(|p| on_plane(&right).contains(p))
            .collect();
        assert_eq!(shared.len(), 1);
    }

    #[test]
    fn guard_band_bounds_projections() {
        let (k, f) = frustum(0.001);
        // Close to the near plane and far to the side: projects way past the guard band.
        let tri = [
            cv([-5.0, 0.0, 0.002], 0.0),
            cv([5.0, 0.0, 0.002], 0.0),
            cv([0.0, 0.5, 1.0], 0.0),
        ];
        let poly = clip_triangle(tri, &f);
        assert!(poly.corners().len() >= 3);
        for v in poly.corners() {
            let q = k.project(v.p);
            assert!(
                q.u >= -GUARD_BAND - 1.0 && q.u <= 100.0 + GUARD_BAND + 1.0,
                "{}",
                q.u
            );
        }
    }
}
