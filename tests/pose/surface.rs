//! The resting surface of a frame (`physcell::pose::surface`): on an analytic, ray-cast
//! packed bin — a tote whose floor shows only between boxes whose top faces are the largest
//! plane of the image — the support found is the floor, the walls are found as colliders, the
//! boxes' own points survive segmentation, and a frame the boxes fill has no support.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use physcell::camera::RgbdFrame;
use physcell::config::{CameraIntrinsics, Distortion};
use physcell::detect::Detection;
use physcell::physics::Support;
use physcell::pose::segment::{SegmentOptions, extract_segment};
use physcell::pose::surface::{
    CalibratedSurface, FrameSurface, SurfaceMode, SurfaceOptions, SurfaceSource, find_surface,
};
use physcell::search::problem::Observation;

const W: u32 = 320;
const H: u32 = 240;
/// Camera height above the bin floor, m (the camera looks straight down).
const FLOOR_DEPTH: f64 = 0.8;
/// Box height, m.
const BOX_HEIGHT: f64 = 0.1;
/// The tote's inner half extents, m, and wall height.
const HALF: [f64; 2] = [0.25, 0.19];
const WALL: f64 = 0.15;

fn intrinsics() -> CameraIntrinsics {
    CameraIntrinsics {
        width: W,
        height: H,
        fx: 400.0,
        fy: 400.0,
        cx: W as f64 / 2.0,
        cy: H as f64 / 2.0,
        depth_scale: 0.125,
        distortion: Distortion::default(),
    }
}

/// An axis-aligned box in the camera frame.
#[derive(Clone, Copy)]
struct Aabb {
    lo: [f64; 3],
    hi: [f64; 3],
}

/// Where the ray through `(xn, yn, 1)` first enters `b` (slab method), as a depth z.
fn hit(b: &Aabb, d: [f64; 3]) -> Option<f64> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for ((lo, hi), dk) in b.lo.iter().zip(&b.hi).zip(&d) {
        let (a, c) = (lo / dk, hi / dk);
        t0 = t0.max(a.min(c));
        t1 = t1.min(a.max(c));
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0 * d[2])
}

/// The layout of [`packed_bin`].
struct Layout {
    cols: usize,
    rows: usize,
    box_size: [f64; 2],
    gap: f64,
    walls: bool,
    /// Grid cells `(col, row)` without a box.
    empty: Vec<(usize, usize)>,
}

/// A tote's `cols × rows` boxes 6 mm apart on a floor at `FLOOR_DEPTH`, two of them picked
/// from the middle row: seen from above, the boxes hide the floor between them and at the
/// walls, and it shows where they were picked.
fn tote(cols: usize, rows: usize, box_size: [f64; 2]) -> Layout {
    Layout {
        cols,
        rows,
        box_size,
        gap: 0.006,
        walls: true,
        empty: vec![(1, rows / 2), (2, rows / 2)],
    }
}

/// A tote seen from above: floor at `FLOOR_DEPTH`, four walls (if `layout.walls`), and a
/// grid of boxes on the floor (camera frame: x right, y down, z forward = down). Returns the
/// frame and each box's visible mask.
fn packed_bin(layout: &Layout) -> (RgbdFrame, Vec<Vec<bool>>) {
    let &Layout {
        cols,
        rows,
        box_size,
        gap,
        walls: with_walls,
        ..
    } = layout;
    let top = FLOOR_DEPTH - BOX_HEIGHT;
    let mut boxes = Vec::new();
    for c in 0..cols {
        for r in 0..rows {
            if layout.empty.contains(&(c, r)) {
                continue;
            }
            let x = (c as f64 - (cols as f64 - 1.0) / 2.0) * (box_size[0] + gap);
            let y = (r as f64 - (rows as f64 - 1.0) / 2.0) * (box_size[1] + gap);
            boxes.push(Aabb {
                lo: [x - box_size[0] / 2.0, y - box_size[1] / 2.0, top],
                hi: [x + box_size[0] / 2.0, y + box_size[1] / 2.0, FLOOR_DEPTH],
            });
        }
    }
    let t = 0.02;
    let rim = FLOOR_DEPTH - WALL;
    let mut walls = vec![
        Aabb {
            lo: [-HALF[0] - t, -HALF[1] - t, rim],
            hi: [-HALF[0], HALF[1] + t, FLOOR_DEPTH],
        },
        Aabb {
            lo: [HALF[0], -HALF[1] - t, rim],
            hi: [HALF[0] + t, HALF[1] + t, FLOOR_DEPTH],
        },
        Aabb {
            lo: [-HALF[0], -HALF[1] - t, rim],
            hi: [HALF[0], -HALF[1], FLOOR_DEPTH],
        },
        Aabb {
            lo: [-HALF[0], HALF[1], rim],
            hi: [HALF[0], HALF[1] + t, FLOOR_DEPTH],
        },
    ];
    if !with_walls {
        walls.clear();
    }
    let k = intrinsics();
    let mut depth = vec![0u16; (W * H) as usize];
    let mut masks = vec![vec![false; (W * H) as usize]; boxes.len()];
    for v in 0..H {
        for u in 0..W {
            let (xn, yn) = k.pixel_ray(u as f64, v as f64);
            let d = [xn, yn, 1.0];
            // The floor (and the table around the tote) at FLOOR_DEPTH.
            let mut nearest = (FLOOR_DEPTH, None);
            for (i, b) in boxes.iter().enumerate() {
                if let Some(z) = hit(b, d).filter(|&z| z < nearest.0) {
                    nearest = (z, Some(i));
                }
            }
            for w in &walls {
                if let Some(z) = hit(w, d).filter(|&z| z < nearest.0) {
                    nearest = (z, None);
                }
            }
            let i = (v * W + u) as usize;
            // 0.125 mm steps, as a RealSense D4xx at its finest depth unit.
            depth[i] = (nearest.0 * 1000.0 / k.depth_scale).round() as u16;
            if let Some(b) = nearest.1 {
                masks[b][i] = true;
            }
        }
    }
    let frame = RgbdFrame {
        frame_id: 0,
        timestamp_ns: 0,
        intrinsics: k,
        camera_pose: Isometry3::identity(),
        rgb: vec![128; (W * H * 3) as usize],
        depth,
    };
    (frame, masks)
}

