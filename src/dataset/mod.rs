//! Datasets in the BOP format: reading and writing scenes, images and annotations, checking
//! them, and generating synthetic training data and evaluation scenes.

pub mod bop;
pub mod check;
pub mod estimate_split;
pub mod eval_scenes;
pub mod generate;
pub mod labels;
pub mod models;
pub mod reader;
pub mod render_scene;
pub mod results;
pub mod scene_folder;
mod scene_runner;
