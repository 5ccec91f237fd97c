//! What the scene search is given: the observed depth, the gravity frame and resting surface,
//! and for each detected instance its model, physical body, segment, observed pixels and pose
//! hypotheses.

use nalgebra::{Isometry3, Point3, Rotation3, Unit, Vector3};

use crate::camera::RgbdFrame;
use crate::config::CameraIntrinsics;
use crate::detect::Detection;
use crate::geometry::Mesh;
use crate::objects::ObjectId;
use crate::physics::{PhysicsBody, Support};
use crate::pose::hypotheses::PoseModel;
use crate::pose::plane::Plane;
use crate::pose::segment::{keep_mask_whole, off_surface};
use crate::pose::surface::FrameSurface;
use crate::render::Roi;

/// The observed image and the world the search simulates in.
#[derive(Debug, Clone)]
pub struct Observation {
    /// Pinhole intrinsics of the depth image.
    pub intrinsics: CameraIntrinsics,
    /// Observed depth, m, row-major; 0 where there is no return.
    pub depth: Vec<f32>,
    /// `T_world_camera` of a frame whose −z is gravity (see [`gravity_frame`]).
    pub world_from_camera: Isometry3<f64>,
    /// Fixed supports in that world frame: what objects rest on.
    pub supports: Vec<Support>,
}

impl Observation {
    /// The observation of `frame` with the resting surface `surface` (camera frame): gravity
    /// along the surface normal, away from the camera, and a 4 m × 4 m table slab under it.
    /// Without a surface the world frame is the camera's and nothing supports the objects
    /// (the search must then run without physics).
    pub fn new(frame: &RgbdFrame, surface: Option<&Plane>) -> Self {
        let k = &frame.intrinsics;
        let scale = (k.depth_scale / 1000.0) as f32;
        let (world_from_camera, supports) = match surface {
            Some(plane) => (
                gravity_frame(plane),
                vec![Support::Table {
                    pose: Isometry3::identity(),
                    extent: [4.0, 4.0],
                    thickness: 0.05,
                }],
            ),
            None => (Isometry3::identity(), Vec::new()),
        };
        Observation {
            intrinsics: *k,
            depth: frame.depth.iter().map(|&d| d as f32 * scale).collect(),
            world_from_camera,
            supports,
        }
    }
}

impl Observation {
    /// The observation of `frame` with its found or calibrated `surface`: gravity along the
    /// support's normal, the support a 4 m × 4 m slab (unless calibrated colliders stand for
    /// it) and the fitted walls or calibrated supports as static colliders. Without a support
    /// the world frame's z is against `surface.gravity` through the camera, with nothing to
    /// rest on (the search must then run without physics).
    pub fn from_surface(frame: &RgbdFrame, surface: &FrameSurface) -> Self {
        let mut observation = Observation::new(frame, surface.plane.as_ref());
        if surface.plane.is_none() {
            let level = Plane {
                normal: -surface.gravity,
                offset: 0.0,
            };
            observation.world_from_camera = gravity_frame(&level);
            return observation;
        }
        if !surface.colliders.is_empty() {
            let calibrated = surface.source == crate::pose::surface::SurfaceSource::Calibrated;
            if calibrated {
                observation.supports.clear();
            }
            let world_from_camera = observation.world_from_camera;
            observation
                .supports
                .extend(surface.colliders.iter().map(|(pose, size)| Support::Block {
                    pose: world_from_camera * pose,
                    size: *size,
                }));
        }
        observation
    }
}

