//! The board rendered by physcell's renderer through the `real` sensor domain (noise,
//! exposure, colour shifts): its corners found within 0.3 px of where the camera model puts
//! them, its pose by PnP, and the views a calibration must refuse, each with its reason.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use physcell::calib::board::{
    BoardView, ViewOptions, ViewRejected, depth_scale_ratio, luma, observe_board,
};
use physcell::calib::corners::GrayImage;
use physcell::calib::pnp::{Intrinsics, project};
use physcell::calib::target::AprilGrid;
use physcell::config::{CameraIntrinsics, Domain, load_camera};
use physcell::geometry::look_at;
use physcell::render::{Instance, Lighting, PointLight, Renderer, SUPPORT_INSTANCE};
use physcell::sim::calibration_target::board_mesh;
use physcell::sim::{CleanImages, apply_sensor_model};

fn camera() -> CameraIntrinsics {
    load_camera(&crate::common::repo().join("calib/sim-cell/camera.toml")).unwrap()
}

fn real() -> Domain {
    Domain::load(&crate::common::repo().join("sim/domains/real.toml")).unwrap()
}

/// `T_camera_target` for a camera `distance` from the board's centre, `tilt` (rad) off its
/// normal towards azimuth `azimuth`, rolled by `roll` about its optical axis.
fn view(grid: &AprilGrid, distance: f64, tilt: f64, azimuth: f64, roll: f64) -> Isometry3<f64> {
    let centre = grid.centre().coords;
    let dir = Vector3::new(
        tilt.sin() * azimuth.cos(),
        tilt.sin() * azimuth.sin(),
        tilt.cos(),
    );
    let eye = centre + dir * distance;
    let target_camera = look_at(eye, centre, Vector3::y()).unwrap()
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    target_camera.inverse()
}

/// What the `real`-domain camera delivers: grey (from the sensor's colour) and depth, m.
fn capture(grid: &AprilGrid, camera_target: &Isometry3<f64>, seed: u64) -> (Vec<u8>, Vec<f64>) {
    let k = camera();
    let board = board_mesh(grid);
    // A grey table under the board, as in the cell.
    let table = physcell::geometry::primitives::box_mesh([1.2, 1.2, 0.02], [110, 110, 105]);
    let table_pose = Translation3::from(grid.centre().coords - Vector3::z() * 0.013);
    let instances = [
        Instance::new(&board, *camera_target, SUPPORT_INSTANCE),
        Instance::new(&table, camera_target * table_pose, SUPPORT_INSTANCE),
    ];
    let lamp = camera_target * Point3::new(0.3, 0.2, 1.2);
    let lighting = Lighting {
        ambient: [0.45; 3],
        lights: vec![PointLight {
            position_camera: [lamp.x, lamp.y, lamp.z],
            color: [1.0; 3],
            intensity: 0.6,
        }],
    };
    // Colour integrated over each pixel's area, as a camera's sensor does (the renderer
    // samples pixel centres): rendered at 4 × 4 samples a pixel and averaged. Depth and ids
    // at the camera's own resolution.
    let mut fine = k;
    let f = SUPERSAMPLING as f64;
    (fine.width, fine.height) = (k.width * SUPERSAMPLING, k.height * SUPERSAMPLING);
    (fine.fx, fine.fy) = (k.fx * f, k.fy * f);
    // Fine pixel j covers coarse coordinate (j − (f − 1)/2) / f.
    (fine.cx, fine.cy) = (k.cx * f + (f - 1.0) / 2.0, k.cy * f + (f - 1.0) / 2.0);
    let mut renderer = Renderer::new();
    renderer
        .render_rgb(&fine, &instances, &lighting, None)
        .unwrap();
    let averaged = box_downsample(renderer.rgb().unwrap(), k.width as usize, k.height as usize);
    renderer
        .render_rgb(&k, &instances, &lighting, None)
        .unwrap();
    let n = (k.width * k.height) as usize;
    let (mut raw, mut rgb) = (vec![0u16; n], vec![0u8; 3 * n]);
    apply_sensor_model(
        &real(),
        &k,
        CleanImages {
            depth: renderer.depth(),
            instance: renderer.ids(),
            rgb: &averaged,
            object_of_instance: &[],
        },
        seed,
        &mut raw,
        &mut rgb,
    );
    let depth = raw
        .iter()
        .map(|&d| f64::from(d) * k.depth_scale / 1000.0)
        .collect();
    (luma(&rgb), depth)
}

