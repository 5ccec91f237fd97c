//! `sim/cell.toml`: what the cell is made of.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Vector3};
use serde::Deserialize;

use super::calib::{CameraIntrinsics, load_camera, load_pose_file};
use super::error::{Checker, ConfigError, read_toml};
use super::paths::{normalize_lexically, resolve_beside};
use crate::geometry::{isometry_from_xyz_rpy, look_at};

/// A limit given once for all joints or once per joint.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum PerJoint {
    /// The same value for every joint.
    All(f64),
    /// One value per joint, in the order of the arm's joints.
    Each(Vec<f64>),
}

impl PerJoint {
    /// The value for joint `i` of `n`; `None` if a per-joint list has the wrong length.
    pub fn expand(&self, n: usize) -> Option<Vec<f64>> {
        match self {
            PerJoint::All(v) => Some(vec![*v; n]),
            PerJoint::Each(v) if v.len() == n => Some(v.clone()),
            PerJoint::Each(_) => None,
        }
    }

    fn values(&self) -> Vec<f64> {
        match self {
            PerJoint::All(v) => vec![*v],
            PerJoint::Each(v) => v.clone(),
        }
    }
}

/// `[robot]`: the arm and its named links.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// URDF file, relative to the cell file.
    pub urdf: PathBuf,
    /// The tool flange link (camera and gripper hang off it).
    pub flange_link: String,
    /// The gripper's tool centre point link.
    pub tool_link: String,
    /// The gripper's driving finger joint.
    pub gripper_joint: String,
    /// The arm's home configuration (rad), one value per arm joint.
    pub home: Vec<f64>,
    /// Where the URDF's `package://` meshes are: package name → folder, relative to the cell
    /// file (looked at before `ROS_PACKAGE_PATH`, `AMENT_PREFIX_PATH` and the folders above
    /// the URDF).
    #[serde(default)]
    pub packages: std::collections::BTreeMap<String, PathBuf>,
}

/// `[motion]`: limits for trajectory generation and the control loop.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    /// Fraction of the URDF velocity limits used for planning, in (0, 1].
    #[serde(default = "default_velocity_scale")]
    pub velocity_scale: f64,
    /// Acceleration limit, rad/s², for all joints or per joint.
    pub max_acceleration: PerJoint,
    /// Jerk limit, rad/s³, for all joints or per joint.
    pub max_jerk: PerJoint,
    /// Control loop rate of the (simulated) arm, Hz.
    #[serde(default = "default_control_rate")]
    pub control_rate_hz: f64,
    /// A streamed command older than this stops the arm, s.
    #[serde(default = "default_watchdog")]
    pub watchdog_timeout_s: f64,
}

fn default_velocity_scale() -> f64 {
    0.5
}
fn default_control_rate() -> f64 {
    500.0
}
fn default_watchdog() -> f64 {
    0.1
}

/// Kind of resting surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceKind {
    /// A flat table top.
    Table,
    /// An open-top bin: the extent is its inner floor, walls of `wall_height` around it.
    Bin,
    /// A shelf compartment opening towards the surface frame's −x (back wall at +x, sides, a
    /// top board `wall_height` above the floor).
    Shelf,
}

/// `[surface]`: where objects rest. Its pose is a calibration result (`surface.toml`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceConfig {
    /// The surface's kind.
    pub kind: SurfaceKind,
    /// Usable extent along the surface frame's x and y, metres (objects are placed inside).
    pub extent: [f64; 2],
    /// Thickness of the slab below the top face (and of bin walls and shelf boards), metres.
    pub thickness: f64,
    /// Inner height of bin walls or of the shelf compartment, m (bin and shelf only).
    #[serde(default)]
    pub wall_height: Option<f64>,
}