/// [`find_surface`] of `frame` with `detections` and the default options.
fn surface_of(frame: &RgbdFrame, detections: &[Detection], mode: &SurfaceMode) -> FrameSurface {
    let refs: Vec<&Detection> = detections.iter().collect();
    find_surface(frame, &refs, mode, &SurfaceOptions::default())
}

fn detections(masks: &[Vec<bool>]) -> Vec<Detection> {
    masks.iter().cloned().map(Detection::Mask).collect()
}

#[test]
fn the_support_of_a_packed_bin_is_its_floor_not_the_box_tops() {
    // 4 × 3 boxes of 11 × 11 cm, two picked: their top faces cover most of the view.
    let (frame, masks) = packed_bin(&tote(4, 3, [0.11, 0.11]));
    let covered = (0..(W * H) as usize)
        .filter(|&i| masks.iter().any(|m| m[i]))
        .count();
    assert!(
        covered as f64 > 0.5 * (W * H) as f64,
        "the box tops are the largest plane ({covered} px)"
    );
    let dets = detections(&masks);
    let surface = surface_of(&frame, &dets, &SurfaceMode::Auto);
    assert_eq!(surface.source, SurfaceSource::Fitted);
    let plane = surface.plane.expect("the floor shows between the boxes");
    assert!(
        (plane.offset - FLOOR_DEPTH).abs() < 0.003,
        "support {:.4} m from the camera, the floor is at {FLOOR_DEPTH}",
        plane.offset
    );
    assert!(plane.normal.z < -0.999, "the floor faces the camera");
    assert!(
        (surface.gravity.z - 1.0).abs() < 1e-3,
        "gravity along the view"
    );
    // The four walls, perpendicular to the floor, as colliders on their far side.
    assert_eq!(surface.walls, 4, "walls found: {}", surface.walls);
    for (pose, size) in &surface.colliders {
        let c = pose.translation.vector;
        let outside = c.x.abs() > HALF[0] - 0.005 || c.y.abs() > HALF[1] - 0.005;
        assert!(outside, "wall collider centred at {c:?} is inside the tote");
        assert!(size[2] > 0.05, "wall collider {size:?} is too low");
    }
    // Every box keeps its own points: none lies on the support.
    let options = SegmentOptions {
        surface: surface.plane,
        ..SegmentOptions::default()
    };
    for (i, d) in dets.iter().enumerate() {
        let segment = extract_segment(&frame, d, &options)
            .unwrap_or_else(|e| panic!("box {i} lost its segment: {e}"));
        assert!(
            segment.cloud.len() > 100,
            "box {i}: {}",
            segment.cloud.len()
        );
    }
    // The search's world has the floor and the walls to settle against.
    let observation = Observation::from_surface(&frame, &surface);
    let blocks = observation
        .supports
        .iter()
        .filter(|s| matches!(s, Support::Block { .. }))
        .count();
    assert_eq!(blocks, 4);
}

#[test]
fn a_segment_found_alone_keeps_its_box_top_on_a_packed_bin() {
    // Without a surface given, a detection's segment finds one off its own pixels: the box
    // top it is cannot be taken for the surface.
    let (frame, masks) = packed_bin(&tote(4, 3, [0.11, 0.11]));
    let segment = extract_segment(
        &frame,
        &Detection::Mask(masks[5].clone()),
        &SegmentOptions::default(),
    )
    .expect("the box keeps its points");
    let plane = segment.surface.expect("a surface was found");
    assert!((plane.offset - FLOOR_DEPTH).abs() < 0.01);
}

