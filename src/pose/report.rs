//! The paper's Table 1: how close the candidate set and the clustered hypotheses come to the
//! true pose, under the selections the paper reports.

use nalgebra::{Isometry3, UnitQuaternion};
use thiserror::Error;

use super::cluster::Hypothesis;
use super::super4pcs::Candidate;

/// Rotation and translation error of one pose against the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseError {
    /// Rotation error in radians, under the report's rotation distance.
    pub rotation: f64,
    /// Distance between the translations, metres.
    pub translation: f64,
}

/// Errors of each Table 1 selection. Each row is one selected pose's rotation *and*
/// translation error, as the paper reports both columns for every row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HypothesisReport {
    /// All candidates: the one with the largest LCP (plain Super4PCS' answer).
    pub all_max_lcp: PoseError,
    /// All candidates: the one with the smallest rotation error.
    pub all_min_rotation: PoseError,
    /// All candidates: the one with the smallest translation error.
    pub all_min_translation: PoseError,
    /// Clustered hypotheses: the one with the largest LCP (not in the paper's table; what a
    /// search without physics would pick).
    pub clustered_max_lcp: PoseError,
    /// Clustered hypotheses: the one with the smallest rotation error.
    pub clustered_min_rotation: PoseError,
    /// Clustered hypotheses: the one with the smallest translation error.
    pub clustered_min_translation: PoseError,
    /// Number of candidates.
    pub candidates: usize,
    /// Number of hypotheses.
    pub hypotheses: usize,
}

/// Why a report could not be made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum ReportError {
    /// No candidates.
    #[error("no candidates to report on")]
    NoCandidates,
    /// No hypotheses.
    #[error("no hypotheses to report on")]
    NoHypotheses,
}

/// Error of `estimate` against `truth` (both `T_camera_model`).
pub fn pose_error<D>(
    estimate: &Isometry3<f64>,
    truth: &Isometry3<f64>,
    rotation_distance: D,
) -> PoseError
where
    D: Fn(&UnitQuaternion<f64>, &UnitQuaternion<f64>) -> f64,
{
    PoseError {
        rotation: rotation_distance(&estimate.rotation, &truth.rotation),
        translation: (estimate.translation.vector - truth.translation.vector).norm(),
    }
}

/// Computes the Table 1 rows for one object.
///
/// # Errors
/// [`ReportError::NoCandidates`] or [`ReportError::NoHypotheses`] for empty inputs.
pub fn hypothesis_report<D>(
    candidates: &[Candidate],
    hypotheses: &[Hypothesis],
    truth: &Isometry3<f64>,
    rotation_distance: D,
) -> Result<HypothesisReport, ReportError>
where
    D: Fn(&UnitQuaternion<f64>, &UnitQuaternion<f64>) -> f64,
{
    if candidates.is_empty() {
        return Err(ReportError::NoCandidates);
    }
    if hypotheses.is_empty() {
        return Err(ReportError::NoHypotheses);
    }
    let all: Vec<(f64, PoseError)> = candidates
        .iter()
        .map(|c| (c.lcp, pose_error(&c.pose, truth, &rotation_distance)))
        .collect();
    let clustered: Vec<(f64, PoseError)> = hypotheses
        .iter()
        .map(|h| (h.lcp, pose_error(&h.pose, truth, &rotation_distance)))
        .collect();
    Ok(HypothesisReport {
        all_max_lcp: select(&all, |a, b| b.0.total_cmp(&a.0)),
        all_min_rotation: select(&all, |a, b| a.1.rotation.total_cmp(&b.1.rotation)),
        all_min_translation: select(&all, |a, b| a.1.translation.total_cmp(&b.1.translation)),
        clustered_max_lcp: select(&clustered, |a, b| b.0.total_cmp(&a.0)),
        clustered_min_rotation: select(&clustered, |a, b| a.1.rotation.total_cmp(&b.1.rotation)),
        clustered_min_translation: select(&clustered, |a, b| {
            a.1.translation.total_cmp(&b.1.translation)
        }),
        candidates: candidates.len(),
        hypotheses: hypotheses.len(),
    })
}

/// The first entry that is minimal under `order` (non-empty input).
fn select(
    rows: &[(f64, PoseError)],
    order: impl Fn(&(f64, PoseError), &(f64, PoseError)) -> std::cmp::Ordering,
) -> PoseError {
    let mut best = &rows[0];
    for r in &rows[1..] {
        if order(r, best).is_lt() {
            best = r;
        }
    }
    best.1
}