/// `[[obstacles]]`: static boxes the arm must avoid.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Name used in collision reports.
    pub name: String,
    /// Full box size x, y, z in metres.
    pub size: [f64; 3],
    /// Box centre in the world frame, metres.
    pub position: [f64; 3],
    /// Box orientation, roll-pitch-yaw in radians.
    #[serde(default)]
    pub rpy: [f64; 3],
}

/// `[[viewpoints]]`: a named camera pose the arm must reach.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewpointConfig {
    /// Name (`top`, `left`, ...), unique in the cell.
    pub name: String,
    /// Camera optical centre in the world frame, metres.
    pub position: [f64; 3],
    /// World point the optical axis passes through.
    pub look_at: [f64; 3],
    /// Direction the image's up (−y) should point to, as far as possible. Default world +z.
    #[serde(default = "default_up")]
    pub up: [f64; 3],
}

fn default_up() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

/// `[[placements]]`: a spot on the resting surface where self-learning's pick-and-place puts
/// an object down.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacementConfig {
    /// Name, unique in the cell.
    pub name: String,
    /// x, y in the surface frame (from the surface's top centre), metres; inside the extent.
    pub position: [f64; 2],
}

/// `[pick]`: how the daemon's `pick` request perceives and checks.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickConfig {
    /// The latest estimate is picked from when it is younger than this and nothing has moved
    /// since (no pick, gripper or self-learning job); else the pick estimates first, s.
    #[serde(default = "default_max_estimate_age")]
    pub max_estimate_age_s: f64,
    /// An estimated object below this score is estimated again before it is picked, in
    /// [0, 1].
    #[serde(default = "default_min_pick_score")]
    pub min_score: f64,
    /// The view a pick estimates from when the request names none. Absent: the view the
    /// object was last seen from, then the view that looks most directly at where it was
    /// (the first view when it was never seen).
    #[serde(default)]
    pub view: Option<String>,
    /// A placed object re-estimated farther than this from its release pose (in the surface
    /// plane) is `not at placement`, m.
    #[serde(default = "default_placement_tolerance")]
    pub placement_tolerance_m: f64,
}

impl Default for PickConfig {
    fn default() -> Self {
        PickConfig {
            max_estimate_age_s: default_max_estimate_age(),
            min_score: default_min_pick_score(),
            view: None,
            placement_tolerance_m: default_placement_tolerance(),
        }
    }
}

fn default_max_estimate_age() -> f64 {
    30.0
}
fn default_min_pick_score() -> f64 {
    0.5
}
fn default_placement_tolerance() -> f64 {
    0.03
}

/// `[sim]`: the simulated world's physics and camera.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Sensor domain of the simulated camera (relative to the cell file).
    #[serde(default = "default_domain")]
    pub camera_domain: PathBuf,
    /// Sensor domain training images are rendered in (relative to the cell file): a clean
    /// sensor and the lighting and material ranges that `physics-lit` datasets sample from.
    #[serde(default = "default_training_domain")]
    pub training_domain: PathBuf,
    /// Gravity along world −z, m/s².
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// Physics integration step, s.
    #[serde(default = "default_timestep")]
    pub timestep: f64,
    /// Linear damping of objects, 1/s.
    #[serde(default = "default_linear_damping")]
    pub linear_damping: f64,
    /// Angular damping of objects, 1/s.
    #[serde(default = "default_angular_damping")]
    pub angular_damping: f64,
    /// The calibration folder whose `hand_eye.toml` and `surface.toml` place the simulated
    /// camera on the flange and the simulated surface (relative to the cell file; default:
    /// the cell's own `calibration`). A cell whose own calibration is to be measured points
    /// this at the folder that stays the simulator's truth.
    #[serde(default)]
    pub hardware_calibration: Option<PathBuf>,
    /// How far the simulated camera and surface are moved from that calibration, so that
    /// calibrating the cell has an error to find (none by default).
    #[serde(default)]
    pub calibration_error: Option<CalibrationError>,
    /// A calibration board lying on the simulated surface, so that a running daemon can be
    /// calibrated (`physcell client calib`; `physcell calib` lays its own): `{}` lays the
    /// built-in board at the surface's centre. Objects dropped with it do not rest on it:
    /// calibrate an empty surface (`[daemon] sim_objects = 0`).
    #[serde(default)]
    pub calibration_board: Option<SimBoard>,
}

