//! Self-learning (the paper's Alg. 6): the robot labels its own images from confident
//! multi-view estimates and rearranges the scene between rounds. One labeling round through
//! the cell's views ([`round`], built on [`labeling`]); pick-and-place onto the cell's
//! placements ([`reconfigure`], driving [`crate::pick`]).

pub mod grade;
pub mod labeling;
pub mod reconfigure;
pub mod retrain;
pub mod round;
pub mod session;
