//! What the camera saw above the resting surface, as obstacles for pick-and-place: the
//! labeled objects are known, but clutter holds objects nobody labeled, and the arm must not
//! sweep through them. Every view's depth is back-projected into the world; the points above
//! the surface that the picked object does not explain are binned into voxels, and the
//! voxels seen often enough become one compound obstacle — as an occupancy map does in a
//! motion planner. Points, not voxels, are left out for the picked object, so that a
//! neighbour a centimetre away stays an obstacle.

use std::collections::HashMap;

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use parry3d::shape::SharedShape;

use crate::camera::RgbdFrame;
use crate::geometry::to_glam_pose;
use crate::perception::multiview::SurfaceBounds;
use crate::robot::Obstacle;

/// How the occupancy is built.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyOptions {
    /// Voxel edge, m. Default 2 cm.
    pub voxel: f64,
    /// A voxel is occupied when at least this many points fall in it. Default 3: lone noisy
    /// returns do not block the arm.
    pub min_points: usize,
    /// Points less than this above the surface are the surface, m. Default 1 cm.
    pub above_surface: f64,
    /// Points this far outside the surface's extent count too, m. Default 25 cm: objects
    /// that rolled off the resting area lie on the table beside it, in the arm's way.
    pub beyond_extent: f64,
    /// Every how many pixels (along each image axis) a point is taken. Default 4.
    pub pixel_step: usize,
}

impl Default for OccupancyOptions {
    fn default() -> Self {
        OccupancyOptions {
            voxel: 0.02,
            min_points: 3,
            above_surface: 0.01,
            beyond_extent: 0.25,
            pixel_step: 4,
        }
    }
}

/// What the camera saw above the surface: its points in the world frame, binned into voxels
/// on demand (after the points some object explains are left out).
#[derive(Debug, Clone, PartialEq)]
pub struct Occupancy {
    /// Voxel edge, m.
    pub voxel: f64,
    /// Points per occupied voxel.
    pub min_points: usize,
    /// The points, in the world frame.
    pub points: Vec<Point3<f64>>,
}

impl Occupancy {
    /// The points of `frames` above `surface` (inside its extent and up to
    /// `beyond_extent` outside it).
    pub fn observed(
        frames: &[&RgbdFrame],
        surface: &SurfaceBounds,
        options: &OccupancyOptions,
    ) -> Occupancy {
        let to_surface = surface.pose.inverse();
        let mut points = Vec::new();
        for frame in frames {
            let k = &frame.intrinsics;
            let to_m = k.depth_scale / 1000.0;
            let (w, h) = (k.width as usize, k.height as usize);
            for v in (0..h).step_by(options.pixel_step.max(1)) {
                for u in (0..w).step_by(options.pixel_step.max(1)) {
                    let raw = frame.depth[v * w + u];
                    if raw == 0 {
                        continue;
                    }
                    let z = f64::from(raw) * to_m;
                    let camera = Point3::new(
                        (u as f64 - k.cx) * z / k.fx,
                        (v as f64 - k.cy) * z / k.fy,
                        z,
                    );
                    let world = frame.camera_pose * camera;
                    let local = to_surface * world;
                    let inside = local.x.abs() <= surface.extent[0] / 2.0 + options.beyond_extent
                        && local.y.abs() <= surface.extent[1] / 2.0 + options.beyond_extent
                        && local.z >= options.above_surface;
                    if inside {
                        points.push(world);
                    }
                }
            }
        }
        Occupancy {
            voxel: options.voxel,
            min_points: options.min_points,
            points,
        }
    }

    /// Centres of the voxels holding at least `min_points` of the points that `explained`
    /// does not claim, in a fixed order.
    pub fn centres(&self, explained: impl Fn(&Point3<f64>) -> bool) -> Vec<Point3<f64>> {
        let mut counts: HashMap<[i64; 3], usize> = HashMap::new();
        for p in self.points.iter().filter(|p| !explained(p)) {
            let key = p.coords.map(|c| (c / self.voxel).floor() as i64);
            *counts.entry([key.x, key.y, key.z]).or_default() += 1;
        }
        let mut keys: Vec<[i64; 3]> = counts
            .into_iter()
            .filter(|(_, n)| *n >= self.min_points)
            .map(|(k, _)| k)
            .collect();
        // Hash order is not deterministic; the obstacle's parts are.
        keys.sort_unstable();
        keys.into_iter()
            .map(|k| {
                Point3::from(
                    Vector3::new(k[0] as f64, k[1] as f64, k[2] as f64).add_scalar(0.5)
                        * self.voxel,
                )
            })
            .collect()
    }

    /// The occupied voxels as one obstacle, from the points `explained` does not claim (the
    /// picked object's own surface, say); `None` when no voxel is left.
    pub fn obstacle(&self, explained: impl Fn(&Point3<f64>) -> bool) -> Option<Obstacle> {
        let centres = self.centres(explained);
        let kept: Vec<&Point3<f64>> = centres.iter().collect();
        if kept.is_empty() {
            return None;
        }
        let centroid = kept.iter().map(|c| c.coords).sum::<Vector3<f64>>() / kept.len() as f64;
        let half = (self.voxel / 2.0) as f32;
        let parts: Vec<_> = kept
            .iter()
            .map(|c| {
                let offset = Isometry3::from_parts(
                    Translation3::from(c.coords - centroid),
                    nalgebra::UnitQuaternion::identity(),
                );
                (to_glam_pose(&offset), SharedShape::cuboid(half, half, half))
            })
            .collect();
        let radius = kept
            .iter()
            .map(|c| (c.coords - centroid).norm())
            .fold(0.0, f64::max)
            + self.voxel * 0.87;
        Some(Obstacle::new(
            "observed clutter",
            Isometry3::translation(centroid.x, centroid.y, centroid.z),
            SharedShape::compound(parts),
            radius,
        ))
    }
}