/// `[sim] calibration_board`: which board lies on the simulated surface, and how.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimBoard {
    /// Its geometry file (`physcell calib target` writes one; relative to the cell file);
    /// default: the built-in board.
    #[serde(default)]
    pub target: Option<PathBuf>,
    /// Turned about the surface's normal, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
}

/// `[sim] calibration_error`: a seeded error of given sizes, in random directions, between
/// the simulated hardware and the calibration it is placed by.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationError {
    /// The camera's offset on the flange, mm.
    #[serde(default)]
    pub hand_eye_mm: f64,
    /// The camera's rotation on the flange, degrees.
    #[serde(default)]
    pub hand_eye_deg: f64,
    /// The surface's offset along its normal, mm.
    #[serde(default)]
    pub surface_height_mm: f64,
    /// The surface's tilt, degrees.
    #[serde(default)]
    pub surface_tilt_deg: f64,
    /// Draws the directions.
    #[serde(default)]
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            camera_domain: default_domain(),
            training_domain: default_training_domain(),
            gravity: default_gravity(),
            timestep: default_timestep(),
            linear_damping: default_linear_damping(),
            angular_damping: default_angular_damping(),
            hardware_calibration: None,
            calibration_error: None,
            calibration_board: None,
        }
    }
}

fn default_domain() -> PathBuf {
    PathBuf::from("domains/real.toml")
}
fn default_training_domain() -> PathBuf {
    PathBuf::from("domains/synthetic.toml")
}
fn default_gravity() -> f64 {
    9.81
}
fn default_timestep() -> f64 {
    1.0 / 240.0
}
fn default_linear_damping() -> f64 {
    0.2
}
fn default_angular_damping() -> f64 {
    0.5
}

/// `[daemon]`: what `physcelld` runs on this cell.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// Hardware backend of the arm, gripper and camera. Only `"sim"` exists: the simulated
    /// arm, gripper, camera and world (a hardware driver is another implementation of the
    /// same traits).
    #[serde(default = "default_backend")]
    pub backend: String,
    /// Id of the wrist camera in service names and recordings.
    #[serde(default = "default_camera_id")]
    pub camera_id: String,
    /// Frames published per second.
    #[serde(default = "default_frame_rate")]
    pub frame_rate_hz: f64,
    /// The detector: `onnx:PATH` (relative to the cell file) or `sim-mask` (the simulator's
    /// visible masks, to run the pose stages alone).
    #[serde(default = "default_detector")]
    pub detector: String,
    /// Where recordings go (relative to the cell file).
    #[serde(default = "default_recordings")]
    pub recordings: PathBuf,
    /// Objects the simulated world drops on the surface at start.
    #[serde(default = "default_sim_objects")]
    pub sim_objects: usize,
    /// Seed of the simulated world (drop, lighting, sensor noise) and of the search.
    #[serde(default)]
    pub seed: u64,
    /// Joint-state samples per second written to recordings (the shared-memory service
    /// runs at the control rate).
    #[serde(default = "default_record_joint_rate")]
    pub record_joint_rate_hz: f64,
    /// The anytime mode: each estimate publishes the best scene found within this many
    /// seconds from the frame (detection included). Absent (default): the deterministic
    /// mode, a fixed amount of work per estimate, which replay reproduces exactly.
    #[serde(default)]
    pub estimate_budget_s: Option<f64>,
    /// The Foxglove WebSocket server (`host:port`; `"off"` for none). Default
    /// `127.0.0.1:8765`: loopback, so that another host sees the cell only when its file says
    /// so. Port 0 takes a free one (the status says which).
    #[serde(default = "default_live_view")]
    pub live_view: String,
    /// How recordings encode their messages: `physcell` (Foxglove's schemas; the default) or
    /// `ros2` (ROS 2 messages in CDR, for `ros2 bag` and ROS 2 bag libraries). A `record
    /// start` request may choose otherwise.
    #[serde(default)]
    pub recording_profile: super::recording::Profile,
    /// How recordings store images: `raw` (exact; the default), `png` (lossless colour) or
    /// `jpeg` (the smallest); depth is a millimetre PNG when compressed.
    #[serde(default)]
    pub recording_images: super::recording::ImageStorage,
    /// JPEG quality (1–100) of `jpeg` recordings.
    #[serde(default = "default_jpeg_quality")]
    pub recording_jpeg_quality: u8,
}

