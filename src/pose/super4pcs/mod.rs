//! Congruent-set matching (4PCS, Aiger et al. 2008; Super4PCS, Mellado, Aiger & Mitra 2014)
//! that keeps **every** verified candidate, as the paper's Alg. 2 `congruent_set_matching`
//! does, instead of only the best one.
//!
//! # Algorithm
//! 1. The segment is sampled: voxel grid at δ, then a seeded subset of `sample_size` points.
//! 2. A *base* of 4 nearly coplanar, well-spread segment points is drawn (as the reference
//!    code: a random first point, the widest of `base_trials` random triangles from it, then
//!    the sample point closest to the triangle's plane that is not too close to its corners),
//!    no wider than `base_diameter_fraction` of the model's diameter. Bases whose normals all
//!    agree (one planar patch) are re-drawn a few times: they fix only 3 of 6 degrees of
//!    freedom. The 4 points are split into two segments `(b0, b1)`, `(b2, b3)` whose lines
//!    pass closest to each other; their crossing point `e = b0 + r1 (b1 − b0) = b2 + r2
//!    (b3 − b2)` gives the affine invariants `r1`, `r2`.
//! 3. Model point pairs at distance `|b0 b1| ± ε` and `|b2 b3| ± ε` are read from a
//!    [`PairTable`] (see below), filtered by three rigid invariants of the normals (the angle of
//!    each normal to the pair's direction and the angle between the normals).
//! 4. Each first-set pair `(a, b)` yields `e1 = a + r1 (b − a)`, each second-set pair `(c, d)`
//!    yields `e2 = c + r2 (d − c)`; a congruent set is a pair of pairs with `|e1 − e2| ≤ ε`
//!    whose directions make the base's angle. `e1` points are bucketed in a dense grid of cell
//!    ε over the model's bounding box (they are convex combinations of model points), so the
//!    match costs O(|pairs| + |sets|), Super4PCS' output-sensitive bound, without its
//!    hypersphere rasterisation.
//! 5. Sets whose 4 cross distances disagree with the base's by more than ε are dropped; the
//!    rest give a pose by a closed-form fit of the 4 correspondences ([`fit_rigid`], QCP);
//!    fits with RMS above ε or normals off by more than the normal tolerance are
//!    dropped.
//! 6. A base's fits are verified best-fitting first, one per pose cell (ε in translation,
//!    ~4.6° in rotation: the same placement matched to neighbouring model samples), at most
//!    `max_verified_per_base`, by [LCP](super::lcp) over the sampled segment against the full
//!    model's closest-point grid, and kept if they reach `min_lcp`.
//! 7. The run stops after `max_bases` bases, or earlier once the best LCP has converged
//!    ([`EarlyStop`]).
//!
//! # The pair index
//! Super4PCS finds the pairs at a distance in O(n) per query by rasterising spheres into a
//! grid. Here the model is known in advance and reused for every frame, so the pairs are
//! precomputed once per model ([`PairTable`]): all pairs of a voxel-grid sample of the model,
//! sorted by length, with their normal invariants. A query is a binary search plus a
//! contiguous scan of the pairs in `[d − ε, d + ε]` — no per-frame model work at all, and a
//! cache-friendly scan where the rasterisation would touch a grid. Its cost is the O(n²)
//! memory of the table (24 bytes a pair: 600 samples → 4 MB), bounded by
//! [`PairTable::MAX_SAMPLES`].
//!
//! # Determinism and threads
//! Bases are matched in batches of `BASE_BATCH` on every core (rayon); each base draws from
//! its own random stream (the seed's ChaCha stream number is the base's index) and batches are
//! merged in base order, so the candidates do not depend on the thread count or on which
//! thread ran which base. With `time_budget: None` the run stops on `max_bases`,
//! `max_candidates` or [`EarlyStop`] only, and the same seed gives the same candidates, bit
//! for bit. A wall-clock budget makes the number of bases
//! tried depend on the machine's speed and load, so the candidate list then varies between
//! runs (each candidate found is still exactly reproducible from the seed).
//!
//! [`fit_rigid`]: super::rigid::fit_rigid

mod bases;
mod congruent;
mod options;
mod pairs;
mod result;
mod verification;

use std::time::Instant;

use super::cloud::PointCloud;
use super::model::ModelIndex;
use bases::sample_segment;
use options::validate_options;
use verification::{Merged, RunContext};

pub use options::{DELTA_PER_DIAMETER, EarlyStop, Super4pcsOptions};
pub use pairs::PairTable;
pub use result::{Candidate, MatchError, MatchResult, MatchStats, StopReason, best_candidate};

/// Runs congruent-set matching of `segment` (camera frame) against the model and returns every
/// candidate kept within the caps and budget.
///
/// `table` must have been built from the same `model`, with a spacing near
/// [`Super4pcsOptions::model_spacing`].
///
/// # Errors
/// See [`MatchError`]. A run that finds nothing is not an error: it returns no candidates.
pub fn match_segment(
    model: &ModelIndex,
    table: &PairTable,
    segment: &PointCloud,
    options: &Super4pcsOptions,
) -> Result<MatchResult, MatchError> {
    let started = Instant::now();
    validate_options(options)?;
    if !(0.5 * options.delta..=4.0 * options.delta).contains(&table.spacing) {
        return Err(MatchError::PairTableMismatch {
            table_spacing: table.spacing,
            delta: options.delta,
        });
    }
    let sample = sample_segment(segment, options)?;
    let deadline = options.time_budget.map(|b| started + b);
    let context = RunContext::new(model, table, &sample, options, deadline);
    let mut merged = Merged::default();
    let stop = merged.run(&context, options.bases());
    Ok(MatchResult {
        stats: MatchStats {
            sample_size: sample.points.len(),
            bases_tried: merged.bases_tried,
            bases_rejected: merged.bases_rejected,
            congruent_sets: merged.sets,
            duplicates: merged.duplicates,
            verified: merged.verified,
            elapsed: started.elapsed(),
            stop,
        },
        candidates: merged.candidates,
    })
}
