//! Pinhole intrinsics and depth back-projection: pixels of a detection mask → points of the
//! segment in the camera frame (x right, y down, z forward; metres).

use nalgebra::{Point2, Point3};
use thiserror::Error;

use super::cloud::PointCloud;

/// Pinhole camera intrinsics.
///
/// Pixel convention: pixel `(i, j)` is column `i`, row `j`, and covers `[i, i+1) × [j, j+1)`
/// in image coordinates, so its centre is `(i + 0.5, j + 0.5)`; a camera-frame point projects
/// to `u = fx·x/z + cx`, `v = fy·y/z + cy`. Depth images are row-major (`j * width + i`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeIntrinsics {
    /// Focal length in pixels along x.
    pub fx: f64,
    /// Focal length in pixels along y.
    pub fy: f64,
    /// Principal point, x (pixels, same convention as `u`).
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
}

/// Why [`back_project`] failed.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum BackProjectError {
    /// Focal lengths must be finite and positive, the principal point finite, the size non-zero.
    #[error("invalid intrinsics: {what}")]
    InvalidIntrinsics {
        /// Which field is wrong.
        what: &'static str,
    },
    /// The depth image does not have `width × height` pixels.
    #[error("depth image has {got} pixels, intrinsics say {expected}")]
    DepthSize {
        /// `width × height`.
        expected: usize,
        /// Pixels given.
        got: usize,
    },
    /// The mask does not have `width × height` pixels.
    #[error("mask has {got} pixels, intrinsics say {expected}")]
    MaskSize {
        /// `width × height`.
        expected: usize,
        /// Pixels given.
        got: usize,
    },
}

impl PinholeIntrinsics {
    /// Checks the fields; see [`BackProjectError::InvalidIntrinsics`].
    ///
    /// # Errors
    /// [`BackProjectError::InvalidIntrinsics`].
    pub fn validate(&self) -> Result<(), BackProjectError> {
        let bad = |what| Err(BackProjectError::InvalidIntrinsics { what });
        if !(self.fx.is_finite() && self.fx > 0.0) {
            return bad("fx must be finite and > 0");
        }
        if !(self.fy.is_finite() && self.fy > 0.0) {
            return bad("fy must be finite and > 0");
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return bad("cx, cy must be finite");
        }
        if self.width == 0 || self.height == 0 {
            return bad("width and height must be > 0");
        }
        Ok(())
    }

    /// Image coordinates `(u, v)` of a camera-frame point, or `None` behind the camera
    /// (`z <= 0`). The result may lie outside the image.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        (p.z > 0.0)
            .then(|| Point2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The camera-frame point seen at the centre of pixel `(i, j)` with depth `z` (along the
    /// optical axis, not along the ray).
    pub fn back_project_pixel(&self, i: usize, j: usize, z: f64) -> Point3<f64> {
        let u = i as f64 + 0.5;
        let v = j as f64 + 0.5;
        Point3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }
}

/// Back-projects every valid depth pixel (inside `mask`, when given) to a camera-frame point.
///
/// `depth` is in metres along the optical axis, row-major; `0`, negative and non-finite values
/// mean "no measurement" and are skipped. Points come out in row-major pixel order.
///
/// # Errors
/// See [`BackProjectError`].
pub fn back_project(
    depth: &[f32],
    intrinsics: &PinholeIntrinsics,
    mask: Option<&[bool]>,
) -> Result<PointCloud, BackProjectError> {
    intrinsics.validate()?;
    let expected = intrinsics.width * intrinsics.height;
    if depth.len() != expected {
        return Err(BackProjectError::DepthSize {
            expected,
            got: depth.len(),
        });
    }
    if let Some(m) = mask
        && m.len() != expected
    {
        return Err(BackProjectError::MaskSize {
            expected,
            got: m.len(),
        });
    }
    let mut points = Vec::new();
    for j in 0..intrinsics.height {
        for i in 0..intrinsics.width {
            let k = j * intrinsics.width + i;
            if mask.is_some_and(|m| !m[k]) {
                continue;
            }
            let z = depth[k];
            if z.is_finite() && z > 0.0 {
                points.push(intrinsics.back_project_pixel(i, j, f64::from(z)));
            }
        }
    }
    Ok(PointCloud::new(points))
}