impl DaemonConfig {
    /// The live view's address; `None` when it is off. (Validated at load.)
    pub fn live_view_address(&self) -> Option<std::net::SocketAddr> {
        (self.live_view != "off")
            .then(|| self.live_view.parse().ok())
            .flatten()
    }
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            backend: default_backend(),
            camera_id: default_camera_id(),
            frame_rate_hz: default_frame_rate(),
            detector: default_detector(),
            recordings: default_recordings(),
            sim_objects: default_sim_objects(),
            seed: 0,
            record_joint_rate_hz: default_record_joint_rate(),
            estimate_budget_s: None,
            live_view: default_live_view(),
            recording_profile: Default::default(),
            recording_images: Default::default(),
            recording_jpeg_quality: default_jpeg_quality(),
        }
    }
}

fn default_jpeg_quality() -> u8 {
    85
}

fn default_live_view() -> String {
    "127.0.0.1:8765".into()
}
fn default_backend() -> String {
    "sim".into()
}
fn default_camera_id() -> String {
    "wrist".into()
}
fn default_frame_rate() -> f64 {
    30.0
}
fn default_detector() -> String {
    "onnx:detector/segmenter.onnx".into()
}
fn default_recordings() -> PathBuf {
    PathBuf::from("recordings")
}
fn default_sim_objects() -> usize {
    4
}
fn default_record_joint_rate() -> f64 {
    50.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CellFile {
    name: String,
    calibration: PathBuf,
    objects: PathBuf,
    robot: RobotConfig,
    motion: MotionConfig,
    surface: SurfaceConfig,
    #[serde(default)]
    obstacles: Vec<ObstacleConfig>,
    viewpoints: Vec<ViewpointConfig>,
    #[serde(default)]
    placements: Vec<PlacementConfig>,
    #[serde(default)]
    sim: SimConfig,
    #[serde(default)]
    daemon: DaemonConfig,
    #[serde(default)]
    pick: PickConfig,
}

/// A parsed and validated cell description with its calibration.
///
/// Paths are resolved (relative to the cell file) and lexically normalised.
#[derive(Debug, Clone)]
pub struct CellConfig {
    /// The cell file this came from.
    pub path: PathBuf,
    /// Cell name; names the shared-memory services (`physcell/<name>/...`).
    pub name: String,
    /// The robot section, with `urdf` resolved.
    pub robot: RobotConfig,
    /// Motion limits.
    pub motion: MotionConfig,
    /// Resting surface.
    pub surface: SurfaceConfig,
    /// `T_world_surface`, from `calibration/surface.toml`.
    pub surface_pose: Isometry3<f64>,
    /// Static obstacles.
    pub obstacles: Vec<ObstacleConfig>,
    /// Viewpoints as configured.
    pub viewpoints: Vec<ViewpointConfig>,
    /// `T_world_camera` for each viewpoint, same order as `viewpoints`.
    pub viewpoint_poses: Vec<Isometry3<f64>>,
    /// Where pick-and-place puts objects down.
    pub placements: Vec<PlacementConfig>,
    /// Calibration folder.
    pub calibration_dir: PathBuf,
    /// Camera intrinsics from `calibration/camera.toml`.
    pub camera: CameraIntrinsics,
    /// `T_flange_camera` (optical frame), from `calibration/hand_eye.toml`.
    pub hand_eye: Isometry3<f64>,
    /// Where the simulated camera really is on the flange and the simulated surface really
    /// lies: `[sim] hardware_calibration`'s files moved by `[sim] calibration_error`; the
    /// cell's own calibration when neither is set.
    pub sim_hardware: SimHardware,
    /// Object library folder.
    pub objects_dir: PathBuf,
    /// Simulated world settings, with `camera_domain` resolved.
    pub sim: SimConfig,
    /// Daemon settings, with `recordings` resolved and an `onnx:` detector path resolved.
    pub daemon: DaemonConfig,
    /// How the daemon's `pick` request perceives and checks.
    pub pick: PickConfig,
}

/// Loads `cell.toml` and the calibration it names, validating every value.
pub fn load_cell_config(path: &Path) -> Result<CellConfig, ConfigError> {
    let path = normalize_lexically(path);
    let file: CellFile = read_toml(&path)?;
    let c = Checker { path: &path };

    if !valid_cell_name(&file.name) {
        return Err(ConfigError::invalid(
            &path,
            "name",
            &file.name,
            "must be 1-64 characters of a-z, 0-9, '-' or '_' (it names IPC services)",
        ));
    }
    validate_motion(&c, &file.motion)?;
    c.finite_all("robot.home", &file.robot.home)?;
    for (i, v) in file.surface.extent.iter().enumerate() {
        c.positive(&format!("surface.extent[{i}]"), *v)?;
    }
    c.positive("surface.thickness", file.surface.thickness)?;
    match (file.surface.kind, file.surface.wall_height) {
        (SurfaceKind::Table, Some(h)) => {
            return Err(ConfigError::invalid(
                &path,
                "surface.wall_height",
                h,
                "only bins and shelves have walls",
            ));
        }
        (SurfaceKind::Bin | SurfaceKind::Shelf, None) => {
            return Err(ConfigError::invalid(
                &path,
                "surface.wall_height",
                "(missing)",
                "a bin or shelf needs its inner height",
            ));
        }
        (_, Some(h)) => {
            c.positive("surface.wall_height", h)?;
        }
        (SurfaceKind::Table, None) => {}
    }
    for (i, o) in file.obstacles.iter().enumerate() {
        for (k, v) in o.size.iter().enumerate() {
            c.positive(&format!("obstacles[{i}].size[{k}]"), *v)?;
        }
        c.finite_all(&format!("obstacles[{i}].position"), &o.position)?;
        c.finite_all(&format!("obstacles[{i}].rpy"), &o.rpy)?;
    }
    let viewpoint_poses = validate_viewpoints(&path, &file.viewpoints)?;
    validate_placements(&path, &file.placements, file.surface.extent)?;
    c.positive("sim.gravity", file.sim.gravity)?;
    let dt = c.positive("sim.timestep", file.sim.timestep)?;
    if dt > 0.05 {
        return Err(ConfigError::invalid(
            &path,
            "sim.timestep",
            dt,
            "must be <= 0.05 s for stable contacts",
        ));
    }
    for (f, v) in [
        ("sim.linear_damping", file.sim.linear_damping),
        ("sim.angular_damping", file.sim.angular_damping),
    ] {
        if c.finite(f, v)? < 0.0 {
            return Err(ConfigError::invalid(&path, f, v, "must be >= 0"));
        }
    }
    let mut sim = file.sim;
    sim.camera_domain = resolve_beside(&path, &sim.camera_domain);
    sim.training_domain = resolve_beside(&path, &sim.training_domain);
    validate_sim_board(&c, &mut sim)?;

    let daemon = validate_daemon(&path, file.daemon)?;
    validate_pick(&c, &file.pick, &file.viewpoints)?;

    let calibration_dir = resolve_beside(&path, &file.calibration);
    let camera = load_camera(&calibration_dir.join("camera.toml"))?;
    let hand_eye = load_pose_file(&calibration_dir.join("hand_eye.toml"))?;
    let surface_pose = load_pose_file(&calibration_dir.join("surface.toml"))?;
    let sim_hardware = sim_hardware(&path, &mut sim, hand_eye, surface_pose)?;

    let mut robot = file.robot;
    robot.urdf = resolve_beside(&path, &robot.urdf);
    for folder in robot.packages.values_mut() {
        *folder = resolve_beside(&path, folder);
    }
    Ok(CellConfig {
        objects_dir: resolve_beside(&path, &file.objects),
        path,
        name: file.name,
        robot,
        motion: file.motion,
        surface: file.surface,
        surface_pose,
        obstacles: file.obstacles,
        viewpoints: file.viewpoints,
        viewpoint_poses,
        placements: file.placements,
        calibration_dir,
        camera,
        hand_eye,
        sim_hardware,
        sim,
        daemon,
        pick: file.pick,
    })
}

/// Resolves `[sim] calibration_board`'s target file, refusing one that is not there (the
/// simulated cell reads it when it starts; the configuration does not know the format).
fn validate_sim_board(c: &Checker, sim: &mut SimConfig) -> Result<(), ConfigError> {
    let Some(board) = &mut sim.calibration_board else {
        return Ok(());
    };
    c.finite("sim.calibration_board.yaw_deg", board.yaw_deg)?;
    if let Some(target) = &mut board.target {
        *target = resolve_beside(c.path, target);
        if !target.is_file() {
            return Err(ConfigError::invalid(
                c.path,
                "sim.calibration_board.target",
                target.display(),
                "no such file (`physcell calib target --out board.pdf` writes board.toml)",
            ));
        }
    }
    Ok(())
}

/// The simulated camera's mount and surface pose (see [`CellConfig::sim_hardware`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimHardware {
    /// `T_flange_camera` of the simulated camera.
    pub hand_eye: Isometry3<f64>,
    /// `T_world_surface` of the simulated surface.
    pub surface_pose: Isometry3<f64>,
}

