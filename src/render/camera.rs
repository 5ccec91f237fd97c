//! The pinhole camera as the renderer uses it, and the one projection formula every stage
//! shares.
//!
//! There is one intrinsics type, [`CameraIntrinsics`], with the calibration's convention
//! (OpenCV's, BOP's): the optical frame has x right, y down, z forward; a camera-frame point
//! `(x, y, z)` with `z > 0` lands at `u = fx·x/z + cx`, `v = fy·y/z + cy`; pixel `(i, j)`
//! (column `i`, row `j`, row 0 at the top) has its centre at `(i, j)`.
//!
//! Inside, the rasteriser works in *pixel-edge* coordinates, half a pixel over: pixel `i`
//! spans `[i, i+1)`, so its fixed-point edge functions sample at `i + ½` and `floor` of a
//! coordinate is the pixel it falls in. Only `pixel_edge_centre` adds the half pixel, for
//! `Projector` and for [`projected_extent`], which hands region-of-interest builders their
//! bounds in those coordinates.

use nalgebra::{Isometry3, Point3};

use super::{MAX_IMAGE_SIZE, RenderError};
use crate::config::CameraIntrinsics;
use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_ops::MeshOps;

/// Largest focal length or principal-point coordinate accepted, px: far beyond any lens, and
/// small enough to stay exact enough in the renderer's f32 arithmetic. (Comparisons against it
/// also refuse NaN and infinities.)
const MAX_PARAMETER: f64 = 1e6;

/// Nearest a bounding-box corner may come to the camera for its projection to bound a region,
/// m: closer, the projection is unbounded.
const NEAREST_CORNER: f64 = 1e-3;

/// Checks that the renderer can draw with `k`: the image size and the camera parameters. (The
/// renderer draws rectified images: lens distortion is not applied.)
///
/// # Errors
/// [`RenderError::ZeroSizeImage`], [`RenderError::ImageTooLarge`] or
/// [`RenderError::InvalidIntrinsics`].
pub fn validate_intrinsics(k: &CameraIntrinsics) -> Result<(), RenderError> {
    if k.width == 0 || k.height == 0 {
        return Err(RenderError::ZeroSizeImage);
    }
    if k.width > MAX_IMAGE_SIZE || k.height > MAX_IMAGE_SIZE {
        return Err(RenderError::ImageTooLarge {
            width: k.width,
            height: k.height,
        });
    }
    let focal_ok = |f: f64| f > 0.0 && f <= MAX_PARAMETER;
    let centre_ok = |c: f64| c.abs() <= MAX_PARAMETER;
    if !(focal_ok(k.fx) && focal_ok(k.fy) && centre_ok(k.cx) && centre_ok(k.cy)) {
        return Err(RenderError::InvalidIntrinsics);
    }
    Ok(())
}

/// The principal point in pixel-edge coordinates (the module doc's half pixel): the one place
/// the renderer's convention meets the calibration's.
fn pixel_edge_centre(k: &CameraIntrinsics) -> [f64; 2] {
    [k.cx + 0.5, k.cy + 0.5]
}

/// Where a mesh's bounding box lands in the image, in pixel-edge coordinates (module doc):
/// `floor(u0)` is the first column it touches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelExtent {
    /// Smallest column coordinate.
    pub u0: f64,
    /// Smallest row coordinate.
    pub v0: f64,
    /// Largest column coordinate.
    pub u1: f64,
    /// Largest row coordinate.
    pub v1: f64,
}

/// The extent of the projections of `mesh`'s bounding-box corners under every pose in `poses`
/// (each `T_camera_model`); `None` when the mesh has no vertices or a corner comes within
/// 1 mm of the camera plane or behind it (the projection is unbounded there: callers take the
/// whole image). Regions of interest around objects are built from it.
pub fn projected_extent(
    k: &CameraIntrinsics,
    mesh: &Mesh,
    poses: &[Isometry3<f64>],
) -> Option<PixelExtent> {
    let b = mesh.bounds()?;
    let [cx, cy] = pixel_edge_centre(k);
    let mut e = PixelExtent {
        u0: f64::INFINITY,
        v0: f64::INFINITY,
        u1: f64::NEG_INFINITY,
        v1: f64::NEG_INFINITY,
    };
    for pose in poses {
        for c in 0..8 {
            let corner = Point3::new(
                if c & 1 == 0 { b.min.x } else { b.max.x },
                if c & 2 == 0 { b.min.y } else { b.max.y },
                if c & 4 == 0 { b.min.z } else { b.max.z },
            );
            let p = pose * corner;
            if p.z <= NEAREST_CORNER {
                return None;
            }
            let (u, v) = (k.fx * p.x / p.z + cx, k.fy * p.y / p.z + cy);
            (e.u0, e.v0, e.u1, e.v1) = (e.u0.min(u), e.v0.min(v), e.u1.max(u), e.v1.max(v));
        }
    }
    Some(e)
}