#[test]
fn a_calibrated_surface_is_taken_as_given_with_its_colliders() {
    let (mut frame, masks) = packed_bin(&tote(4, 3, [0.11, 0.11]));
    // The camera 0.8 m above the world origin, looking down (optical z = world −z).
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    frame.camera_pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, FLOOR_DEPTH), down);
    let dets = detections(&masks);
    let wall = (Isometry3::translation(0.26, 0.0, 0.075), [0.02, 0.4, 0.15]);
    let mode = SurfaceMode::Calibrated(CalibratedSurface {
        surface_pose: Isometry3::identity(),
        colliders: vec![wall],
    });
    let surface = surface_of(&frame, &dets, &mode);
    assert_eq!(surface.source, SurfaceSource::Calibrated);
    let plane = surface.plane.unwrap();
    assert!((plane.offset - FLOOR_DEPTH).abs() < 1e-9);
    // The collider in the camera frame: the half turn about x keeps x and flips y and z.
    let (pose, _) = surface.colliders[0];
    let c = pose.translation.vector;
    assert!((c - Vector3::new(0.26, 0.0, FLOOR_DEPTH - 0.075)).norm() < 1e-9);
    // The observation's world is the calibrated one: only the given colliders, no slab.
    let observation = Observation::from_surface(&frame, &surface);
    assert_eq!(observation.supports.len(), 1);
}

#[test]
fn with_a_world_pose_the_support_is_perpendicular_to_gravity() {
    // The same bin seen by a camera whose world pose says the floor is tilted 30° away from
    // gravity: no plane of the frame qualifies, so there is no support and gravity is the
    // world's −z.
    let (mut frame, masks) = packed_bin(&tote(4, 3, [0.11, 0.11]));
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 30f64.to_radians());
    frame.camera_pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), tilt);
    let dets = detections(&masks);
    let surface = surface_of(&frame, &dets, &SurfaceMode::Auto);
    assert_eq!(surface.source, SurfaceSource::None);
    let expected = frame.camera_pose.inverse().rotation * -Vector3::z();
    assert!((surface.gravity.into_inner() - expected).norm() < 1e-9);
    // Level again, the floor is found.
    frame.camera_pose = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    );
    let surface = surface_of(&frame, &dets, &SurfaceMode::Auto);
    assert!((surface.plane.unwrap().offset - FLOOR_DEPTH).abs() < 0.003);
}

#[test]
fn boxes_filling_the_view_leave_no_support_and_gravity_from_their_faces() {
    // 3 × 3 abutting boxes of 30 × 22 cm fill the view: no floor shows.
    let (frame, masks) = packed_bin(&Layout {
        gap: 0.0,
        walls: false,
        empty: Vec::new(),
        ..tote(3, 3, [0.3, 0.22])
    });
    let shown = (0..(W * H) as usize)
        .filter(|&i| !masks.iter().any(|m| m[i]))
        .count();
    let dets = detections(&masks);
    let surface = surface_of(&frame, &dets, &SurfaceMode::Auto);
    assert_eq!(
        surface.source,
        SurfaceSource::None,
        "{shown} background pixels gave a support"
    );
    // The box tops face the camera: gravity is along the view.
    assert!(surface.gravity.z > 0.99, "gravity {:?}", surface.gravity);
    // `none` asked for: the same, and nothing is removed from a segment.
    let none = surface_of(&frame, &dets, &SurfaceMode::None);
    assert_eq!(none.plane, None);
    let observation = Observation::from_surface(&frame, &none);
    assert!(observation.supports.is_empty());
}

#[test]
fn a_noisy_table_is_found_where_it_is_not_at_its_noise_tail() {
    use rand::{RngExt, SeedableRng};
    // One box on a table seen from above with 3 mm Gaussian depth noise (a RealSense at
    // ~1 m): the returns just outside the inlier band must not become a "plane" of their
    // own below the table and be taken for the support.
    let (mut frame, masks) = packed_bin(&Layout {
        walls: false,
        empty: Vec::new(),
        ..tote(1, 1, [0.11, 0.11])
    });
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let scale = frame.intrinsics.depth_scale;
    for d in frame.depth.iter_mut() {
        let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random());
        let noise_mm = 3.0 * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        *d = ((*d as f64 * scale + noise_mm) / scale).round() as u16;
    }
    // The mask's box: it holds the table around the box too.
    let dets: Vec<Detection> = masks
        .iter()
        .map(|m| {
            let [x0, y0, x1, y1] = Detection::Mask(m.clone()).pixel_bounds(W, H).unwrap();
            Detection::Box([x0, y0, x1 - x0, y1 - y0])
        })
        .collect();
    let surface = surface_of(&frame, &dets, &SurfaceMode::Auto);
    let plane = surface.plane.expect("the table");
    assert!(
        (plane.offset - FLOOR_DEPTH).abs() < 0.002,
        "support {:.4} m from the camera, the table is at {FLOOR_DEPTH}",
        plane.offset
    );
}
