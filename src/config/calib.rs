//! Calibration results: camera intrinsics and rigid transforms (hand-eye, resting surface).

use std::path::Path;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use super::error::{Checker, ConfigError, read_toml};
use crate::geometry::isometry_from_xyz_quat;

/// Lens distortion, OpenCV "plumb bob" order `[k1, k2, p1, p2, k3]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Distortion {
    /// Radial and tangential coefficients `[k1, k2, p1, p2, k3]`.
    pub coefficients: [f64; 5],
}

impl Distortion {
    /// No distortion: the images are rectified.
    pub fn is_none(&self) -> bool {
        self.coefficients.iter().all(|&c| c == 0.0)
    }

    /// Where the lens puts normalised image coordinates `(x, y)` (z = 1): OpenCV's plumb bob.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.coefficients;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The normalised coordinates the lens moved to `(xd, yd)`: [`Self::distort`] inverted by
    /// fixed-point iteration, as OpenCV's `undistortPoints` does (a camera's lens moves a point
    /// by a few percent, where it converges to 1e-12 in under 20 steps).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (dx, dy) = self.distort(x, y);
            let (ex, ey) = (dx - xd, dy - yd);
            if ex.hypot(ey) < 1e-14 {
                break;
            }
            (x, y) = (x - ex, y - ey);
        }
        (x, y)
    }
}

/// Pinhole camera intrinsics and depth encoding, as in `calib/<cell>/camera.toml`.
///
/// The one intrinsics type: calibration, frames, the renderer and every estimator use it, with
/// one pixel convention (OpenCV's, see [`CameraIntrinsics::pixel_ray`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Depth encoding, BOP convention: depth in mm = stored value × `depth_scale`.
    pub depth_scale: f64,
    /// Lens distortion (plumb bob).
    #[serde(default)]
    pub distortion: Distortion,
}

impl CameraIntrinsics {
    /// Where a rectified image of this camera would show what pixel `(u, v)` of its raw
    /// image shows: the pixel undistorted (itself when the camera has no distortion).
    pub fn undistort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        if self.distortion.is_none() {
            return (u, v);
        }
        let (x, y) = self
            .distortion
            .undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        (self.fx * x + self.cx, self.fy * y + self.cy)
    }

    /// An undistorted camera of `width × height` px with focal lengths `[fx, fy]` and principal
    /// point `[cx, cy]` (px), depth stored in millimetres (`depth_scale` 1).
    #[must_use]
    pub fn pinhole(width: u32, height: u32, focal: [f64; 2], centre: [f64; 2]) -> Self {
        Self {
            width,
            height,
            fx: focal[0],
            fy: focal[1],
            cx: centre[0],
            cy: centre[1],
            depth_scale: 1.0,
            distortion: Distortion::default(),
        }
    }

    /// Checks every value, naming the first bad one.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let c = Checker { path };
        if self.width == 0 || self.width > 16384 {
            return Err(ConfigError::invalid(
                path,
                "width",
                self.width,
                "must be in 1..=16384",
            ));
        }
        if self.height == 0 || self.height > 16384 {
            return Err(ConfigError::invalid(
                path,
                "height",
                self.height,
                "must be in 1..=16384",
            ));
        }
        c.positive("fx", self.fx)?;
        c.positive("fy", self.fy)?;
        c.finite("cx", self.cx)?;
        c.finite("cy", self.cy)?;
        if !(0.0..=self.width as f64).contains(&self.cx) {
            return Err(ConfigError::invalid(
                path,
                "cx",
                self.cx,
                "must lie inside the image (0..=width)",
            ));
        }
        if !(0.0..=self.height as f64).contains(&self.cy) {
            return Err(ConfigError::invalid(
                path,
                "cy",
                self.cy,
                "must lie inside the image (0..=height)",
            ));
        }
        c.positive("depth_scale", self.depth_scale)?;
        c.finite_all("distortion.coefficients", &self.distortion.coefficients)?;
        Ok(())
    }

    /// Normalised image coordinates `(x/z, y/z)` of the ray through pixel `(u, v)`.
    ///
    /// Convention (OpenCV, BOP): pixel `(u, v)` has its centre at integer coordinates, so a
    /// point projects to `u = fx·x/z + cx`, and `cx = (width − 1)/2` is the image centre.
    pub fn pixel_ray(&self, u: f64, v: f64) -> (f64, f64) {
        ((u - self.cx) / self.fx, (v - self.cy) / self.fy)
    }

    /// The pixel `(u, v)` a camera-frame point projects to (the convention of
    /// [`CameraIntrinsics::pixel_ray`], whose inverse it is); `None` behind the camera.
    pub fn project(&self, p: &nalgebra::Point3<f64>) -> Option<(f64, f64)> {
        (p.z > 0.0).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The 3×3 camera matrix K, row-major.
    pub fn k_matrix(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }
}

