//! Calibration: the target seen by the simulated camera, its corners and pose against the
//! renderer's truth, and the views a calibration refuses.

mod detection;
mod hand_eye;
