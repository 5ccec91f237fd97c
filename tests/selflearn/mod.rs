//! Tests of self-learning: grasps, labeling, pick-and-place and sessions (`src/selflearn`).

mod grasp;
mod labeling;
mod reconfigure;
mod session;
