//! The board in one colour image: its tags found, their corners refined, the board's pose by
//! planar PnP, and the views a calibration must not use refused with why — blurred, partial,
//! too oblique, or (with depth) a board whose printed size is not the target file's.

use nalgebra::{Isometry3, Point2, Vector3};

use super::corners::{GrayImage, RefinedTag, refine_tag};
use super::pnp::{Correspondence, Intrinsics, PnpError, planar_pose, project};
use super::tags::detect_tags;
use super::target::AprilGrid;
use crate::config::CameraIntrinsics;

/// When a view is good enough to calibrate from. The defaults keep every view of the tests'
/// range (boards tilted 30–70° at 0.3–0.9 m) and refuse what would bias a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewOptions {
    /// The fewest of the board's tags that must be seen, as a fraction (0.5: half the board).
    pub min_tag_fraction: f64,
    /// The widest median edge (contrast over steepest gradient), pixels: a sharp print edge
    /// is 1–1.5 px; motion or focus blur widens it and biases corners towards the dark side.
    pub max_edge_width_px: f64,
    /// The largest angle between the board's normal and the line of sight to its centre,
    /// degrees: past it the corners' foreshortening makes them unreliable.
    pub max_obliquity_deg: f64,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            min_tag_fraction: 0.5,
            max_edge_width_px: 3.0,
            max_obliquity_deg: 75.0,
        }
    }
}

/// Why a view is not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ViewRejected {
    /// None of the board's tags is in the image.
    #[error("no tag of the board (ids {first}–{last}) in the image{}", other_tags_note(*.other_tags))]
    NoBoard {
        /// The board's first id.
        first: usize,
        /// Its last id.
        last: usize,
        /// Tags of other ids that were seen.
        other_tags: usize,
    },
    /// The edges are too soft.
    #[error(
        "blurred: the tags' edges are {edge_width_px:.1} px wide (at most {max_px:.1}); hold \
         the camera still or refocus"
    )]
    Blurred {
        /// The median edge width.
        edge_width_px: f64,
        /// The limit.
        max_px: f64,
    },
    /// Too little of the board is seen.
    #[error(
        "partial: {seen} of the board's {total} tags seen (at least {needed}); {outside} lie \
         outside the image"
    )]
    Partial {
        /// Tags seen.
        seen: usize,
        /// Tags on the board.
        total: usize,
        /// The fewest accepted.
        needed: usize,
        /// Tags whose corners project outside the image.
        outside: usize,
    },
    /// The board is seen too edge-on.
    #[error(
        "too oblique: the board is seen {angle_deg:.0}° from its normal (at most {max_deg:.0}°)"
    )]
    TooOblique {
        /// The angle.
        angle_deg: f64,
        /// The limit.
        max_deg: f64,
    },
    /// The pose could not be computed.
    #[error("the board's pose: {0}")]
    Pose(#[from] PnpError),
}

fn other_tags_note(n: usize) -> String {
    if n == 0 {
        String::new()
    } else {
        format!(" ({n} tags of other ids were: is the target file the board's?)")
    }
}

/// The board as one image shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardView {
    /// The tags used, refined.
    pub tags: Vec<RefinedTag>,
    /// Their corners: target point ↔ pixel.
    pub correspondences: Vec<Correspondence>,
    /// `T_camera_target` by PnP over every corner.
    pub camera_target: Isometry3<f64>,
    /// The corners' RMS reprojection error at that pose, pixels.
    pub rms_px: f64,
    /// The angle between the board's normal and the line of sight to its centre, degrees.
    pub obliquity_deg: f64,
    /// The median edge width, pixels.
    pub edge_width_px: f64,
}

