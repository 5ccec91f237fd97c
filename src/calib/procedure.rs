//! A hand-eye calibration run on a cell: find the board, plan views of it from well-spread
//! directions, move there (collision-checked, jerk-limited), capture, and solve — the two
//! closed forms compared, then the joint refinement by reprojection error.
//!
//! It drives the cell through the [`Arm`] and [`Camera`] traits only, so the same run
//! calibrates the simulated cell and a real one.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::board::{BoardView, ViewOptions, ViewRejected, depth_scale_ratio, luma, observe_board};
use super::corners::GrayImage;
use super::hand_eye::{self, HandEyeError, Method, Station};
use super::pnp::Intrinsics;
use super::refine::{self, JointSolution, RefineError, View};
use super::target::AprilGrid;
use crate::camera::Camera;
use crate::cell::Cell;
use crate::geometry::look_at;
use crate::robot::{Arm, IkOptions, IkSolver};

/// How far the board's distance by depth may be from its distance by PnP, as a fraction:
/// depth noise at 0.6 m is under 1 %, a tag size misread by a millimetre is 3 %.
pub const MAX_SCALE_ERROR: f64 = 0.03;

/// How the views are chosen. Defaults: 15 views 0.35–0.6 m from the board, 15–40° off its
/// normal, rolled up to ±30° about the optical axis — rotations about three axes, which AX =
/// XB needs, with the board whole in the image.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEyeOptions {
    /// Views to capture (accepted ones; refused views are replaced while candidates last).
    pub poses: usize,
    /// Camera distance to the board's centre, m.
    pub distance: [f64; 2],
    /// Angle off the board's normal, degrees.
    pub tilt_deg: [f64; 2],
    /// Largest roll about the optical axis, degrees.
    pub roll_deg: f64,
    /// Draws the views' directions.
    pub seed: u64,
    /// Which views are good enough.
    pub view: ViewOptions,
}

impl Default for HandEyeOptions {
    fn default() -> Self {
        HandEyeOptions {
            poses: 15,
            distance: [0.35, 0.6],
            tilt_deg: [15.0, 40.0],
            roll_deg: 30.0,
            seed: 1,
            view: ViewOptions::default(),
        }
    }
}

