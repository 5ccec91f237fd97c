//! The resting surface of a frame: the support the detected objects stand on, the walls
//! around them, and the direction of gravity.
//!
//! The support is not the largest plane of the depth. Seen from above, the top faces of
//! tightly packed boxes are coplanar and fill more of the image than the bin floor between
//! them; taking that plane for the surface deletes the objects. So the support is found
//! among the planes of the pixels *outside* every detection, and it is the farthest one that
//! faces the camera and lies beside the detections (the bin floor or the table, not a room
//! floor seen past a table's edge). Bin walls are the planes perpendicular to it.
//!
//! Where the support comes from ([`SurfaceMode`]):
//! - calibrated: the cell's `surface.toml` (or a dataset's world frame, z = 0), with the
//!   cell's supports as static colliders;
//! - auto: fitted as above; when the frame has a world pose (not identity), the support must
//!   also be perpendicular to the world's z (gravity known), otherwise gravity is the
//!   support's normal;
//! - none (objects fill the view): no points are removed as surface, the search runs without
//!   physics, and gravity is the world's −z when the frame has a world pose, else the
//!   dominant face normal of the detections' points (turned away from the camera), else the
//!   camera's viewing direction.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::cloud::PointCloud;
use super::plane::{Plane, RansacPlaneOptions, fit_plane_ransac};
use crate::camera::RgbdFrame;
use crate::detect::Detection;

/// A box collider: its centre pose and full size, m.
pub type Collider = (Isometry3<f64>, [f64; 3]);

/// Where a frame's resting surface comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum SurfaceMode {
    /// Found in the depth off the detections (see the module documentation).
    Auto,
    /// Known from a calibration.
    Calibrated(CalibratedSurface),
    /// No resting surface: nothing is removed, the search runs without physics.
    None,
}

/// A calibrated resting surface, in the world frame of the frame's `camera_pose`.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibratedSurface {
    /// `T_world_surface`: the top face's frame, z up.
    pub surface_pose: Isometry3<f64>,
    /// Static colliders in the world frame (the bin's floor and walls, the table): what the
    /// settle rests objects against. Empty: a wide slab under the surface.
    pub colliders: Vec<Collider>,
}

impl CalibratedSurface {
    /// The world's z = 0 plane, no colliders: the convention of BOP datasets that carry a
    /// world pose (physcell's own scenes and `pybullet_val` put the support there).
    pub fn world_floor() -> Self {
        CalibratedSurface {
            surface_pose: Isometry3::identity(),
            colliders: Vec::new(),
        }
    }
}

/// How [`find_surface`] found the surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SurfaceSource {
    /// From the calibration.
    Calibrated,
    /// Fitted to the depth.
    Fitted,
    /// None was asked for, or none was found.
    None,
}

impl SurfaceSource {
    /// The name in JSON outputs.
    pub fn as_str(self) -> &'static str {
        match self {
            SurfaceSource::Calibrated => "calibrated",
            SurfaceSource::Fitted => "fitted",
            SurfaceSource::None => "none",
        }
    }
}

/// A frame's resting surface, walls and gravity, in the camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameSurface {
    /// The support plane, when there is one.
    pub plane: Option<Plane>,
    /// Gravity (unit, pointing down into the support).
    pub gravity: Unit<Vector3<f64>>,
    /// Static colliders besides the support (fitted walls, calibrated supports), camera frame.
    pub colliders: Vec<Collider>,
    /// Where the plane came from.
    pub source: SurfaceSource,
    /// Walls fitted (0 for a calibrated surface: its colliders are the cell's).
    pub walls: usize,
}

impl FrameSurface {
    /// Whether the settle has something to rest objects on.
    pub fn supports_physics(&self) -> bool {
        self.plane.is_some()
    }
}

