//! The camera-space planes a frame is clipped against, and per-vertex outcodes.
//!
//! All planes pass through the camera centre except the near plane, so a plane test is valid
//! for points behind the camera too: a triangle whose three vertices are outside one plane is
//! invisible, whatever their depth. Outcodes let the triangle loop reject geometry outside the
//! region of interest with one AND, and send to the (rare) clipping path only triangles that
//! cross the near plane or leave the guard band.

use super::camera::Projector;
use super::roi::Rect;

/// How far outside the image, px, a vertex may project and still be rasterised unclipped.
/// With images up to `MAX_IMAGE_SIZE` this bounds fixed-point coordinates to ±2^22 (24.8), so
/// edge functions fit an i64 with room to spare; wide enough that only triangles very close
/// to the camera or far off-screen get clipped against it.
pub(crate) const GUARD_BAND: f32 = 8192.0;

/// Outcode bit: the vertex is in front of the near plane (`z < near`).
pub(crate) const NEAR: u32 = 1;
/// Outcode bits: outside the region of interest (left, right, top, bottom).
const ROI_SHIFT: u32 = 1;
/// Outcode bits: outside the guard band.
const GUARD_SHIFT: u32 = 5;
/// A triangle all of whose vertices share one of these bits is invisible.
pub(crate) const REJECT: u32 = NEAR | (0b1111 << ROI_SHIFT);
/// A triangle with any vertex carrying one of these bits must be clipped before rasterising.
pub(crate) const CLIP: u32 = NEAR | (0b1111 << GUARD_SHIFT);

/// Planes as `n · p >= 0` inside, in camera space: left, right, top, bottom.
type Planes = [[f32; 3]; 4];

/// The clipping volume of one render call.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frustum {
    pub near: f32,
    roi: Planes,
    pub guard: Planes,
}

/// The four side planes through the camera centre bounding image columns `x0..x1` and rows
/// `y0..y1` (continuous coordinates): `u >= x0` is `fx·x + (cx − x0)·z >= 0`, and so on.
fn side_planes(k: &Projector, x0: f32, y0: f32, x1: f32, y1: f32) -> Planes {
    [
        [k.fx, 0.0, k.cx - x0],
        [-k.fx, 0.0, x1 - k.cx],
        [0.0, k.fy, k.cy - y0],
        [0.0, -k.fy, y1 - k.cy],
    ]
}

#[inline]
fn dot(n: &[f32; 3], p: &[f32; 3]) -> f32 {
    n[0] * p[0] + n[1] * p[1] + n[2] * p[2]
}

impl Frustum {
    pub fn new(k: &Projector, width: u32, height: u32, roi: Rect, near: f32) -> Self {
        let (w, h) = (width as f32, height as f32);
        Self {
            near,
            roi: side_planes(
                k,
                roi.x0 as f32,
                roi.y0 as f32,
                roi.x1 as f32,
                roi.y1 as f32,
            ),
            guard: side_planes(k, -GUARD_BAND, -GUARD_BAND, w + GUARD_BAND, h + GUARD_BAND),
        }
    }

    /// Which planes `p` is outside of, as `NEAR | ROI bits | GUARD bits`.
    #[inline]
    pub fn outcode(&self, p: &[f32; 3]) -> u32 {
        let mut code = u32::from(p[2] < self.near);
        for (i, (r, g)) in self.roi.iter().zip(&self.guard).enumerate() {
            code |= u32::from(dot(r, p) < 0.0) << (ROI_SHIFT + i as u32);
            code |= u32::from(dot(g, p) < 0.0) << (GUARD_SHIFT + i as u32);
        }
        code
    }

    /// Signed distance-like value to guard plane `i`, `>= 0` inside.
    #[inline]
    pub fn guard_distance(&self, i: usize, p: &[f32; 3]) -> f32 {
        dot(&self.guard[i], p)
    }

    /// Whether `p` is outside guard plane `i`; agrees with `outcode` by construction.
    #[inline]
    pub fn outside_guard(&self, i: usize, p: &[f32; 3]) -> bool {
        self.guard_distance(i, p) < 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frustum() -> (Projector, Frustum) {
        // Principal point at (320, 240) in the rasteriser's pixel-edge coordinates.
        let k = Projector::new(&crate::config::CameraIntrinsics::pinhole(
            640,
            480,
            [500.0, 500.0],
            [319.5, 239.5],
        ));
        let roi = Rect {
            x0: 100,
            y0: 100,
            x1: 200,
            y1: 150,
        };
        (k, Frustum::new(&k, 640, 480, roi, 0.01))
    }

    #[test]
    fn outcodes_follow_the_projection() {
        let (k, f) = frustum();
        let at = |u: f32, v: f32, z: f32| k.unproject(u, v, z);
        assert_eq!(f.outcode(&at(150.0, 120.0, 1.0)), 0);
        assert_eq!(f.outcode(&at(150.0, 120.0, 0.001)), NEAR);
        assert_eq!(f.outcode(&at(99.0, 120.0, 1.0)), 1 << ROI_SHIFT);
        assert_eq!(f.outcode(&at(201.0, 120.0, 1.0)), 2 << ROI_SHIFT);
        assert_eq!(f.outcode(&at(150.0, 99.0, 1.0)), 4 << ROI_SHIFT);
        assert_eq!(f.outcode(&at(150.0, 151.0, 1.0)), 8 << ROI_SHIFT);
        let far_left = f.outcode(&at(-GUARD_BAND - 1.0, 120.0, 1.0));
        assert_eq!(far_left, (1 << ROI_SHIFT) | (1 << GUARD_SHIFT));
        assert_eq!(far_left & CLIP, 1 << GUARD_SHIFT);
        // Behind the camera a point right of centre lies left of every side plane's inside.
        let behind = f.outcode(&[1.0, 0.0, -1.0]);
        assert_ne!(behind & NEAR, 0);
        assert_ne!(behind & (2 << ROI_SHIFT), 0);
    }
}
