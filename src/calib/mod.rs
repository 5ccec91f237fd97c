//! Calibrating a cell: the camera's pose on the flange (hand-eye) from views of a target.
//!
//! | stage | entry point | result |
//! |---|---|---|
//! | the board | [`target::AprilGrid`] (`load`, `raster`, `pdf`) | its geometry, printable |
//! | its tags in an image | [`tags::detect_tags`] | ids and rough corners |
//! | sub-pixel corners | [`corners::refine_tag`] | corners from fitted edge lines |
//! | the board in a view | [`board::observe_board`] | correspondences and `T_camera_target`, or why the view is refused |
//! | a planar target's pose | [`pnp::planar_pose`] | homography, then Levenberg–Marquardt |
//! | AX = XB | [`hand_eye::solve`] | `T_flange_camera`, two closed forms |
//! | hand-eye and target together | [`refine::refine`] | both by reprojection error, with their spread |
//! | a calibration run on a cell | [`procedure::calibrate_hand_eye`] | views planned, captured, solved |
//! | a plane in depth | [`plane::fit_plane`] | RANSAC, then least squares on the inliers |
//! | the resting surface | [`surface::measure_surface`] | `T_world_surface` from views that agree |
//! | has the cell drifted? | [`check::check_calibration`] | how far apart views put the board's corners |
//! | writing a result | [`result_file::write_pose_file`] | atomically, with provenance, the old file kept |
//! | what a run reports | [`report::HandEyeReport`], [`report::SurfaceReport`], [`report::CheckReport`] | JSON, printed lines, the file's provenance |

pub mod board;
pub mod check;
pub mod corners;
pub mod hand_eye;
pub mod plane;
pub mod pnp;
pub mod procedure;
pub mod refine;
pub mod report;
pub mod result_file;
pub mod surface;
pub mod tags;
pub mod target;