/// Options of [`find_surface`].
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceOptions {
    /// Every `sample_step`-th pixel of every `sample_step`-th row is sampled. Default 4.
    pub sample_step: u32,
    /// RANSAC of each plane (its distance threshold is the inlier band). Default:
    /// [`RansacPlaneOptions`] defaults (5 mm).
    pub ransac: RansacPlaneOptions,
    /// Planes fitted one after another to what the earlier ones leave. Default 6: floor, up
    /// to four walls, and one more (a rim, a table around a tote).
    pub max_planes: usize,
    /// A plane holds at least this fraction of the frame's samples. Default 0.01: between
    /// packed boxes only a little of the floor shows, but RANSAC collects it all.
    pub min_plane_fraction: f64,
    /// ... and at least this many samples. Default 60.
    pub min_plane_samples: usize,
    /// The support faces the camera: its normal is within this angle of the ray to its
    /// points, radians. Default 80° (a table seen at a grazing angle still counts; a bin wall,
    /// seen edge-on from above, does not).
    pub max_facing_angle: f64,
    /// A wall is within this angle of perpendicular to the support, radians. Default 15°.
    pub wall_tolerance: f64,
    /// With gravity known (a world pose), the support is within this angle of perpendicular
    /// to it, radians. Default 10°.
    pub gravity_tolerance: f64,
    /// A support lies beside at least half of the detections: it has samples in the
    /// detection's box grown by this fraction of its sides (at least 8 pixels). Default 0.25.
    pub adjacency_margin: f64,
    /// At most this fraction of the masks' samples may lie behind the support by more than
    /// twice the inlier band. Default 0.05 (depth noise and flying pixels).
    pub max_behind_fraction: f64,
    /// Thickness of a fitted wall's collider, m. Default 2 cm.
    pub wall_thickness: f64,
}

impl Default for SurfaceOptions {
    fn default() -> Self {
        SurfaceOptions {
            sample_step: 4,
            ransac: RansacPlaneOptions::default(),
            max_planes: 6,
            min_plane_fraction: 0.01,
            min_plane_samples: 60,
            max_facing_angle: 80f64.to_radians(),
            wall_tolerance: 15f64.to_radians(),
            gravity_tolerance: 10f64.to_radians(),
            adjacency_margin: 0.25,
            max_behind_fraction: 0.05,
            wall_thickness: 0.02,
        }
    }
}

/// A fitted plane takes the samples within this many inlier bands of it out of the next fits.
/// Three (15 mm at the default band) holds a RealSense-class sensor's noise tails at 1 m, and
/// still leaves a tote's floor and the table around it (2 cm or more apart) two planes.
const TAIL_BANDS: f64 = 3.0;

/// One plane fitted to the frame's background samples.
struct FittedPlane {
    plane: Plane,
    /// Its inlier samples (camera frame) and their pixels.
    points: Vec<Point3<f64>>,
    pixels: Vec<(u32, u32)>,
}

/// The frame's samples, split by whether a detection covers them.
struct Samples {
    background: Vec<(Point3<f64>, (u32, u32))>,
    /// Inside any detection.
    detected: Vec<Point3<f64>>,
    /// Inside a mask: the object's own points (a box also holds what lies behind it).
    masked: Vec<Point3<f64>>,
    total: usize,
}

