//! Perception: one RGB-D frame to the poses of the known objects in it — the paper's whole
//! pipeline after the camera, in one place.
//!
//! | stage | where |
//! |---|---|
//! | the facade: a detector and the pipeline of a library | [`Perceiver`] |
//! | named presets (the deterministic one, on a cell, anytime) | [`Settings`] |
//! | detection | [`crate::detect`] |
//! | resting surface, segments, hypotheses (Alg. 2) | [`crate::pose`], run by [`pipeline::estimate_image`] |
//! | scene search (Alg. 3–5) or the single-object baseline | [`crate::search`], run by [`pipeline::estimate_image`] |
//! | refusing physically impossible estimates (through the surface, off their own points) | [`plausibility`], run by [`pipeline::estimate_image`] |
//! | several views of a still scene → world poses (self-learning's labels) | [`multiview`] |
//! | seconds per stage | [`stage_times`] |
//!
//! Perception knows nothing of where frames come from (a camera, a recording, a dataset) or
//! where poses go (shared memory, a recording, a CSV): the daemon, replay, `physcell
//! estimate`, the demo and self-learning each hand it frames.

pub mod multiview;
mod perceiver;
pub mod pipeline;
pub mod plausibility;
mod settings;
pub mod stage_times;

pub use perceiver::{Perceived, Perceiver, PerceptionError};
pub use settings::{DETERMINISTIC_BASES, DETERMINISTIC_MIN_LCP, Settings};
