//! Self-learning (the paper's Alg. 6): the robot labels its own images from confident
//! multi-view estimates. So far: one labeling round through the cell's views ([`round`],
//! built on [`labeling`]); pick-and-place reconfiguration, retraining and the daemon's
//! sessions are still to come.

pub mod labeling;
pub mod round;