/// Finds the resting surface of `frame` whose objects are `detections` (see the module
/// documentation). Never fails: a frame without a usable plane gets [`SurfaceSource::None`].
pub fn find_surface(
    frame: &RgbdFrame,
    detections: &[&Detection],
    mode: &SurfaceMode,
    options: &SurfaceOptions,
) -> FrameSurface {
    let world_gravity = world_gravity(frame);
    match mode {
        SurfaceMode::Calibrated(calibrated) => {
            let plane = surface_plane(&frame.camera_pose, &calibrated.surface_pose);
            let camera_from_world = frame.camera_pose.inverse();
            FrameSurface {
                plane: Some(plane),
                gravity: -plane.normal,
                colliders: calibrated
                    .colliders
                    .iter()
                    .map(|(pose, size)| (camera_from_world * pose, *size))
                    .collect(),
                source: SurfaceSource::Calibrated,
                walls: 0,
            }
        }
        SurfaceMode::Auto => {
            let samples = sample(frame, detections, options.sample_step);
            let planes = fit_planes(&samples, options);
            let k = &frame.intrinsics;
            let boxes: Vec<[u32; 4]> = detections
                .iter()
                .filter_map(|d| d.pixel_bounds(k.width, k.height))
                .collect();
            match choose_support(&planes, &samples, &boxes, world_gravity, options) {
                Some(k) => {
                    let plane = planes[k].plane;
                    let walls: Vec<Collider> = planes
                        .iter()
                        .enumerate()
                        .filter(|&(j, p)| j != k && is_wall(&p.plane, &plane, options))
                        .filter_map(|(_, p)| wall_collider(p, &plane, &samples, options))
                        .collect();
                    FrameSurface {
                        plane: Some(plane),
                        gravity: -plane.normal,
                        walls: walls.len(),
                        colliders: walls,
                        source: SurfaceSource::Fitted,
                    }
                }
                None => no_surface(world_gravity, &samples.detected),
            }
        }
        SurfaceMode::None => {
            let samples = sample(frame, detections, options.sample_step);
            no_surface(world_gravity, &samples.detected)
        }
    }
}

/// Gravity in the camera frame when the frame has a world pose (world −z), else `None`.
fn world_gravity(frame: &RgbdFrame) -> Option<Unit<Vector3<f64>>> {
    if frame.camera_pose == Isometry3::identity() {
        return None;
    }
    Some(Unit::new_normalize(
        frame.camera_pose.inverse().rotation * -Vector3::z(),
    ))
}

/// The surface of a frame without a support: nothing removed, gravity from the world pose,
/// the detections' dominant face, or the viewing direction.
fn no_surface(world_gravity: Option<Unit<Vector3<f64>>>, detected: &[Point3<f64>]) -> FrameSurface {
    let gravity = world_gravity
        .or_else(|| dominant_normal(detected).map(|n| -n))
        .unwrap_or_else(Vector3::z_axis);
    FrameSurface {
        plane: None,
        gravity,
        colliders: Vec::new(),
        source: SurfaceSource::None,
        walls: 0,
    }
}

fn sample(frame: &RgbdFrame, detections: &[&Detection], step: u32) -> Samples {
    let k = &frame.intrinsics;
    let (w, h) = (k.width, k.height);
    // 0: background, 1: in a box, 2: in a mask.
    let mut covered = vec![0u8; (w * h) as usize];
    for detection in detections {
        match detection {
            Detection::Mask(mask) if mask.len() == covered.len() => {
                for (c, &m) in covered.iter_mut().zip(mask.iter()) {
                    if m {
                        *c = 2;
                    }
                }
            }
            Detection::Mask(_) => {}
            Detection::Box([x0, y0, bw, bh]) => {
                for y in *y0..(y0 + bh).min(h) {
                    for x in *x0..(x0 + bw).min(w) {
                        let c = &mut covered[(y * w + x) as usize];
                        *c = (*c).max(1);
                    }
                }
            }
        }
    }
    let mut samples = Samples {
        background: Vec::new(),
        detected: Vec::new(),
        masked: Vec::new(),
        total: 0,
    };
    let step = step.max(1);
    for y in (0..h).step_by(step as usize) {
        for x in (0..w).step_by(step as usize) {
            let Some(z) = frame.depth_m(x, y) else {
                continue;
            };
            let (xn, yn) = k.pixel_ray(x as f64, y as f64);
            let p = Point3::new(xn * z, yn * z, z);
            samples.total += 1;
            match covered[(y * w + x) as usize] {
                0 => samples.background.push((p, (x, y))),
                1 => samples.detected.push(p),
                _ => {
                    samples.detected.push(p);
                    samples.masked.push(p);
                }
            }
        }
    }
    samples
}

