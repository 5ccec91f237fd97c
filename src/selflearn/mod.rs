//! Self-learning (the paper's Alg. 6): the robot labels its own images from confident
//! multi-view estimates and rearranges the scene between rounds. One labeling round through
//! the cell's views ([`round`], built on [`labeling`]); grasps planned from an object's
//! geometry ([`grasp`]) and pick-and-place onto the cell's placements ([`reconfigure`]).

pub mod audit;
pub mod grade;
pub mod grasp;
pub mod labeling;
pub mod occupancy;
pub mod reconfigure;
pub mod retrain;
pub mod round;
pub mod session;