fn sim_hardware(
    path: &Path,
    sim: &mut SimConfig,
    hand_eye: Isometry3<f64>,
    surface_pose: Isometry3<f64>,
) -> Result<SimHardware, ConfigError> {
    let mut hardware = SimHardware {
        hand_eye,
        surface_pose,
    };
    if let Some(dir) = &mut sim.hardware_calibration {
        *dir = resolve_beside(path, dir);
        hardware.hand_eye = load_pose_file(&dir.join("hand_eye.toml"))?;
        hardware.surface_pose = load_pose_file(&dir.join("surface.toml"))?;
    }
    if let Some(e) = sim.calibration_error {
        let c = Checker { path };
        for (field, v) in [
            ("sim.calibration_error.hand_eye_mm", e.hand_eye_mm),
            ("sim.calibration_error.hand_eye_deg", e.hand_eye_deg),
            (
                "sim.calibration_error.surface_height_mm",
                e.surface_height_mm,
            ),
            ("sim.calibration_error.surface_tilt_deg", e.surface_tilt_deg),
        ] {
            if !(0.0..=100.0).contains(&c.finite(field, v)?) {
                return Err(ConfigError::invalid(path, field, v, "must be in [0, 100]"));
            }
        }
        hardware = perturbed(hardware, &e);
    }
    Ok(hardware)
}