/// Samples per pixel side of the supersampled colour.
const SUPERSAMPLING: u32 = 4;

/// The mean of each `SUPERSAMPLING²` block of a supersampled RGB8 image.
fn box_downsample(fine: &[u8], width: usize, height: usize) -> Vec<u8> {
    let s = SUPERSAMPLING as usize;
    let mut out = vec![0u8; width * height * 3];
    for y in 0..height {
        for x in 0..width {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..s {
                    for dx in 0..s {
                        sum += u32::from(fine[((y * s + dy) * width * s + x * s + dx) * 3 + c]);
                    }
                }
                out[(y * width + x) * 3 + c] = ((sum as f64) / (s * s) as f64).round() as u8;
            }
        }
    }
    out
}

fn intrinsics() -> Intrinsics {
    Intrinsics::from(&camera())
}

fn observe(
    grid: &AprilGrid,
    gray: &[u8],
    options: &ViewOptions,
) -> Result<BoardView, ViewRejected> {
    let k = camera();
    let image = GrayImage {
        pixels: gray,
        width: k.width as usize,
        height: k.height as usize,
    };
    observe_board(grid, &image, &k, options)
}

/// What a camera with `lens` delivers of the scene a rectified camera saw as `rectified`
/// (grey, same size): each raw pixel shows what the rectified image shows where the lens
/// model undistorts it to (bilinear).
fn through_lens(rectified: &[u8], lens: &CameraIntrinsics) -> Vec<u8> {
    let (w, h) = (lens.width as usize, lens.height as usize);
    let at = |x: usize, y: usize| f64::from(rectified[y.min(h - 1) * w + x.min(w - 1)]);
    let mut raw = vec![0u8; w * h];
    for v in 0..h {
        for u in 0..w {
            let (x, y) = lens.undistort_pixel(u as f64, v as f64);
            let (x, y) = (x.clamp(0.0, (w - 1) as f64), y.clamp(0.0, (h - 1) as f64));
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (fx, fy) = (x - x0 as f64, y - y0 as f64);
            let value = at(x0, y0) * (1.0 - fx) * (1.0 - fy)
                + at(x0 + 1, y0) * fx * (1.0 - fy)
                + at(x0, y0 + 1) * (1.0 - fx) * fy
                + at(x0 + 1, y0 + 1) * fx * fy;
            raw[v * w + u] = value.round() as u8;
        }
    }
    raw
}

/// A lens like a RealSense D435's colour camera's: the board seen through it is where the
/// rectified camera sees it once the corners are undistorted — and pixels off if they are not.
#[test]
fn corners_seen_through_a_distorting_lens_are_undistorted_to_the_pinhole_truth() {
    let grid = AprilGrid::default();
    let truth = view(&grid, 0.4, 35f64.to_radians(), 2.0, 0.3);
    let (rectified, _) = capture(&grid, &truth, 7);
    let mut lens = camera();
    lens.distortion.coefficients = [0.13, -0.26, 0.0012, -0.0007, 0.1];
    let raw = through_lens(&rectified, &lens);
    let image = GrayImage {
        pixels: &raw,
        width: lens.width as usize,
        height: lens.height as usize,
    };
    let every_corner = ViewOptions {
        min_tag_fraction: 0.0,
        ..ViewOptions::default()
    };
    let k = intrinsics();
    let worst = |camera: &CameraIntrinsics| {
        let seen = observe_board(&grid, &image, camera, &every_corner).unwrap();
        assert!(seen.tags.len() >= 20, "{} tags", seen.tags.len());
        seen.correspondences
            .iter()
            .map(|c| (project(&k, &(truth * c.target)).unwrap() - c.image).norm())
            .fold(0.0, f64::max)
    };
    let undistorted = worst(&lens);
    let ignored = worst(&camera());
    eprintln!(
        "worst corner: {undistorted:.3} px undistorted, {ignored:.3} px with the lens ignored"
    );
    assert!(undistorted <= 0.3, "{undistorted:.3} px");
    assert!(ignored > 1.0, "{ignored:.3} px");
}