/// Sequential RANSAC: planes fitted one after another to the background samples the earlier
/// ones leave, while each holds enough of them.
fn fit_planes(samples: &Samples, options: &SurfaceOptions) -> Vec<FittedPlane> {
    let min_samples = options
        .min_plane_samples
        .max((options.min_plane_fraction * samples.total as f64).ceil() as usize)
        .max(3);
    let mut rest: Vec<(Point3<f64>, (u32, u32))> = samples.background.clone();
    let mut planes = Vec::new();
    for i in 0..options.max_planes {
        if rest.len() < min_samples {
            break;
        }
        let cloud = PointCloud::new(rest.iter().map(|(p, _)| *p).collect());
        let ransac = RansacPlaneOptions {
            seed: options.ransac.seed.wrapping_add(i as u64),
            ..options.ransac.clone()
        };
        let Ok(fit) = fit_plane_ransac(&cloud, &ransac) else {
            break;
        };
        if fit.inliers.len() < min_samples {
            break;
        }
        planes.push(FittedPlane {
            plane: fit.plane,
            points: fit.inliers.iter().map(|&j| rest[j].0).collect(),
            pixels: fit.inliers.iter().map(|&j| rest[j].1).collect(),
        });
        // The plane's noise tails go with it: left behind, the returns just outside its band
        // form a "plane" of their own a few millimetres farther (measured on the `real`
        // domain's tables: such a ghost, 6–8 mm below the table, became the farthest plane,
        // and the table stayed in the box detections' segments).
        let band = TAIL_BANDS * options.ransac.distance_threshold;
        rest.retain(|(p, _)| fit.plane.signed_distance(p).abs() > band);
    }
    planes
}

/// The index of the support among `planes`: facing the camera, perpendicular to gravity when
/// it is known, with the masks' points in front of it (a box's may lie behind: it holds
/// whatever is in it) and beside at least half of the detections; the farthest such plane
/// from the camera.
fn choose_support(
    planes: &[FittedPlane],
    samples: &Samples,
    boxes: &[[u32; 4]],
    world_gravity: Option<Unit<Vector3<f64>>>,
    options: &SurfaceOptions,
) -> Option<usize> {
    let behind_band = 2.0 * options.ransac.distance_threshold;
    let candidate = |p: &FittedPlane| {
        let centroid = p.points.iter().fold(Vector3::zeros(), |a, q| a + q.coords)
            / p.points.len().max(1) as f64;
        let Some(ray) = centroid.try_normalize(1e-12) else {
            return false;
        };
        // The normal faces the camera (the origin is on its positive side).
        if p.plane.normal.dot(&-ray) < options.max_facing_angle.cos() {
            return false;
        }
        if let Some(g) = world_gravity
            && p.plane.normal.dot(&-g.into_inner()) < options.gravity_tolerance.cos()
        {
            return false;
        }
        let behind = samples
            .masked
            .iter()
            .filter(|q| p.plane.signed_distance(q) < -behind_band)
            .count();
        if behind as f64 > options.max_behind_fraction * samples.masked.len() as f64 {
            return false;
        }
        beside_detections(p, boxes, options)
    };
    planes
        .iter()
        .enumerate()
        .filter(|(_, p)| candidate(p))
        .max_by(|(_, a), (_, b)| a.plane.offset.total_cmp(&b.plane.offset))
        .map(|(k, _)| k)
}

/// Whether `plane` has samples beside at least half of the detections (all of them when
/// there are none).
fn beside_detections(plane: &FittedPlane, boxes: &[[u32; 4]], options: &SurfaceOptions) -> bool {
    if boxes.is_empty() {
        return true;
    }
    let beside = boxes
        .iter()
        .filter(|&&[x0, y0, x1, y1]| {
            let (gx, gy) = (
                (options.adjacency_margin * (x1 - x0) as f64).max(8.0) as i64,
                (options.adjacency_margin * (y1 - y0) as f64).max(8.0) as i64,
            );
            let (x0, y0, x1, y1) = (
                x0 as i64 - gx,
                y0 as i64 - gy,
                x1 as i64 + gx,
                y1 as i64 + gy,
            );
            plane.pixels.iter().any(|&(x, y)| {
                let (x, y) = (x as i64, y as i64);
                x >= x0 && x < x1 && y >= y0 && y < y1
            })
        })
        .count();
    2 * beside >= boxes.len()
}