/// `hardware` moved by `e`: the camera by `hand_eye_mm` along a random direction (in the
/// flange frame) and `hand_eye_deg` about a random axis through its centre, the surface by
/// `surface_height_mm` along its normal and tilted by `surface_tilt_deg` about a random
/// horizontal axis through its centre.
fn perturbed(hardware: SimHardware, e: &CalibrationError) -> SimHardware {
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(e.seed);
    let unit = |rng: &mut rand_chacha::ChaCha8Rng| loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if let Some(u) = v.try_normalize(1e-3).filter(|_| v.norm() <= 1.0) {
            return u;
        }
    };
    let offset = unit(&mut rng) * (e.hand_eye_mm / 1000.0);
    let axis = unit(&mut rng);
    // Turned about the camera's own centre, then shifted: the two sizes are exactly the
    // translation and the rotation between the files' mount and the simulated one.
    let turn = UnitQuaternion::from_scaled_axis(axis * e.hand_eye_deg.to_radians());
    let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
    let tilt_axis = Vector3::new(azimuth.cos(), azimuth.sin(), 0.0);
    let surface_error = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, e.surface_height_mm / 1000.0),
        UnitQuaternion::from_scaled_axis(tilt_axis * e.surface_tilt_deg.to_radians()),
    );
    SimHardware {
        hand_eye: Translation3::from(offset) * hardware.hand_eye * turn,
        surface_pose: hardware.surface_pose * surface_error,
    }
}