/// Why a run could not calibrate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// No view of the cell shows the board.
    #[error("the board is in no view of the cell ({0}): put it on the surface, in view of one")]
    BoardNotFound(String),
    /// The arm or camera failed.
    #[error("{0}")]
    Device(String),
    /// Too few views were accepted.
    #[error("{accepted} of {wanted} views accepted ({tried} tried): {reasons}")]
    TooFewViews {
        /// Views accepted.
        accepted: usize,
        /// Views wanted.
        wanted: usize,
        /// Views tried.
        tried: usize,
        /// Why the others were refused.
        reasons: String,
    },
    /// The board is not the size the target file says.
    #[error(
        "the target file's tags are {file_mm:.1} mm, but depth puts the board {ratio:.3}× as far \
         as its corners at that size do: measure a tag's black square on the print and set \
         tag_size_m (≈ {measured_mm:.1} mm)"
    )]
    TargetSize {
        /// The file's tag size, mm.
        file_mm: f64,
        /// Depth distance over PnP distance.
        ratio: f64,
        /// The tag size that would agree with depth, mm.
        measured_mm: f64,
    },
    /// The stations do not determine the hand-eye.
    #[error(transparent)]
    Stations(#[from] HandEyeError),
    /// The joint refinement failed.
    #[error("refinement: {0}")]
    Refine(#[from] RefineError),
}

/// One view the run tried.
#[derive(Debug, Clone)]
pub struct Capture {
    /// Arm joints where it was captured.
    pub joints: Vec<f64>,
    /// `T_base_flange` there (FK).
    pub base_flange: Isometry3<f64>,
    /// The board in the image, or why the view was refused.
    pub view: Result<BoardView, ViewRejected>,
    /// The board's distance by depth over its distance by PnP (see
    /// [`super::board::depth_scale_ratio`]); `None` without the board or depth.
    pub depth_ratio: Option<f64>,
    /// The grey image the board was looked for in, row-major, `size` = (width, height): for
    /// the overlays people check a run by.
    pub gray: Vec<u8>,
    /// Its size, pixels.
    pub size: (usize, usize),
}

/// A closed-form solution and how far it is from the refined one.
#[derive(Debug, Clone, Copy)]
pub struct ClosedForm {
    /// The method.
    pub method: Method,
    /// Its `T_flange_camera`.
    pub flange_camera: Isometry3<f64>,
    /// Its distance to the refined solution: m, rad.
    pub to_refined: (f64, f64),
}

/// What a run found.
#[derive(Debug, Clone)]
pub struct HandEyeRun {
    /// Every view tried, in order.
    pub captures: Vec<Capture>,
    /// The two closed forms.
    pub closed_forms: Vec<ClosedForm>,
    /// The joint refinement: the answer, with per-view residuals and spread.
    pub refined: JointSolution,
}

impl HandEyeRun {
    /// The accepted views' indices in [`Self::captures`], in the order the refinement's
    /// per-view residuals are.
    pub fn accepted(&self) -> Vec<usize> {
        (0..self.captures.len())
            .filter(|&i| self.captures[i].view.is_ok())
            .collect()
    }
}

/// Runs the calibration: the arm must be still and the board on the surface, in view of one
/// of the cell's views. `progress(done, wanted)` after each accepted view.
///
/// # Errors
/// See [`RunError`].
pub fn calibrate_hand_eye(
    cell: &Cell,
    arm: &dyn Arm,
    camera: &mut dyn Camera,
    grid: &AprilGrid,
    options: &HandEyeOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<HandEyeRun, RunError> {
    let k = Intrinsics::from(&cell.config.camera);
    let believed = cell.config.hand_eye;
    let mut captures = Vec::new();
    // Where the board is, roughly: from the first of the cell's views that sees it, through
    // the current (maybe wrong) hand-eye — a few centimetres off is plenty to aim views.
    let mut world_target = None;
    let mut tried_views = Vec::new();
    for view in &cell.views {
        let capture = move_and_capture(cell, arm, camera, grid, &view.joints, options)?;
        tried_views.push(match &capture.view {
            Ok(_) => format!("{}: seen", view.name),
            Err(e) => format!("{}: {e}", view.name),
        });
        if let Ok(seen) = &capture.view {
            // A board printed at another scale than the file says fits PnP as well, only at
            // another distance: depth tells, before a whole run is spent on it.
            if let Some(ratio) = capture.depth_ratio
                && (ratio - 1.0).abs() > MAX_SCALE_ERROR
            {
                return Err(RunError::TargetSize {
                    file_mm: grid.tag_size * 1000.0,
                    ratio,
                    measured_mm: grid.tag_size * ratio * 1000.0,
                });
            }
            world_target = Some(capture.base_flange * believed * seen.camera_target);
            break;
        }
    }
    let world_target =
        world_target.ok_or_else(|| RunError::BoardNotFound(tried_views.join("; ")))?;

    let ik = IkSolver::new(&cell.robot, cell.flange);
    let mut checker = cell.collision_checker();
    let home = cell.full_configuration(&cell.home);
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let centre = world_target * grid.centre();
    let normal = world_target.rotation * Vector3::z();
    let mut accepted = 0;
    let mut candidates = 0;
    // Candidates run out at 4× the views wanted: past that the cell cannot see the board
    // from enough places, and saying so beats looping.
    while accepted < options.poses && candidates < 4 * options.poses {
        let i = candidates;
        candidates += 1;
        let Some(camera_pose) = candidate_view(i, options, &centre.coords, &normal, &mut rng)
        else {
            continue;
        };
        let flange_goal = camera_pose * believed.inverse();
        let ik_options = IkOptions::default().with_seed(options.seed ^ i as u64);
        let solution = ik.solve(&cell.robot, &flange_goal, &home, &ik_options, |q| {
            checker.check(q).is_none()
        });
        if !solution.success {
            continue;
        }
        let joints = cell.arm_joints(&solution.q);
        let capture = match move_and_capture(cell, arm, camera, grid, &joints, options) {
            Ok(c) => c,
            // An unplannable move skips the view; a device failure ends the run.
            Err(RunError::Device(e)) if e.starts_with("plan:") => continue,
            Err(e) => return Err(e),
        };
        if capture.view.is_ok() {
            accepted += 1;
            progress(accepted, options.poses);
        }
        captures.push(capture);
    }
    let good: Vec<&Capture> = captures.iter().filter(|c| c.view.is_ok()).collect();
    if good.len() < 3 {
        let reasons: Vec<String> = captures
            .iter()
            .filter_map(|c| c.view.as_ref().err().map(ToString::to_string))
            .collect();
        return Err(RunError::TooFewViews {
            accepted: good.len(),
            wanted: options.poses,
            tried: captures.len(),
            reasons: if reasons.is_empty() {
                "the other candidate views were unreachable".into()
            } else {
                reasons.join("; ")
            },
        });
    }
    let stations: Vec<Station> = good
        .iter()
        .map(|c| Station {
            base_flange: c.base_flange,
            camera_target: c.view.as_ref().expect("accepted").camera_target,
        })
        .collect();
    let park = hand_eye::solve(&stations, Method::ParkMartin)?;
    let daniilidis = hand_eye::solve(&stations, Method::Daniilidis)?;
    let views: Vec<View> = good
        .iter()
        .map(|c| View {
            base_flange: c.base_flange,
            corners: c.view.as_ref().expect("accepted").correspondences.clone(),
        })
        .collect();
    let camera_targets: Vec<Isometry3<f64>> = stations.iter().map(|s| s.camera_target).collect();
    let y0 = refine::initial_target(&views, &park, &camera_targets);
    let refined = refine::refine(&k, &views, &park, &y0)?;
    let distance = |x: &Isometry3<f64>| {
        let d = x.inverse() * refined.flange_camera;
        (d.translation.vector.norm(), d.rotation.angle())
    };
    let closed_forms = [(Method::ParkMartin, park), (Method::Daniilidis, daniilidis)]
        .into_iter()
        .map(|(method, x)| ClosedForm {
            method,
            flange_camera: x,
            to_refined: distance(&x),
        })
        .collect();
    // Back home: the run leaves the arm where a cell's jobs start from.
    move_to(cell, arm, &cell.home)?;
    Ok(HandEyeRun {
        captures,
        closed_forms,
        refined,
    })
}

/// Candidate view `i`: azimuths by the golden angle (evenly spread whatever the count), tilts
/// and distances cycling through their ranges with a random jitter, rolls alternating sign.
fn candidate_view(
    i: usize,
    options: &HandEyeOptions,
    centre: &Vector3<f64>,
    normal: &Vector3<f64>,
    rng: &mut ChaCha8Rng,
) -> Option<Isometry3<f64>> {
    const GOLDEN_ANGLE: f64 = 2.399_963_229_728_653;
    let lerp = |r: [f64; 2], t: f64| r[0] + (r[1] - r[0]) * t;
    let azimuth = GOLDEN_ANGLE * i as f64 + rng.random_range(-0.2..0.2);
    let tilt = lerp(options.tilt_deg, ((i * 7) % 11) as f64 / 10.0).to_radians();
    let distance = lerp(options.distance, ((i * 3) % 5) as f64 / 4.0);
    let roll = options.roll_deg.to_radians()
        * if i.is_multiple_of(2) { 1.0 } else { -1.0 }
        * rng.random_range(0.3..1.0);
    // A frame on the board: z its normal, x any direction across it.
    let across = normal.cross(&Vector3::x()).try_normalize(1e-6)?;
    let other = normal.cross(&across);
    let dir = normal * tilt.cos() + (across * azimuth.cos() + other * azimuth.sin()) * tilt.sin();
    let eye = centre + dir * distance;
    // Image "up" away from the robot's base (the world origin), as the cell's own views
    // look: the wrist then stays in the pose it reaches best.
    let away = Vector3::new(centre.x, centre.y, 0.0)
        .try_normalize(1e-6)
        .unwrap_or(across);
    let pose = look_at(eye, *centre, away)?;
    Some(pose * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll))
}

/// The cell's views named `names`, in that order; every view when `names` is empty.
///
/// # Errors
/// A name the cell has no view of (the error lists the views it has).
pub(super) fn named_views<'a>(
    cell: &'a Cell,
    names: &[String],
) -> Result<Vec<&'a crate::cell::SolvedView>, RunError> {
    if names.is_empty() {
        return Ok(cell.views.iter().collect());
    }
    names
        .iter()
        .map(|name| {
            cell.view(name).ok_or_else(|| {
                RunError::Device(format!(
                    "no view {name:?}; the cell has {:?}",
                    cell.views.iter().map(|v| &v.name).collect::<Vec<_>>()
                ))
            })
        })
        .collect()
}

