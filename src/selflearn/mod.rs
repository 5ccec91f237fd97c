//! Self-learning (the paper's Alg. 6): the robot labels its own images from confident
//! multi-view estimates. So far: one labeling round through the cell's views ([`round`],
//! built on [`labeling`]) and grasps planned from an object's geometry ([`grasp`]);
//! executing pick-and-place (the gripper holding the object in the physics world),
//! retraining and the daemon's sessions are still to come.

pub mod grasp;
pub mod labeling;
pub mod round;
