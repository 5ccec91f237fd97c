//! Pose hypotheses for known rigid objects from RGB-D segments (the paper's Alg. 2, and the
//! trimmed ICP and LCP score its scene search reuses).
//!
//! One module per stage, one result type per stage:
//!
//! | stage | entry point | result |
//! |---|---|---|
//! | frame + detection → segment | [`segment::extract_segment`] | [`segment::Segment`] |
//! | clean the segment | [`cloud::PointCloud::voxel_downsample`], [`cloud::PointCloud::estimate_normals`], [`cloud::PointCloud::remove_statistical_outliers`], [`plane::fit_plane_ransac`] | [`cloud::PointCloud`], [`cloud::OutlierRemoval`], [`plane::PlaneFit`] |
//! | prepare the model (once per object) | [`model::ModelIndex::new`], [`super4pcs::PairTable::new`] | [`model::ModelIndex`], [`super4pcs::PairTable`] |
//! | candidates | [`super4pcs::match_segment`] | [`super4pcs::MatchResult`] |
//! | hypotheses | [`cluster::cluster_candidates`] | [`cluster::Clustering`] |
//! | refine | [`icp::trimmed_icp`] | [`icp::IcpResult`] |
//! | score | [`lcp::lcp`] | `f64` |
//! | all of it for one object (Alg. 2) / the single-object baseline | [`hypotheses::object_hypotheses`] / [`hypotheses::single_object_pose`] | [`hypotheses::ObjectHypotheses`] / [`hypotheses::SinglePose`] |
//! | evaluate (Table 1) | [`report::hypothesis_report`] | [`report::HypothesisReport`] |
//!
//! Frames: segments are in the camera optical frame, models in their mesh frame, and every
//! pose is `T_camera_model` (maps model points into the camera frame). Units: metres, radians.
//!
//! ```
//! use nalgebra::{Isometry3, Point3, Vector3};
//! use physcell::pose::{cloud::PointCloud, icp, lcp, model::ModelIndex};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // A 10 cm square plate in its own frame, normals +z.
//! let pts: Vec<Point3<f64>> = (0..400)
//!     .map(|i| Point3::new((i % 20) as f64 * 0.005, (i / 20) as f64 * 0.005, 0.0))
//!     .collect();
//! let model = ModelIndex::new(&PointCloud::with_normals(pts.clone(), vec![Vector3::z(); 400])?)?;
//! let truth = Isometry3::translation(0.0, 0.0, 0.6);
//! let seen: Vec<Point3<f64>> = pts.iter().map(|p| truth * p).collect();
//! assert_eq!(lcp::lcp(&model, &seen, &truth, 0.005), 1.0);
//!
//! let start = Isometry3::translation(0.0, 0.0, 0.605);
//! let mut ws = icp::IcpWorkspace::new();
//! let refined = icp::trimmed_icp(&model, &seen, &start, &icp::IcpOptions::default(), &mut ws)?;
//! assert!((refined.transform.translation.vector.z - 0.6).abs() < 1e-6);
//! # Ok(())
//! # }
//! ```

pub mod cloud;
pub mod cluster;
mod grid;
pub mod hypotheses;
pub mod icp;
mod invariant_grid;
pub mod kdtree;
pub mod lcp;
pub mod model;
pub mod plane;
pub mod report;
pub mod rigid;
pub mod segment;
pub mod shape_symmetry;
pub mod super4pcs;
pub mod surface;
