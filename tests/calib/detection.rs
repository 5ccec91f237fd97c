//! The board rendered by physcell's renderer through the `real` sensor domain (noise,
//! exposure, colour shifts): its corners found within 0.3 px of where the camera model puts
//! them, its pose by PnP, and the views a calibration must refuse, each with its reason.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use physcell::calib::board::{BoardView, ViewOptions, ViewRejected, depth_scale_ratio, luma, observe_board};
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
    let dir = Vector3::new(tilt.sin() * azimuth.cos(), tilt.sin() * azimuth.sin(), tilt.cos());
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
            position_camera: [lamp.x as f32, lamp.y as f32, lamp.z as f32],
            color: [1.0; 3],
            intensity: 0.6,
        }],
    };
    let mut renderer = Renderer::new();
    renderer.render_rgb(&k, &instances, &lighting, None).unwrap();
    let n = (k.width * k.height) as usize;
    let (mut raw, mut rgb) = (vec![0u16; n], vec![0u8; 3 * n]);
    apply_sensor_model(
        &real(),
        &k,
        CleanImages {
            depth: renderer.depth(),
            instance: renderer.ids(),
            rgb: renderer.rgb().unwrap(),
            object_of_instance: &[],
        },
        seed,
        &mut raw,
        &mut rgb,
    );
    let depth = raw.iter().map(|&d| f64::from(d) * k.depth_scale / 1000.0).collect();
    (luma(&rgb), depth)
}

fn intrinsics() -> Intrinsics {
    Intrinsics::from(&camera())
}

fn observe(grid: &AprilGrid, gray: &[u8]) -> Result<BoardView, ViewRejected> {
    let k = camera();
    let image = GrayImage {
        pixels: gray,
        width: k.width as usize,
        height: k.height as usize,
    };
    observe_board(grid, &image, &intrinsics(), &ViewOptions::default())
}

#[test]
fn corners_within_a_third_of_a_pixel_from_30_to_70_degrees_and_03_to_09_m() {
    let grid = AprilGrid::default();
    let k = intrinsics();
    let mut worst: f64 = 0.0;
    let mut sum2 = 0.0;
    let mut count = 0;
    for (i, &tilt_deg) in [30.0f64, 45.0, 60.0, 70.0].iter().enumerate() {
        for (j, &distance) in [0.3, 0.6, 0.9].iter().enumerate() {
            let azimuth = 0.7 + 1.3 * (i * 3 + j) as f64;
            let truth = view(&grid, distance, tilt_deg.to_radians(), azimuth, 0.4 * j as f64);
            let (gray, _) = capture(&grid, &truth, (i * 3 + j) as u64);
            let seen = observe(&grid, &gray)
                .unwrap_or_else(|e| panic!("{tilt_deg}° at {distance} m: {e}"));
            for c in &seen.correspondences {
                let p = project(&k, &(truth * c.target)).unwrap();
                let e = (p - c.image).norm();
                worst = worst.max(e);
                sum2 += e * e;
                count += 1;
            }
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
    eprintln!("{count} corners: rms {rms:.3} px, worst {worst:.3} px");
    assert!(worst <= 0.3, "worst corner {worst:.3} px (rms {rms:.3})");
}