fn is_wall(wall: &Plane, support: &Plane, options: &SurfaceOptions) -> bool {
    wall.normal.dot(&support.normal).abs() < options.wall_tolerance.sin()
}

/// A wall's collider: a slab `wall_thickness` thick behind the wall's plane (away from the
/// detections' side), spanning its samples along the wall and from the support up to its
/// highest sample. `None` for a wall with the detections on both sides of it.
fn wall_collider(
    wall: &FittedPlane,
    support: &Plane,
    samples: &Samples,
    options: &SurfaceOptions,
) -> Option<Collider> {
    let up = support.normal.into_inner();
    // The wall's normal, made exactly perpendicular to the support.
    let n = Unit::try_new(
        wall.plane.normal.into_inner() - up * wall.plane.normal.dot(&up),
        1e-9,
    )?;
    let along = n.cross(&up);
    // Which side the objects are on: the collider goes on the other.
    let inside = samples
        .detected
        .iter()
        .map(|q| wall.plane.signed_distance(q).signum())
        .sum::<f64>();
    let inward = if inside >= 0.0 {
        n.into_inner()
    } else {
        -n.into_inner()
    };
    let (mut lo, mut hi, mut top) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    for p in &wall.points {
        let s = along.dot(&p.coords);
        lo = lo.min(s);
        hi = hi.max(s);
        top = top.max(support.signed_distance(p));
    }
    if !(hi > lo && top > 0.0) {
        return None;
    }
    let margin = options.wall_thickness;
    let mid = wall
        .points
        .iter()
        .fold(Vector3::zeros(), |a, q| a + q.coords)
        / wall.points.len() as f64;
    // The wall's centre line on the support, then up by half its height.
    let foot = mid - up * support.signed_distance(&Point3::from(mid));
    let centre = foot + along * ((lo + hi) / 2.0 - along.dot(&foot)) + up * (top / 2.0)
        - inward * (options.wall_thickness / 2.0);
    let rotation = UnitQuaternion::from_basis_unchecked(&[along, inward, up]);
    Some((
        Isometry3::from_parts(Translation3::from(centre), rotation),
        [hi - lo + 2.0 * margin, options.wall_thickness, top],
    ))
}

/// The most common face normal of `points` (each normal voting for those within 15° of it),
/// facing the camera; `None` with too few points.
fn dominant_normal(points: &[Point3<f64>]) -> Option<Unit<Vector3<f64>>> {
    const NEIGHBOURS: usize = 12;
    const VOTERS: usize = 200;
    if points.len() < 3 * NEIGHBOURS {
        return None;
    }
    let mut cloud = PointCloud::new(points.to_vec());
    cloud.estimate_normals(NEIGHBOURS, &Point3::origin()).ok()?;
    let normals = cloud.normals.as_ref()?;
    let cos = 15f64.to_radians().cos();
    let stride = (normals.len() / VOTERS).max(1);
    let best = normals
        .iter()
        .step_by(stride)
        .max_by_key(|n| normals.iter().filter(|m| n.dot(m) >= cos).count())?;
    Unit::try_new(*best, 1e-12)
}

/// The resting surface's plane in the camera frame, from the calibration: `camera_pose` is
/// `T_world_camera`, `surface_pose` `T_world_surface` (top face, z up).
pub fn surface_plane(camera_pose: &Isometry3<f64>, surface_pose: &Isometry3<f64>) -> Plane {
    let t = camera_pose.inverse() * surface_pose;
    let mut normal = t.rotation * Vector3::z_axis();
    let mut offset = -normal.dot(&t.translation.vector);
    // The convention of [`Plane`]: the camera (origin) on the positive side.
    if offset < 0.0 {
        normal = -normal;
        offset = -offset;
    }
    Plane { normal, offset }
}
