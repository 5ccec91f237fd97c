//! Datasets in the BOP format: reading and writing scenes, images and annotations, and
//! generating synthetic training data.

pub mod bop;
pub mod generate;
pub mod labels;
pub mod render_scene;
pub mod results;
pub mod scene_folder;