/// The intrinsics in the renderer's working precision (f32: a 640 px coordinate keeps ~1e-4 px
/// of resolution, far below the rasteriser's 1/256 px grid).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Projector {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// `1 / fx`, `1 / fy`: the shader unprojects every pixel, so it multiplies.
    inv_fx: f32,
    inv_fy: f32,
}

/// A projected vertex: continuous image position and inverse depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Projected {
    pub u: f32,
    pub v: f32,
    /// `1 / z`: the quantity that is affine in image space, so the one interpolated.
    pub inv_z: f32,
}

impl Projector {
    /// The projector for `k`, in pixel-edge coordinates (the module doc's half pixel).
    pub fn new(k: &CameraIntrinsics) -> Self {
        let [cx, cy] = pixel_edge_centre(k);
        Self {
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: cx as f32,
            cy: cy as f32,
            inv_fx: (1.0 / k.fx) as f32,
            inv_fy: (1.0 / k.fy) as f32,
        }
    }

    /// The module-doc formula; the caller guarantees `z >= near > 0`. Every vertex, original or
    /// made by clipping, goes through this one function so that shared edges snap identically.
    #[inline]
    pub fn project(&self, p: [f32; 3]) -> Projected {
        let inv_z = 1.0 / p[2];
        Projected {
            u: self.fx * p[0] * inv_z + self.cx,
            v: self.fy * p[1] * inv_z + self.cy,
            inv_z,
        }
    }

    /// Camera-frame point seen at image position `(u, v)` at depth `z` (inverse of `project`);
    /// the shader uses it to rebuild the surface point for lighting.
    #[inline]
    pub fn unproject(&self, u: f32, v: f32, z: f32) -> [f32; 3] {
        [
            z * (u - self.cx) * self.inv_fx,
            z * (v - self.cy) * self.inv_fy,
            z,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> CameraIntrinsics {
        CameraIntrinsics::pinhole(640, 480, [600.0, 610.0], [320.0, 238.75])
    }

    #[test]
    fn validate_rejects_bad_inputs() {
        let with = |f: fn(&mut CameraIntrinsics)| {
            let mut k = k();
            f(&mut k);
            validate_intrinsics(&k)
        };
        assert_eq!(with(|k| k.width = 0), Err(RenderError::ZeroSizeImage));
        assert!(matches!(
            with(|k| k.height = MAX_IMAGE_SIZE + 1),
            Err(RenderError::ImageTooLarge { .. })
        ));
        for bad in [
            with(|k| k.fx = 0.0),
            with(|k| k.fy = -1.0),
            with(|k| k.cx = f64::NAN),
            with(|k| k.fx = f64::INFINITY),
        ] {
            assert_eq!(bad, Err(RenderError::InvalidIntrinsics));
        }
        assert_eq!(validate_intrinsics(&k()), Ok(()));
    }

    /// The f32 projection is the calibration's projection moved half a pixel (pixel-edge
    /// coordinates), and `unproject` inverts it.
    #[test]
    fn f32_projection_is_the_calibrations_plus_half_a_pixel_and_round_trips() {
        let k = k();
        let proj = Projector::new(&k);
        let p = [0.031_f32, -0.052, 0.47];
        let q = proj.project(p);
        let (u, v) = k
            .project(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .unwrap();
        assert!((q.u as f64 - (u + 0.5)).abs() < 1e-3);
        assert!((q.v as f64 - (v + 0.5)).abs() < 1e-3);
        assert!((q.inv_z - 1.0 / 0.47).abs() < 1e-6);
        let back = proj.unproject(q.u, q.v, p[2]);
        for (a, b) in back.iter().zip(p) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    /// A cube's extent holds the projections of its corners, and a corner behind the camera
    /// gives no extent.
    #[test]
    fn projected_extent_bounds_the_corners() {
        let k = k();
        let cube = crate::geometry::primitives::box_mesh([0.1, 0.1, 0.1], [200, 200, 200]);
        let pose = Isometry3::translation(0.0, 0.0, 1.0);
        let e = projected_extent(&k, &cube, &[pose]).unwrap();
        // Corners at x = ±0.05 and z = 0.95 reach furthest: 600·0.05/0.95 px either side (the
        // mesh is f32: a few 1e-7 px off).
        let half = 600.0 * 0.05 / 0.95;
        assert!((e.u0 - (320.5 - half)).abs() < 1e-5 && (e.u1 - (320.5 + half)).abs() < 1e-5);
        assert!(projected_extent(&k, &cube, &[Isometry3::translation(0.0, 0.0, 0.02)]).is_none());
    }
}