/// Finds the board of `grid` in `image`, taken by `camera`, and checks the view. The corners
/// are found in the image as it is and then undistorted by the camera's lens model: the
/// correspondences, the pose and everything after are in the rectified pinhole camera.
/// (Each side's edge is fitted as a straight line in the raw image; over a tag a few
/// centimetres across a lens bends it by a small fraction of a pixel.)
///
/// # Errors
/// See [`ViewRejected`].
pub fn observe_board(
    grid: &AprilGrid,
    image: &GrayImage<'_>,
    camera: &CameraIntrinsics,
    options: &ViewOptions,
) -> Result<BoardView, ViewRejected> {
    let k = &Intrinsics::from(camera);
    let detections = detect_tags(image.pixels, image.width, image.height);
    let ids = grid.ids();
    let other_tags = detections.iter().filter(|d| !ids.contains(&d.id)).count();
    let mut tags: Vec<RefinedTag> = detections
        .iter()
        .filter(|d| ids.contains(&d.id))
        .filter_map(|d| refine_tag(image, d))
        .collect();
    tags.sort_by_key(|t| t.id);
    // The same id twice is a reflection or a second board: neither is this target.
    tags.dedup_by_key(|t| t.id);
    if tags.is_empty() {
        return Err(ViewRejected::NoBoard {
            first: ids.start,
            last: ids.end - 1,
            other_tags,
        });
    }
    let mut widths: Vec<f64> = tags.iter().map(|t| t.edge_width).collect();
    widths.sort_by(f64::total_cmp);
    let edge_width_px = widths[widths.len() / 2];
    if edge_width_px > options.max_edge_width_px {
        return Err(ViewRejected::Blurred {
            edge_width_px,
            max_px: options.max_edge_width_px,
        });
    }
    let correspondences: Vec<Correspondence> = tags
        .iter()
        .flat_map(|t| {
            let corners = grid.corners(t.id).expect("the board's own id");
            (0..4).map(move |c| {
                let (u, v) = camera.undistort_pixel(t.corners[c][0], t.corners[c][1]);
                Correspondence {
                    target: corners[c],
                    image: Point2::new(u, v),
                }
            })
        })
        .collect();
    let solution = planar_pose(k, &correspondences)?;
    let pose = solution.target_in_camera;
    let total = grid.tag_count();
    let needed = (options.min_tag_fraction * total as f64).ceil() as usize;
    if tags.len() < needed {
        let inside = |p: &Point2<f64>| {
            p.x >= 0.0
                && p.y >= 0.0
                && p.x <= (image.width - 1) as f64
                && p.y <= (image.height - 1) as f64
        };
        let outside = ids
            .filter(|&id| {
                let corners = grid.corners(id).expect("the board's own id");
                !corners
                    .iter()
                    .all(|c| project(k, &(pose * c)).is_some_and(|p| inside(&p)))
            })
            .count();
        return Err(ViewRejected::Partial {
            seen: tags.len(),
            total,
            needed,
            outside,
        });
    }
    let centre = pose * grid.centre();
    let normal = pose.rotation * Vector3::z();
    let cos = normal.dot(&(-centre.coords)).abs() / centre.coords.norm();
    let obliquity_deg = cos.clamp(-1.0, 1.0).acos().to_degrees();
    if obliquity_deg > options.max_obliquity_deg {
        return Err(ViewRejected::TooOblique {
            angle_deg: obliquity_deg,
            max_deg: options.max_obliquity_deg,
        });
    }
    Ok(BoardView {
        tags,
        correspondences,
        camera_target: pose,
        rms_px: solution.rms_px,
        obliquity_deg,
        edge_width_px,
    })
}

/// How the board's distance by depth compares with its distance by PnP: the median over the
/// corners of depth-measured z over PnP-predicted z; `None` without depth at enough corners.
/// A board printed at another scale than the target file says fits PnP just as well — only
/// the distance is off, by exactly the scale — so this ratio is how a wrong `tag_size_m`
/// shows: 1.0 for the right file.
pub fn depth_scale_ratio(
    view: &BoardView,
    depth_at: impl Fn(f64, f64) -> Option<f64>,
) -> Option<f64> {
    let mut ratios: Vec<f64> = view
        .correspondences
        .iter()
        .filter_map(|c| {
            let z = (view.camera_target * c.target).z;
            depth_at(c.image.x, c.image.y).map(|d| d / z)
        })
        .collect();
    if ratios.len() < 8 {
        return None;
    }
    ratios.sort_by(f64::total_cmp);
    Some(ratios[ratios.len() / 2])
}

/// Grey levels of an RGB8 image (Rec. 601 luma, as AprilTag's own tools convert).
pub fn luma(rgb: &[u8]) -> Vec<u8> {
    rgb.chunks_exact(3)
        .map(|p| {
            let y = 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]);
            y.round() as u8
        })
        .collect()
}
