//! Calibrating a cell: the camera's pose on the flange (hand-eye) from views of a target.
//!
//! | stage | entry point | result |
//! |---|---|---|
//! | the board | [`target::AprilGrid`] (`load`, `raster`, `pdf`) | its geometry, printable |
//! | its tags in an image | [`tags::detect_tags`] | ids and rough corners |
//! | AX = XB | [`hand_eye::solve`] | `T_flange_camera`, two closed forms |

pub mod hand_eye;
pub mod tags;
pub mod target;
