//! Datasets in the BOP format: reading and writing scenes, images and annotations.

pub mod bop;
pub mod check;
pub mod reader;
pub mod results;
