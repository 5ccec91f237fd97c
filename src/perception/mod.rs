//! Perception: one RGB-D frame to object poses.
pub mod pipeline;
pub mod stage_times;