fn validate_pick(
    c: &Checker,
    p: &PickConfig,
    viewpoints: &[ViewpointConfig],
) -> Result<(), ConfigError> {
    c.positive("pick.max_estimate_age_s", p.max_estimate_age_s)?;
    c.positive("pick.placement_tolerance_m", p.placement_tolerance_m)?;
    let score = c.finite("pick.min_score", p.min_score)?;
    if !(0.0..=1.0).contains(&score) {
        return Err(ConfigError::invalid(
            c.path,
            "pick.min_score",
            score,
            "must be in [0, 1]",
        ));
    }
    if let Some(view) = &p.view
        && !viewpoints.iter().any(|v| &v.name == view)
    {
        return Err(ConfigError::invalid(
            c.path,
            "pick.view",
            view,
            "names no [[viewpoints]] entry",
        ));
    }
    Ok(())
}

fn validate_daemon(path: &Path, mut d: DaemonConfig) -> Result<DaemonConfig, ConfigError> {
    let c = Checker { path };
    if d.backend != "sim" {
        return Err(ConfigError::invalid(
            path,
            "daemon.backend",
            &d.backend,
            "the only backend is \"sim\"",
        ));
    }
    let rate = c.positive("daemon.frame_rate_hz", d.frame_rate_hz)?;
    if rate > 120.0 {
        return Err(ConfigError::invalid(
            path,
            "daemon.frame_rate_hz",
            rate,
            "must be <= 120",
        ));
    }
    c.positive("daemon.record_joint_rate_hz", d.record_joint_rate_hz)?;
    if let Some(budget) = d.estimate_budget_s {
        c.positive("daemon.estimate_budget_s", budget)?;
    }
    let camera_ok = !d.camera_id.is_empty()
        && d.camera_id
            .chars()
            .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_');
    if !camera_ok {
        return Err(ConfigError::invalid(
            path,
            "daemon.camera_id",
            &d.camera_id,
            "use letters, digits, '-' and '_'",
        ));
    }
    if let Some(model) = d.detector.strip_prefix("onnx:") {
        d.detector = format!("onnx:{}", resolve_beside(path, Path::new(model)).display());
    } else if d.detector != "sim-mask" {
        return Err(ConfigError::invalid(
            path,
            "daemon.detector",
            &d.detector,
            "must be onnx:PATH or sim-mask",
        ));
    }
    d.recordings = resolve_beside(path, &d.recordings);
    if d.live_view != "off" && d.live_view.parse::<std::net::SocketAddr>().is_err() {
        return Err(ConfigError::invalid(
            path,
            "daemon.live_view",
            &d.live_view,
            "give host:port with a numeric host (\"127.0.0.1:8765\", \"0.0.0.0:8765\") or \"off\"",
        ));
    }
    if !(1..=100).contains(&d.recording_jpeg_quality) {
        return Err(ConfigError::invalid(
            path,
            "daemon.recording_jpeg_quality",
            d.recording_jpeg_quality,
            "must be 1 to 100",
        ));
    }
    Ok(d)
}