/// Moves the arm to `joints` (collision-checked, jerk-limited) and waits for it to rest.
pub(super) fn move_to(cell: &Cell, arm: &dyn Arm, joints: &[f64]) -> Result<(), RunError> {
    let here = arm.state().positions().to_vec();
    let mut planner = cell.planner();
    let trajectory = cell
        .plan_move(&mut planner, &here, joints)
        .map_err(|e| RunError::Device(format!("plan: {e}")))?;
    arm.follow(trajectory)
        .map_err(|e| RunError::Device(format!("arm: {e}")))?;
    Ok(())
}

/// The arm's measured joints and `T_base_flange` there (FK): where a frame captured now was
/// taken from. Calibration computes the camera's pose from these and the hand-eye it is
/// given, never from what the camera's frames report (which is the calibration in use).
pub(super) fn flange_at_rest(cell: &Cell, arm: &dyn Arm) -> (Vec<f64>, Isometry3<f64>) {
    let measured = arm.state().positions().to_vec();
    let pose = cell
        .robot
        .link_pose(&cell.full_configuration(&measured), cell.flange);
    (measured, pose)
}

/// Moves to `joints`, captures a frame and looks for the board in it.
pub(super) fn move_and_capture(
    cell: &Cell,
    arm: &dyn Arm,
    camera: &mut dyn Camera,
    grid: &AprilGrid,
    joints: &[f64],
    options: &HandEyeOptions,
) -> Result<Capture, RunError> {
    move_to(cell, arm, joints)?;
    let (measured, base_flange) = flange_at_rest(cell, arm);
    let frame = camera
        .capture()
        .map_err(|e| RunError::Device(format!("camera: {e}")))?;
    let gray = luma(&frame.rgb);
    let image = GrayImage {
        pixels: &gray,
        width: frame.intrinsics.width as usize,
        height: frame.intrinsics.height as usize,
    };
    let view = observe_board(grid, &image, &cell.config.camera, &options.view);
    let (width, height) = (image.width, image.height);
    let scale = frame.intrinsics.depth_scale / 1000.0;
    let depth_at = |u: f64, v: f64| {
        let (x, y) = (u.round(), v.round());
        if x < 0.0 || y < 0.0 || x >= width as f64 || y >= height as f64 {
            return None;
        }
        let raw = frame.depth[y as usize * width + x as usize];
        (raw > 0).then(|| f64::from(raw) * scale)
    };
    let depth_ratio = view
        .as_ref()
        .ok()
        .and_then(|v| depth_scale_ratio(v, depth_at));
    Ok(Capture {
        base_flange,
        joints: measured,
        view,
        depth_ratio,
        gray,
        size: (width, height),
    })
}
