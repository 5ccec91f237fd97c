//! The pinhole camera model and the one projection formula every stage shares.
//!
//! Convention (OpenCV's): the optical frame has x right, y down, z forward. A camera-frame point
//! `(x, y, z)` with `z > 0` lands at the continuous image position `u = fx·x/z + cx`,
//! `v = fy·y/z + cy`. Pixel `(i, j)` (column `i`, row `j`, row 0 at the top) covers
//! `[i, i+1) × [j, j+1)` and is sampled at its centre `(i + 0.5, j + 0.5)`, so a principal point
//! at `(cx, cy) = (w/2, h/2)` sits on the corner between the four middle pixels.

use nalgebra::{Point2, Point3};

use super::{MAX_IMAGE_SIZE, RenderError};

/// Largest focal length or principal-point coordinate accepted, px: far beyond any lens, and
/// small enough to stay exact enough in the renderer's f32 arithmetic. (Comparisons against it
/// also refuse NaN and infinities.)
const MAX_PARAMETER: f64 = 1e6;

/// Pinhole intrinsics without distortion (the search renders for rectified images).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length along x, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point x, px (continuous coordinates, see the module doc).
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
}

impl Intrinsics {
    /// Checks the image size and the camera parameters.
    ///
    /// # Errors
    /// [`RenderError::ZeroSizeImage`], [`RenderError::ImageTooLarge`] or
    /// [`RenderError::InvalidIntrinsics`].
    pub fn validate(&self) -> Result<(), RenderError> {
        if self.width == 0 || self.height == 0 {
            return Err(RenderError::ZeroSizeImage);
        }
        if self.width > MAX_IMAGE_SIZE || self.height > MAX_IMAGE_SIZE {
            return Err(RenderError::ImageTooLarge {
                width: self.width,
                height: self.height,
            });
        }
        let focal_ok = |f: f64| f > 0.0 && f <= MAX_PARAMETER;
        let centre_ok = |c: f64| c.abs() <= MAX_PARAMETER;
        if !(focal_ok(self.fx) && focal_ok(self.fy) && centre_ok(self.cx) && centre_ok(self.cy)) {
            return Err(RenderError::InvalidIntrinsics);
        }
        Ok(())
    }

    /// Projects a camera-frame point to continuous image coordinates; `None` behind the camera
    /// (`z <= 0`). The search uses it to place regions of interest around projected objects.
    #[must_use]
    pub fn project(&self, p_camera: &Point3<f64>) -> Option<Point2<f64>> {
        (p_camera.z > 0.0).then(|| {
            Point2::new(
                self.fx * p_camera.x / p_camera.z + self.cx,
                self.fy * p_camera.y / p_camera.z + self.cy,
            )
        })
    }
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
    pub fn new(k: &Intrinsics) -> Self {
        Self {
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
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

/// The renderer's intrinsics for calibration intrinsics: calibration files use the OpenCV
/// convention (pixel centres at integer coordinates), the renderer samples pixel `i` at
/// `i + 0.5`, so the principal point moves by half a pixel.
pub fn render_intrinsics(c: &crate::config::CameraIntrinsics) -> Intrinsics {
    Intrinsics {
        width: c.width,
        height: c.height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx + 0.5,
        cy: c.cy + 0.5,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 600.0,
            fy: 610.0,
            cx: 320.5,
            cy: 239.25,
        }
    }

    #[test]
    fn validate_rejects_bad_inputs() {
        assert_eq!(
            Intrinsics { width: 0, ..k() }.validate(),
            Err(RenderError::ZeroSizeImage)
        );
        assert!(matches!(
            Intrinsics {
                height: MAX_IMAGE_SIZE + 1,
                ..k()
            }
            .validate(),
            Err(RenderError::ImageTooLarge { .. })
        ));
        for bad in [
            Intrinsics { fx: 0.0, ..k() },
            Intrinsics { fy: -1.0, ..k() },
            Intrinsics {
                cx: f64::NAN,
                ..k()
            },
            Intrinsics {
                fx: f64::INFINITY,
                ..k()
            },
        ] {
            assert_eq!(bad.validate(), Err(RenderError::InvalidIntrinsics));
        }
        assert_eq!(k().validate(), Ok(()));
    }

    #[test]
    fn f32_projection_matches_f64_and_round_trips() {
        let k = k();
        let proj = Projector::new(&k);
        let p = [0.031_f32, -0.052, 0.47];
        let q = proj.project(p);
        let exact = k
            .project(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .unwrap();
        assert!((q.u as f64 - exact.x).abs() < 1e-3);
        assert!((q.v as f64 - exact.y).abs() < 1e-3);
        assert!((q.inv_z - 1.0 / 0.47).abs() < 1e-6);
        let back = proj.unproject(q.u, q.v, p[2]);
        for (a, b) in back.iter().zip(p) {
            assert!((a - b).abs() < 1e-6);
        }
        assert_eq!(k.project(&Point3::new(0.0, 0.0, 0.0)), None);
    }
}
