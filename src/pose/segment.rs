//! Segments: the 3D points of one detection in an RGB-D frame (paper Alg. 2, line 2), ready
//! for congruent-set matching — back-projected, the resting surface removed, downsampled,
//! with normals facing the camera and stray returns dropped.
//!
//! A box detection keeps the points of whatever else lies in the box (other objects): that
//! contamination is what the paper's scene search corrects, so it is not filtered here.

use nalgebra::Point3;
use thiserror::Error;

use super::cloud::{CloudError, PointCloud};
use super::plane::{Plane, PlaneFitError};
use super::surface::{SurfaceMode, SurfaceOptions, find_surface};
use crate::camera::RgbdFrame;
use crate::detect::Detection;

/// Options of [`extract_segment`].
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentOptions {
    /// The resting surface in the camera frame, when the caller knows it (a calibration, see
    /// [`super::surface::surface_plane`], or [`find_surface`] run once for a frame's detections); otherwise
    /// it is found by [`find_surface`] off this detection's pixels with `fit`.
    pub surface: Option<Plane>,
    /// Points closer to the surface than this, or behind it, are removed, m. Default 5 mm.
    pub surface_distance: f64,
    /// How the surface is found when `surface` is `None`.
    pub fit: SurfaceOptions,
    /// Voxel size of the downsampling, m. Default 2.5 mm (half the matcher's δ).
    pub voxel_size: f64,
    /// Neighbours of the normal estimate. Default 20.
    pub normal_neighbours: usize,
    /// Neighbours and standard-deviation ratio of the statistical outlier removal. Default
    /// 16 and 2.0.
    pub outlier_neighbours: usize,
    /// See `outlier_neighbours`.
    pub outlier_std_ratio: f64,
}

impl Default for SegmentOptions {
    fn default() -> Self {
        SegmentOptions {
            surface: None,
            surface_distance: 0.005,
            fit: SurfaceOptions::default(),
            voxel_size: 0.0025,
            normal_neighbours: 20,
            outlier_neighbours: 16,
            outlier_std_ratio: 2.0,
        }
    }
}

/// A detection's points.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Points (camera frame, metres) with unit normals facing the camera.
    pub cloud: PointCloud,
    /// Pixels of the detection with a depth return.
    pub pixels: usize,
    /// The surface plane removed (camera frame), if any.
    pub surface: Option<Plane>,
}

/// Why a segment could not be extracted.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SegmentError {
    /// The mask is not the frame's size.
    #[error("mask has {found} pixels, the frame {expected}")]
    MaskSize {
        /// Frame pixels.
        expected: usize,
        /// Mask pixels.
        found: usize,
    },
    /// The box is empty or leaves the frame.
    #[error("box {0:?} is empty or outside the {1}×{2} frame")]
    BadBox([u32; 4], u32, u32),
    /// Too few points survived.
    #[error("only {found} points left after {stage} (at least {needed} needed)")]
    TooFewPoints {
        /// Where they ran out.
        stage: &'static str,
        /// Points left.
        found: usize,
        /// Points needed.
        needed: usize,
    },
    /// A cloud operation refused its input.
    #[error(transparent)]
    Cloud(#[from] CloudError),
    /// The plane fit failed.
    #[error(transparent)]
    Plane(#[from] PlaneFitError),
}

/// Fewest points a segment may have at each stage (the matcher needs 30 after sampling).
const MIN_POINTS: usize = 30;

/// Extracts the segment of `detection` from `frame`.
///
/// # Errors
/// See [`SegmentError`].
pub fn extract_segment(
    frame: &RgbdFrame,
    detection: &Detection,
    options: &SegmentOptions,
) -> Result<Segment, SegmentError> {
    let k = &frame.intrinsics;
    let (w, h) = (k.width, k.height);
    let inside: Box<dyn Fn(u32, u32) -> bool + '_> = match detection {
        Detection::Mask(mask) => {
            if mask.len() != (w * h) as usize {
                return Err(SegmentError::MaskSize {
                    expected: (w * h) as usize,
                    found: mask.len(),
                });
            }
            Box::new(move |x, y| mask[(y * w + x) as usize])
        }
        Detection::Box(b) => {
            let [x0, y0, bw, bh] = *b;
            if bw == 0 || bh == 0 || x0.saturating_add(bw) > w || y0.saturating_add(bh) > h {
                return Err(SegmentError::BadBox(*b, w, h));
            }
            Box::new(move |x, y| x >= x0 && x < x0 + bw && y >= y0 && y < y0 + bh)
        }
    };
    let mut points = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if !inside(x, y) {
                continue;
            }
            if let Some(z) = frame.depth_m(x, y) {
                let (xn, yn) = k.pixel_ray(x as f64, y as f64);
                points.push(Point3::new(xn * z, yn * z, z));
            }
        }
    }
    let pixels = points.len();
    enough("back-projection", pixels)?;
    let mut cloud = PointCloud::new(points);
    let surface = match &options.surface {
        Some(plane) => Some(*plane),
        None => find_surface(frame, &[detection], &SurfaceMode::Auto, &options.fit).plane,
    };
    if let Some(plane) = &surface {
        let keep: Vec<usize> = (0..cloud.len())
            .filter(|&i| off_surface(plane, &cloud.points[i], options.surface_distance))
            .collect();
        if keep_mask_whole(detection, keep.len(), cloud.len()) {
            tracing::debug!(
                "surface would remove {} of the mask's {} points: kept whole",
                cloud.len() - keep.len(),
                cloud.len()
            );
        } else {
            cloud = cloud.select(&keep);
        }
        enough("surface removal", cloud.len())?;
    }
    let mut cloud = cloud.voxel_downsample(options.voxel_size)?;
    enough("downsampling", cloud.len())?;
    cloud.estimate_normals(options.normal_neighbours, &Point3::origin())?;
    let cloud = cloud
        .remove_statistical_outliers(options.outlier_neighbours, options.outlier_std_ratio)?
        .cloud;
    enough("outlier removal", cloud.len())?;
    Ok(Segment {
        cloud,
        pixels,
        surface,
    })
}

/// The resting surface estimated from the depth alone, for a frame whose detections are not
/// known: [`find_surface`] with no detections and `options.fit`.
pub fn frame_surface_plane(frame: &RgbdFrame, options: &SegmentOptions) -> Option<Plane> {
    find_surface(frame, &[], &SurfaceMode::Auto, &options.fit).plane
}

/// Whether `p` lies farther than `distance` from `plane` on the camera's side (the plane's
/// positive side, see [`Plane`]).
pub fn off_surface(plane: &Plane, p: &Point3<f64>, distance: f64) -> bool {
    plane.signed_distance(p) > distance
}

/// A mask says its pixels are the object's: when the surface would take more than half of
/// them, the surface is wrong there (coplanar neighbours, a flat object), so none are taken.
/// A box holds whatever lies in it, the surface included, so its points are always taken.
pub fn keep_mask_whole(detection: &Detection, kept: usize, total: usize) -> bool {
    matches!(detection, Detection::Mask(_)) && 2 * kept < total
}

fn enough(stage: &'static str, found: usize) -> Result<(), SegmentError> {
    if found < MIN_POINTS {
        return Err(SegmentError::TooFewPoints {
            stage,
            found,
            needed: MIN_POINTS,
        });
    }
    Ok(())
}
