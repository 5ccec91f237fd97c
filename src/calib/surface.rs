//! The resting surface measured from depth: at each view the surface's points (within its
//! extent, near where the calibration puts it) brought into the world frame through the
//! arm's FK and the hand-eye, a plane fitted to them ([`super::plane`]); the views must agree
//! — if they do not, the hand-eye is off, not the surface — and the plane of all their
//! inliers together gives the new `T_world_surface`.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::board::{ViewOptions, luma, observe_board};
use super::corners::GrayImage;
use super::plane::{Plane, PlaneOptions, fit_plane, least_squares};
use super::procedure::{RunError, flange_at_rest, move_to, named_views};
use super::target::AprilGrid;
use crate::camera::{Camera, RgbdFrame};
use crate::cell::Cell;
use crate::robot::Arm;

/// How the surface is measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceOptions {
    /// The plane search.
    pub plane: PlaneOptions,
    /// Every `stride`-th pixel of each row and column is used (4: 19 200 points a view).
    pub stride: usize,
    /// How far a point may be from the calibrated surface along its normal and still be
    /// considered, m: the surface can be this far off and still be found.
    pub search_height: f64,
    /// Views' planes may differ by at most this at the surface's centre, m.
    pub max_offset_disagreement: f64,
    /// And by at most this in tilt, rad.
    pub max_tilt_disagreement: f64,
}

impl Default for SurfaceOptions {
    fn default() -> Self {
        SurfaceOptions {
            plane: PlaneOptions::default(),
            stride: 4,
            search_height: 0.03,
            max_offset_disagreement: 0.001,
            max_tilt_disagreement: 0.2f64.to_radians(),
        }
    }
}

/// The surface as one view saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceView {
    /// The view's name.
    pub name: String,
    /// Its plane in the world frame, normal up.
    pub plane: Plane,
    /// Points on it.
    pub inliers: usize,
    /// Their RMS distance from it, m.
    pub rms: f64,
    /// Its height above the combined plane at the surface's centre, m.
    pub offset_from_combined: f64,
    /// Its tilt from the combined plane, rad.
    pub tilt_from_combined: f64,
}

/// A measured surface.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceRun {
    /// Each view's plane.
    pub views: Vec<SurfaceView>,
    /// The new `T_world_surface`: the calibrated pose moved onto the combined plane (its
    /// centre along the normal, its x axis projected), so the extent keeps its place.
    pub surface_pose: Isometry3<f64>,
    /// The new pose's offset from the old one along the old normal, m.
    pub height_change: f64,
    /// The angle between the old and new normals, rad.
    pub tilt_change: f64,
}

/// Why the surface could not be measured.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SurfaceError {
    /// Moving or capturing failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A view saw too little of the surface.
    #[error(
        "view {view:?}: {points} depth points near the surface (at least 1000 needed): is it in \
         view, and within {search_mm:.0} mm of where surface.toml puts it?"
    )]
    TooFewPoints {
        /// The view.
        view: String,
        /// Points found.
        points: usize,
        /// The search height, mm.
        search_mm: f64,
    },
    /// The views disagree.
    #[error(
        "the views disagree on the surface by {offset_mm:.2} mm and {tilt_deg:.3}° (at most \
         {max_mm:.1} mm, {max_deg:.2}°): the camera's pose is off — calibrate the hand-eye first"
    )]
    Disagree {
        /// The largest offset between a view and the combined plane, mm.
        offset_mm: f64,
        /// The largest tilt, degrees.
        tilt_deg: f64,
        /// The limit, mm.
        max_mm: f64,
        /// The limit, degrees.
        max_deg: f64,
    },
}

/// How far past its printed extent the board's footprint is left out of the fit, m: the paper
/// or plate it is printed on, and the depth edge around it.
const BOARD_CLEARANCE: f64 = 0.03;

