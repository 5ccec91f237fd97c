//! What a run gives back: its verified [`Candidate`]s with the run's counters
//! ([`MatchResult`], [`MatchStats`], [`StopReason`]), or the [`MatchError`] that kept it (or a
//! pair table) from running.

use std::time::Duration;

use nalgebra::Isometry3;
use thiserror::Error;

/// One verified pose candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// `T_camera_model`: maps model points into the segment's (camera) frame.
    pub pose: Isometry3<f64>,
    /// Fraction of the sampled segment within δ of the posed model.
    pub lcp: f64,
}

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StopReason {
    /// The wall-clock budget ran out.
    TimeBudget,
    /// `max_candidates` candidates were kept.
    MaxCandidates,
    /// `max_bases` bases were tried.
    MaxBases,
    /// The best LCP had converged ([`EarlyStop`]).
    ///
    /// [`EarlyStop`]: super::EarlyStop
    Converged,
}

/// Counters of a run, for tuning and for the benchmarks (BENCHMARKS.md).
#[derive(Debug, Clone, PartialEq)]
pub struct MatchStats {
    /// Segment points used (after sampling).
    pub sample_size: usize,
    /// Bases tried (including draws that found no valid base).
    pub bases_tried: usize,
    /// Draws that found no valid coplanar base.
    pub bases_rejected: usize,
    /// Congruent 4-point sets found.
    pub congruent_sets: usize,
    /// Fits skipped as near-duplicates of a better fit of the same base.
    pub duplicates: usize,
    /// Poses verified by LCP (distinct fits that passed the RMS and normal tests).
    pub verified: usize,
    /// Wall-clock time of the run.
    pub elapsed: Duration,
    /// Why it stopped.
    pub stop: StopReason,
}

/// Output of [`match_segment`].
///
/// [`match_segment`]: super::match_segment
#[derive(Debug, Clone, PartialEq)]
pub struct MatchResult {
    /// Every kept candidate, in the order found.
    pub candidates: Vec<Candidate>,
    /// Run counters.
    pub stats: MatchStats,
}

impl MatchResult {
    /// The candidate with the largest LCP (the first found on ties), as plain Super4PCS would
    /// return; `None` if nothing was kept.
    pub fn best(&self) -> Option<&Candidate> {
        best_candidate(&self.candidates)
    }
}

/// The candidate with the largest LCP, the first found on ties; `None` for none.
pub fn best_candidate(candidates: &[Candidate]) -> Option<&Candidate> {
    candidates
        .iter()
        .fold(None, |b: Option<&Candidate>, c| match b {
            Some(b) if b.lcp >= c.lcp => Some(b),
            _ => Some(c),
        })
}

/// Why matching could not run.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum MatchError {
    /// The segment has no points.
    #[error("the segment is empty")]
    EmptySegment,
    /// A segment coordinate is NaN or infinite.
    #[error("segment point {index} has a non-finite coordinate")]
    NonFinite {
        /// Offending index.
        index: usize,
    },
    /// A segment normal is NaN or infinite.
    #[error("segment normal {index} is not finite")]
    NonFiniteNormal {
        /// Offending index.
        index: usize,
    },
    /// The normal tests are on but the segment has no normals.
    #[error(
        "the segment has no normals; call PointCloud::estimate_normals or disable max_normal_difference"
    )]
    MissingNormals,
    /// Normals and points differ in number.
    #[error("{normals} normals for {points} segment points")]
    NormalsLength {
        /// Points.
        points: usize,
        /// Normals.
        normals: usize,
    },
    /// Too few segment points after sampling.
    #[error("{got} segment points after sampling, at least {needed} needed")]
    TooFewPoints {
        /// Points after sampling.
        got: usize,
        /// `min_segment_points`.
        needed: usize,
    },
    /// δ does not fit the segment's scale (units mix-up, e.g. millimetres for metres).
    #[error(
        "delta {delta} m is implausible for a segment {extent} m across (needs 1e-4·extent <= delta < extent)"
    )]
    DeltaOutOfScale {
        /// δ given.
        delta: f64,
        /// Bounding-box diagonal of the segment.
        extent: f64,
    },
    /// An option is out of range.
    #[error("option `{name}` = {value} is out of range ({expected})")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
    /// The pair table's sample spacing does not suit δ (a table built for other options).
    #[error(
        "the pair table's spacing {table_spacing} m does not suit delta {delta} m (want 0.5–4 delta)"
    )]
    PairTableMismatch {
        /// Spacing of the table.
        table_spacing: f64,
        /// δ of the options.
        delta: f64,
    },
    /// The model sample is too coarse to hold a 4-point base.
    #[error("model sampled at {spacing} m keeps only {samples} points")]
    TooFewModelSamples {
        /// Samples kept.
        samples: usize,
        /// Spacing used.
        spacing: f64,
    },
    /// The model sample is too fine: its pair table would exceed the memory bound.
    #[error(
        "model sampled at {spacing} m keeps {samples} points, more than {max}; use a larger spacing"
    )]
    TooManyModelSamples {
        /// Samples kept.
        samples: usize,
        /// Spacing used.
        spacing: f64,
        /// [`PairTable::MAX_SAMPLES`].
        ///
        /// [`PairTable::MAX_SAMPLES`]: super::PairTable::MAX_SAMPLES
        max: usize,
    },
}