fn valid_cell_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .chars()
            .all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '-' || ch == '_')
}

fn validate_motion(c: &Checker, m: &MotionConfig) -> Result<(), ConfigError> {
    let scale = c.finite("motion.velocity_scale", m.velocity_scale)?;
    if !(scale > 0.0 && scale <= 1.0) {
        return Err(ConfigError::invalid(
            c.path,
            "motion.velocity_scale",
            scale,
            "must be in (0, 1]",
        ));
    }
    for (name, limit) in [
        ("motion.max_acceleration", &m.max_acceleration),
        ("motion.max_jerk", &m.max_jerk),
    ] {
        for (i, v) in limit.values().iter().enumerate() {
            c.positive(&format!("{name}[{i}]"), *v)?;
        }
    }
    let rate = c.positive("motion.control_rate_hz", m.control_rate_hz)?;
    if !(10.0..=10_000.0).contains(&rate) {
        return Err(ConfigError::invalid(
            c.path,
            "motion.control_rate_hz",
            rate,
            "must be in 10..=10000",
        ));
    }
    c.positive("motion.watchdog_timeout_s", m.watchdog_timeout_s)?;
    Ok(())
}

fn validate_viewpoints(
    path: &Path,
    views: &[ViewpointConfig],
) -> Result<Vec<Isometry3<f64>>, ConfigError> {
    let c = Checker { path };
    if views.is_empty() {
        return Err(ConfigError::invalid(
            path,
            "viewpoints",
            "[]",
            "at least one viewpoint is needed",
        ));
    }
    let mut poses = Vec::with_capacity(views.len());
    for (i, v) in views.iter().enumerate() {
        if views[..i].iter().any(|w| w.name == v.name) {
            return Err(ConfigError::invalid(
                path,
                format!("viewpoints[{i}].name"),
                &v.name,
                "duplicate viewpoint name",
            ));
        }
        c.finite_all(&format!("viewpoints[{i}].position"), &v.position)?;
        c.finite_all(&format!("viewpoints[{i}].look_at"), &v.look_at)?;
        c.finite_all(&format!("viewpoints[{i}].up"), &v.up)?;
        let pose = look_at(
            Vector3::from(v.position),
            Vector3::from(v.look_at),
            Vector3::from(v.up),
        )
        .ok_or_else(|| {
            ConfigError::invalid(
                path,
                format!("viewpoints[{i}].look_at"),
                format!("{:?}", v.look_at),
                "must differ from position",
            )
        })?;
        poses.push(pose);
    }
    Ok(poses)
}

fn validate_placements(
    path: &Path,
    placements: &[PlacementConfig],
    extent: [f64; 2],
) -> Result<(), ConfigError> {
    let c = Checker { path };
    for (i, p) in placements.iter().enumerate() {
        if placements[..i].iter().any(|q| q.name == p.name) {
            return Err(ConfigError::invalid(
                path,
                format!("placements[{i}].name"),
                &p.name,
                "duplicate placement name",
            ));
        }
        c.finite_all(&format!("placements[{i}].position"), &p.position)?;
        for (k, (&v, &e)) in p.position.iter().zip(&extent).enumerate() {
            if v.abs() > e / 2.0 {
                return Err(ConfigError::invalid(
                    path,
                    format!("placements[{i}].position[{k}]"),
                    v,
                    format!(
                        "outside the surface extent (±{} m from its centre)",
                        e / 2.0
                    ),
                ));
            }
        }
    }
    Ok(())
}

impl ObstacleConfig {
    /// The box centre pose in the world frame.
    pub fn pose(&self) -> Isometry3<f64> {
        isometry_from_xyz_rpy(self.position, self.rpy)
    }
}