/// Every view is measured; the figures asserted are over the views a calibration accepts.
/// At 70° from 0.9 m a code cell is under a pixel across the tilt and most tags cannot be
/// decoded: that view is refused as partial (checked below); its corners are printed.
#[test]
fn corners_within_a_third_of_a_pixel_from_30_to_70_degrees_and_03_to_09_m() {
    let grid = AprilGrid::default();
    let k = intrinsics();
    let every_corner = ViewOptions {
        min_tag_fraction: 0.0,
        ..ViewOptions::default()
    };
    let mut refused = Vec::new();
    let mut worst: f64 = 0.0;
    let mut sum2 = 0.0;
    let mut count = 0;
    for (i, &tilt_deg) in [30.0f64, 45.0, 60.0, 70.0].iter().enumerate() {
        for (j, &distance) in [0.3, 0.6, 0.9].iter().enumerate() {
            let azimuth = 0.7 + 1.3 * (i * 3 + j) as f64;
            let truth = view(
                &grid,
                distance,
                tilt_deg.to_radians(),
                azimuth,
                0.4 * j as f64,
            );
            let (gray, _) = capture(&grid, &truth, (i * 3 + j) as u64);
            let accepted = match observe(&grid, &gray, &ViewOptions::default()) {
                Ok(_) => true,
                Err(e) => {
                    refused.push(format!("{tilt_deg}° at {distance} m: {e}"));
                    false
                }
            };
            let seen = observe(&grid, &gray, &every_corner)
                .unwrap_or_else(|e| panic!("{tilt_deg}° at {distance} m: {e}"));
            let mut view_worst: f64 = 0.0;
            for c in &seen.correspondences {
                let p = project(&k, &(truth * c.target)).unwrap();
                let e = (p - c.image).norm();
                view_worst = view_worst.max(e);
                if accepted {
                    worst = worst.max(e);
                    sum2 += e * e;
                    count += 1;
                }
            }
            eprintln!(
                "{tilt_deg}° at {distance} m: {} tags, worst {view_worst:.3} px",
                seen.tags.len()
            );
            let d = seen.camera_target.inverse() * truth;
            assert!(
                d.translation.vector.norm() < 0.002 && d.rotation.angle() < 0.3f64.to_radians(),
                "{tilt_deg}° at {distance} m: pose off by {:.2} mm, {:.3}°",
                d.translation.vector.norm() * 1e3,
                d.rotation.angle().to_degrees()
            );
        }
    }
    let rms = (sum2 / count as f64).sqrt();
    eprintln!(
        "{count} corners of accepted views: rms {rms:.3} px, worst {worst:.3} px; refused: {refused:?}"
    );
    assert!(worst <= 0.3, "worst corner {worst:.3} px (rms {rms:.3})");
    assert!(rms <= 0.1, "rms {rms:.3} px");
    // Only the views past what the camera resolves are refused, and as partial.
    assert!(refused.len() <= 2, "{refused:?}");
    assert!(
        refused
            .iter()
            .all(|r| r.starts_with("70° at 0.9 m") && r.contains("partial")),
        "{refused:?}"
    );
}

/// A separable Gaussian blur of `sigma` pixels: a camera out of focus or shaken.
fn blurred(gray: &[u8], width: usize, height: usize, sigma: f64) -> Vec<u8> {
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    let pass = |src: &[f64], horizontal: bool| -> Vec<f64> {
        let mut out = vec![0.0; src.len()];
        for y in 0..height as isize {
            for x in 0..width as isize {
                let mut acc = 0.0;
                for (k, w) in kernel.iter().enumerate() {
                    let d = k as isize - radius;
                    let (sx, sy) = if horizontal { (x + d, y) } else { (x, y + d) };
                    let sx = sx.clamp(0, width as isize - 1) as usize;
                    let sy = sy.clamp(0, height as isize - 1) as usize;
                    acc += w * src[sy * width + sx];
                }
                out[y as usize * width + x as usize] = acc / total;
            }
        }
        out
    };
    let src: Vec<f64> = gray.iter().map(|&g| f64::from(g)).collect();
    pass(&pass(&src, true), false)
        .iter()
        .map(|&v| v.round() as u8)
        .collect()
}

