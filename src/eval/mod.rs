//! Scoring pose estimates against ground truth, as the paper's Table 4 and the BOP benchmark
//! do: per instance (estimates matched one-to-one to annotated instances of the same object)
//! the symmetry-aware rotation and translation errors, ADD-S and VSD; means per dependency
//! category and overall; overlay images of the estimates.
//!
//! - `metrics`: rotation (geodesic and roll/pitch/yaw), translation and ADD-S errors.
//! - `vsd`: the Visible Surface Discrepancy.
//! - `matching`: one-to-one matching of estimates to instances.
//! - [`report`]: means per category, JSON and the markdown table.
//! - [`overlay`]: models drawn at the estimated poses over the colour image.
//! - `run`: all of it over a BOP dataset and a results CSV.
//! - [`confidence`]: the precision of a detector's scores, and a calibrated threshold.

pub mod average_precision;
pub mod confidence;
pub mod detector;
pub mod draw_detections;
mod matching;
mod metrics;
pub mod missed;
pub mod overlay;
pub mod report;
mod run;
mod vsd;

pub use report::{EvalReport, InstanceScore, Summary, instances_csv, markdown_table};
pub use run::{
    EvalError, EvalJob, EvalOptions, Evaluation, MatchingRule, SHAPE_TOLERANCE, SymmetrySource,
};