/// `T_world_camera` for a world frame on `surface` (camera frame): origin at the foot of the
/// camera on the plane, z along the plane normal towards the camera, so that gravity (world
/// −z) points into the surface. The rotation about z is arbitrary but fixed (x follows the
/// camera's x as closely as the plane allows), so the same plane gives the same frame.
pub fn gravity_frame(surface: &Plane) -> Isometry3<f64> {
    // `Plane` keeps the camera on its positive side: the normal faces the camera.
    let z = surface.normal;
    let reference = if z.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let x = Unit::new_normalize(reference - z.into_inner() * z.dot(&reference));
    let y = z.cross(&x);
    let rotation = Rotation3::from_basis_unchecked(&[x.into_inner(), y, z.into_inner()]);
    let origin = Point3::from(-surface.offset * z.into_inner());
    let camera_from_world = Isometry3::from_parts(origin.coords.into(), rotation.into());
    camera_from_world.inverse()
}

/// One detected instance to place. Several instances of one object are several of these.
pub struct SearchObject<'a> {
    /// Which object.
    pub object_id: ObjectId,
    /// Render mesh (model frame).
    pub mesh: &'a Mesh,
    /// Matching model: its closest-point grid serves ICP and "points explained".
    pub model: &'a PoseModel,
    /// Physical body for the settle.
    pub body: &'a PhysicsBody,
    /// Segment points (camera frame) that ICP aligns the model to.
    pub segment: Vec<Point3<f64>>,
    /// Row-major indices of the detection's pixels that lie off the resting surface: the
    /// object's observed pixels in the render score.
    pub pixels: Vec<u32>,
    /// The detection's pixel box: part of the score's region of interest.
    pub roi: Roi,
    /// Pose hypotheses `T_camera_model`, best LCP first, with their LCP.
    pub hypotheses: Vec<(Isometry3<f64>, f64)>,
}

/// The detection's pixels with a depth return more than `surface_distance` off `surface` (all
/// returns when there is no surface), and the detection's box. `None` for a box outside the
/// frame, a mask of the wrong size or a detection without pixels.
pub fn observed_pixels(
    frame: &RgbdFrame,
    detection: &Detection,
    surface: Option<&Plane>,
    surface_distance: f64,
) -> Option<(Vec<u32>, Roi)> {
    let k = &frame.intrinsics;
    let (w, h) = (k.width, k.height);
    let [x0, y0, x1, y1] = detection.pixel_bounds(w, h)?;
    let inside = |x: u32, y: u32| match detection {
        Detection::Box(_) => true,
        Detection::Mask(mask) => mask[(y * w + x) as usize],
    };
    let (mut returns, mut pixels) = (Vec::new(), Vec::new());
    for y in y0..y1 {
        for x in x0..x1 {
            if !inside(x, y) {
                continue;
            }
            let Some(z) = frame.depth_m(x, y) else {
                continue;
            };
            returns.push(y * w + x);
            let off = surface.is_none_or(|plane| {
                let (xn, yn) = k.pixel_ray(x as f64, y as f64);
                off_surface(plane, &Point3::new(xn * z, yn * z, z), surface_distance)
            });
            if off {
                pixels.push(y * w + x);
            }
        }
    }
    if keep_mask_whole(detection, pixels.len(), returns.len()) {
        pixels = returns;
    }
    Some((pixels, Roi { x0, y0, x1, y1 }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_frame_puts_the_plane_at_world_z_zero_with_the_camera_above() {
        // A table 0.6 m in front of a camera tilted 30° about x.
        let normal = Unit::new_normalize(Vector3::new(0.0, -0.5, -(0.75f64).sqrt()));
        let surface = Plane {
            normal,
            offset: 0.6,
        };
        let world_from_camera = gravity_frame(&surface);
        let camera_in_world = world_from_camera.translation.vector;
        assert!((camera_in_world.z - 0.6).abs() < 1e-12);
        assert!(camera_in_world.x.abs() < 1e-12 && camera_in_world.y.abs() < 1e-12);
        // A point on the plane maps to world z = 0.
        let on_plane = Point3::from(-0.6 * normal.into_inner()) + Vector3::new(0.0, 0.3, -0.2);
        let shifted = on_plane - normal.into_inner() * surface.signed_distance(&on_plane);
        assert!((world_from_camera * shifted).z.abs() < 1e-12);
    }
}