#[test]
fn views_without_the_board_half_out_blurred_or_edge_on_are_refused_with_why() {
    let grid = AprilGrid::default();
    let k = camera();
    let options = ViewOptions::default();

    let refused = |gray: &[u8], options: &ViewOptions| match observe(&grid, gray, options) {
        Ok(v) => panic!("accepted, {} tags", v.tags.len()),
        Err(e) => e,
    };
    // The board a metre to the side: an image of the table alone.
    let away = Isometry3::translation(1.0, 0.0, 0.0) * view(&grid, 0.5, 0.3, 1.0, 0.0);
    let (gray, _) = capture(&grid, &away, 1);
    let e = refused(&gray, &options);
    assert!(
        matches!(e, ViewRejected::NoBoard { other_tags: 0, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("no tag of the board"), "{e}");

    // More than half the board out of the image: moved sideways by 25 cm at 0.4 m.
    let shifted = Isometry3::translation(0.25, 0.0, 0.0) * view(&grid, 0.4, 0.3, 1.0, 0.0);
    let (gray, _) = capture(&grid, &shifted, 2);
    let e = refused(&gray, &options);
    let ViewRejected::Partial { seen, outside, .. } = e else {
        panic!("{e}");
    };
    assert!(seen < 12 && outside > 0, "{e}");
    assert!(e.to_string().contains("outside the image"), "{e}");

    // Out of focus.
    let sharp = view(&grid, 0.5, 0.5, 2.0, 0.2);
    let (gray, _) = capture(&grid, &sharp, 3);
    assert!(observe(&grid, &gray, &options).is_ok());
    let soft = blurred(&gray, k.width as usize, k.height as usize, 2.5);
    let e = refused(&soft, &options);
    assert!(matches!(e, ViewRejected::Blurred { .. }), "{e}");

    // Edge-on: accepted at the test's 70°, refused under a stricter limit.
    let oblique = view(&grid, 0.4, 70f64.to_radians(), 0.5, 0.0);
    let (gray, _) = capture(&grid, &oblique, 4);
    let strict = ViewOptions {
        max_obliquity_deg: 60.0,
        ..options
    };
    let e = refused(&gray, &strict);
    assert!(
        matches!(e, ViewRejected::TooOblique { angle_deg, .. } if angle_deg > 65.0),
        "{e}"
    );
}

#[test]
fn a_target_file_with_the_wrong_tag_size_disagrees_with_depth() {
    let grid = AprilGrid::default();
    let truth = view(&grid, 0.5, 0.5, 0.8, 0.3);
    let (gray, depth) = capture(&grid, &truth, 5);
    let k = camera();
    let depth_at = |u: f64, v: f64| {
        let (x, y) = (u.round() as usize, v.round() as usize);
        let d = depth[y * k.width as usize + x];
        (d > 0.0).then_some(d)
    };
    let right = observe(&grid, &gray, &ViewOptions::default()).unwrap();
    let ratio = depth_scale_ratio(&right, depth_at).unwrap();
    assert!((ratio - 1.0).abs() < 0.01, "{ratio}");
    // The same print read with a file that says its tags are 20 % smaller: PnP puts the
    // board 20 % nearer than depth does.
    let wrong = AprilGrid {
        tag_size: grid.tag_size * 0.8,
        ..grid
    };
    let seen = observe(&wrong, &gray, &ViewOptions::default()).unwrap();
    let ratio = depth_scale_ratio(&seen, depth_at).unwrap();
    assert!((ratio - 1.25).abs() < 0.02, "{ratio}");
}