/// Reads and validates `camera.toml`.
pub fn load_camera(path: &Path) -> Result<CameraIntrinsics, ConfigError> {
    let cam: CameraIntrinsics = read_toml(path)?;
    cam.validate(path)?;
    Ok(cam)
}

/// A rigid transform stored as translation (m) + unit quaternion `[w, x, y, z]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseFile {
    /// Translation in metres.
    pub translation: [f64; 3],
    /// Rotation as a quaternion `[w, x, y, z]`; must have unit norm (±1e-3).
    pub rotation_wxyz: [f64; 4],
    /// How the pose was measured (`physcell calib` writes it: date, views, residuals);
    /// read back for people and tools, never used to compute.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<toml::Table>,
}

impl PoseFile {
    /// Converts to an isometry after validating.
    pub fn to_isometry(&self, path: &Path) -> Result<Isometry3<f64>, ConfigError> {
        let c = Checker { path };
        c.finite_all("translation", &self.translation)?;
        c.finite_all("rotation_wxyz", &self.rotation_wxyz)?;
        let norm = self.rotation_wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(ConfigError::invalid(
                path,
                "rotation_wxyz",
                format!("{:?}", self.rotation_wxyz),
                format!("must be a unit quaternion (norm is {norm:.6})"),
            ));
        }
        isometry_from_xyz_quat(self.translation, self.rotation_wxyz).ok_or_else(|| {
            ConfigError::invalid(
                path,
                "rotation_wxyz",
                format!("{:?}", self.rotation_wxyz),
                "not a rotation",
            )
        })
    }
}

/// Reads a pose file (`hand_eye.toml`, `surface.toml`) and returns the transform.
pub fn load_pose_file(path: &Path) -> Result<Isometry3<f64>, ConfigError> {
    let pose: PoseFile = read_toml(path)?;
    pose.to_isometry(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistorting_inverts_the_plumb_bob_model_across_the_image() {
        // A RealSense D435's colour lens, roughly.
        let lens = Distortion {
            coefficients: [0.13, -0.26, 0.0012, -0.0007, 0.1],
        };
        for i in 0..=10 {
            for j in 0..=10 {
                // Normalised coordinates of a 640 × 480 image at f = 615 px, corners included.
                let (x, y) = (-0.52 + 0.104 * i as f64, -0.39 + 0.078 * j as f64);
                let (xd, yd) = lens.distort(x, y);
                let (xu, yu) = lens.undistort(xd, yd);
                assert!((xu - x).hypot(yu - y) < 1e-12, "({x}, {y}) -> ({xu}, {yu})");
            }
        }
        // At the image corner the lens moves a point by pixels, not a rounding error.
        let (xd, yd) = lens.distort(-0.52, -0.39);
        assert!((xd + 0.52).hypot(yd + 0.39) * 615.0 > 5.0);
        assert!(Distortion::default().is_none() && !lens.is_none());
    }
}
