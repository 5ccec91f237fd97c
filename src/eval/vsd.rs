//! Visible Surface Discrepancy (Hodaň et al., "On Evaluation of 6D Object Pose Estimation",
//! ECCVW 2016; the BOP benchmark's definition): an error that compares only what the camera
//! can see, so that poses which look the same (symmetric, or differing in an occluded part)
//! score the same without a list of symmetries.
//!
//! The model is rendered alone at the estimate and at the truth; each rendering's visibility
//! mask is where it is not behind the test image's surface by more than δ (or the test image
//! has no depth), the estimate's also wherever the truth is visible and the estimate has a
//! surface (BOP 2019's rule). Over the union of the two masks, a pixel is wrong where only one
//! is visible or their distances from the camera differ by τ or more; the error is the wrong
//! fraction. Depths are turned into distances from the camera centre first, as BOP does.

use nalgebra::Isometry3;

use crate::camera::RgbdFrame;

use crate::config::CameraIntrinsics;
use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_ops::MeshOps;
use crate::render::{Instance, RenderError, Renderer, Roi, projected_extent, validate_intrinsics};

/// VSD's parameters, with the values this project reports (the paper's and BOP 2018's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VsdOptions {
    /// Visibility tolerance δ, m: how far behind the test surface a rendered surface may lie
    /// and still count as visible. BOP: 15 mm.
    pub delta: f64,
    /// Misalignment tolerance τ, m: distances differing by this or more are wrong. 20 mm, as
    /// the issue asks (BOP 2018's value; BOP 2019 sweeps fractions of the diameter instead).
    pub tau: f64,
    /// An estimate is correct when its error is below this θ. BOP: 0.3.
    pub threshold: f64,
}

impl Default for VsdOptions {
    fn default() -> Self {
        VsdOptions {
            delta: 0.015,
            tau: 0.020,
            threshold: 0.3,
        }
    }
}

/// Pixels added around the projected bounding boxes, so that rounding never cuts a
/// silhouette.
const ROI_MARGIN: f64 = 2.0;

/// A renderer and the scratch image VSD needs, kept between calls (one per thread).
#[derive(Debug, Default)]
pub struct VsdWorkspace {
    renderer: Renderer,
    /// The truth's rendered depth inside the region of interest, row-major.
    truth: Vec<f32>,
}

impl VsdWorkspace {
    /// VSD error in [0, 1] of `estimate` against `truth` (both `T_camera_model`) on `frame`'s
    /// depth; 1 when neither pose shows any pixel of the model. Renders only a region around
    /// the two poses' projected bounding boxes.
    ///
    /// # Errors
    /// The frame's intrinsics or a pose cannot be rendered.
    pub fn error(
        &mut self,
        frame: &RgbdFrame,
        mesh: &Mesh,
        estimate: &Isometry3<f64>,
        truth: &Isometry3<f64>,
        options: &VsdOptions,
    ) -> Result<f64, RenderError> {
        let k = frame.intrinsics;
        validate_intrinsics(&k)?;
        let Some(roi) = region_of_interest(&k, mesh, &[*estimate, *truth]) else {
            return Ok(1.0);
        };
        let (w, h) = ((roi.x1 - roi.x0) as usize, (roi.y1 - roi.y0) as usize);
        let at =
            |x: usize, y: usize| (roi.y0 as usize + y) * k.width as usize + roi.x0 as usize + x;

        self.renderer
            .render_depth(&k, &[Instance::new(mesh, *truth, 1)], Some(roi))?;
        self.truth.clear();
        let depth = self.renderer.depth();
        self.truth
            .extend((0..h).flat_map(|y| (0..w).map(move |x| depth[at(x, y)])));
        self.renderer
            .render_depth(&k, &[Instance::new(mesh, *estimate, 1)], Some(roi))?;
        let depth_est = self.renderer.depth();

        let delta = options.delta as f32;
        let tau = options.tau as f32;
        let (mut union, mut inter, mut wrong) = (0u64, 0u64, 0u64);
        for y in 0..h {
            let py = roi.y0 + y as u32;
            let ry = (py as f64 - k.cy) / k.fy;
            for x in 0..w {
                let px = roi.x0 + x as u32;
                let rx = (px as f64 - k.cx) / k.fx;
                // Depth along the axis to distance from the camera centre.
                let scale = (1.0 + rx * rx + ry * ry).sqrt() as f32;
                let test = frame.depth_m(px, py).unwrap_or(0.0) as f32 * scale;
                let gt = self.truth[y * w + x] * scale;
                let est = depth_est[at(x, y)] * scale;
                let visible = |d: f32| d > 0.0 && (test == 0.0 || d - test <= delta);
                let visible_gt = visible(gt);
                let visible_est = visible(est) || (visible_gt && est > 0.0);
                match (visible_gt, visible_est) {
                    (true, true) => {
                        union += 1;
                        inter += 1;
                        if (gt - est).abs() >= tau {
                            wrong += 1;
                        }
                    }
                    (true, false) | (false, true) => union += 1,
                    (false, false) => {}
                }
            }
        }
        Ok(if union == 0 {
            1.0
        } else {
            (wrong + union - inter) as f64 / union as f64
        })
    }
}

/// Pixels covering the projections of the mesh's bounding box under every pose, with a
/// margin, clamped to the image; the whole image when a box reaches behind the camera (its
/// projection is unbounded); `None` when every projection lies outside the image.
fn region_of_interest(k: &CameraIntrinsics, mesh: &Mesh, poses: &[Isometry3<f64>]) -> Option<Roi> {
    mesh.bounds()?;
    let Some(e) = projected_extent(k, mesh, poses) else {
        return Some(Roi::full(k.width, k.height));
    };
    let clamp = |v: f64, hi: u32| v.clamp(0.0, f64::from(hi)) as u32;
    Roi {
        x0: clamp((e.u0 - ROI_MARGIN).floor(), k.width),
        y0: clamp((e.v0 - ROI_MARGIN).floor(), k.height),
        x1: clamp((e.u1 + ROI_MARGIN).ceil(), k.width),
        y1: clamp((e.v1 + ROI_MARGIN).ceil(), k.height),
    }
    .clamped(k.width, k.height)
}
