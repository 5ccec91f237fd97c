//! Calibrating a cell: the camera's pose on the flange (hand-eye) from views of a target.
//!
//! - [`hand_eye`]: AX = XB from flange and target poses, two closed-form methods, and the
//!   refusal of station sets that cannot determine it.

pub mod hand_eye;