/// Measures the surface from `views` (names of the cell's views; all of them when empty).
/// `grid`'s board, where a view sees it, is left out of the fit with [`BOARD_CLEARANCE`]
/// around it: it lies on the surface after a hand-eye run, and a board 3 mm thick over a
/// tenth of the table lifts the plane by half a millimetre (measured: 0.59 mm).
///
/// # Errors
/// See [`SurfaceError`].
pub fn measure_surface(
    cell: &Cell,
    arm: &dyn Arm,
    camera: &mut dyn Camera,
    grid: &AprilGrid,
    views: &[String],
    options: &SurfaceOptions,
) -> Result<SurfaceRun, SurfaceError> {
    let old = cell.config.surface_pose;
    let up = old.rotation * Vector3::z();
    let extent = cell.config.surface.extent;
    let chosen = named_views(cell, views)?;
    let mut per_view = Vec::new();
    let mut all_inliers: Vec<Point3<f64>> = Vec::new();
    for view in &chosen {
        move_to(cell, arm, &view.joints)?;
        let camera_pose = flange_at_rest(cell, arm).1 * cell.config.hand_eye;
        let frame = camera
            .capture()
            .map_err(|e| RunError::Device(format!("camera: {e}")))?;
        let k = frame.intrinsics;
        let to_surface = old.inverse();
        let on_board = board_footprint(grid, &frame);
        let mut points = Vec::new();
        for v in (0..k.height as usize).step_by(options.stride) {
            for u in (0..k.width as usize).step_by(options.stride) {
                let raw = frame.depth[v * k.width as usize + u];
                if raw == 0 {
                    continue;
                }
                let z = f64::from(raw) * k.depth_scale / 1000.0;
                let (u, v) = k.undistort_pixel(u as f64, v as f64);
                let (x, y) = k.pixel_ray(u, v);
                let in_camera = Point3::new(x * z, y * z, z);
                if on_board(&in_camera) {
                    continue;
                }
                let world = camera_pose * in_camera;
                let local = to_surface * world;
                if local.x.abs() <= extent[0] / 2.0
                    && local.y.abs() <= extent[1] / 2.0
                    && local.z.abs() <= options.search_height
                {
                    points.push(world);
                }
            }
        }
        let fit = fit_plane(&points, &options.plane).filter(|f| f.inliers.len() >= 1000);
        let Some(fit) = fit else {
            return Err(SurfaceError::TooFewPoints {
                view: view.name.clone(),
                points: points.len(),
                search_mm: options.search_height * 1000.0,
            });
        };
        all_inliers.extend(fit.inliers.iter().map(|&i| points[i]));
        per_view.push((
            view.name.clone(),
            fit.plane.facing(&up),
            fit.inliers.len(),
            fit.rms,
        ));
    }
    let combined = least_squares(all_inliers.iter())
        .expect("every view brought 1000 points")
        .facing(&up);
    let centre = Point3::from(old.translation.vector);
    let at_centre = |p: &Plane| p.distance(&centre);
    let views: Vec<SurfaceView> = per_view
        .into_iter()
        .map(|(name, plane, inliers, rms)| SurfaceView {
            offset_from_combined: at_centre(&combined) - at_centre(&plane),
            tilt_from_combined: plane.normal.angle(&combined.normal),
            name,
            plane,
            inliers,
            rms,
        })
        .collect();
    let worst_offset = views
        .iter()
        .map(|v| v.offset_from_combined.abs())
        .fold(0.0, f64::max);
    let worst_tilt = views
        .iter()
        .map(|v| v.tilt_from_combined)
        .fold(0.0, f64::max);
    if worst_offset > options.max_offset_disagreement || worst_tilt > options.max_tilt_disagreement
    {
        return Err(SurfaceError::Disagree {
            offset_mm: worst_offset * 1000.0,
            tilt_deg: worst_tilt.to_degrees(),
            max_mm: options.max_offset_disagreement * 1000.0,
            max_deg: options.max_tilt_disagreement.to_degrees(),
        });
    }
    let surface_pose = onto_plane(&old, &combined);
    Ok(SurfaceRun {
        views,
        height_change: up.dot(&(surface_pose.translation.vector - old.translation.vector)),
        tilt_change: up.angle(&combined.normal),
        surface_pose,
    })
}

/// Whether a point (camera frame) lies on `grid`'s board or within [`BOARD_CLEARANCE`] of it,
/// as `frame` sees the board; never, where it does not. Any tag of the board places it: the
/// views a hand-eye run would refuse (partial, oblique, soft) still say where it lies.
fn board_footprint(grid: &AprilGrid, frame: &RgbdFrame) -> impl Fn(&Point3<f64>) -> bool {
    let gray = luma(&frame.rgb);
    let image = GrayImage {
        pixels: &gray,
        width: frame.intrinsics.width as usize,
        height: frame.intrinsics.height as usize,
    };
    let lenient = ViewOptions {
        min_tag_fraction: 0.0,
        max_edge_width_px: f64::INFINITY,
        max_obliquity_deg: 90.0,
    };
    let target_camera = observe_board(grid, &image, &frame.intrinsics, &lenient)
        .ok()
        .map(|view| view.camera_target.inverse());
    let (lo, hi) = grid.bounds();
    move |p: &Point3<f64>| {
        target_camera.is_some_and(|to_target| {
            let q = to_target * p;
            q.x >= lo[0] - BOARD_CLEARANCE
                && q.x <= hi[0] + BOARD_CLEARANCE
                && q.y >= lo[1] - BOARD_CLEARANCE
                && q.y <= hi[1] + BOARD_CLEARANCE
        })
    }
}

/// `pose` moved onto `plane`: its origin along the plane's normal, its z axis the normal, its
/// x axis the old one projected onto the plane.
pub fn onto_plane(pose: &Isometry3<f64>, plane: &Plane) -> Isometry3<f64> {
    let n = plane.normal;
    let origin =
        pose.translation.vector - n * plane.distance(&Point3::from(pose.translation.vector));
    let old_x = pose.rotation * Vector3::x();
    let x = (old_x - n * n.dot(&old_x)).normalize();
    let y = n.cross(&x);
    let rotation = Rotation3::from_basis_unchecked(&[x, y, n]);
    Isometry3::from_parts(
        Translation3::from(origin),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_moved_onto_a_tilted_plane_keeps_its_place_and_heading() {
        let pose = Isometry3::new(Vector3::new(0.55, 0.0, 0.0), Vector3::z() * 0.3);
        let tilt: f64 = 0.01;
        let plane = Plane {
            normal: Vector3::new(tilt.sin(), 0.0, tilt.cos()),
            offset: 0.004,
        };
        let moved = onto_plane(&pose, &plane);
        assert!(
            plane
                .distance(&Point3::from(moved.translation.vector))
                .abs()
                < 1e-12
        );
        assert!(((moved.rotation * Vector3::z()) - plane.normal).norm() < 1e-12);
        // Moved along the normal only, and its heading kept.
        let shift = moved.translation.vector - pose.translation.vector;
        assert!(shift.cross(&plane.normal).norm() < 1e-12);
        let x = moved.rotation * Vector3::x();
        assert!((x.y.atan2(x.x) - 0.3).abs() < 0.01);
    }
}
