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
//! Bases are matched in batches of [`BASE_BATCH`] on every core (rayon); each base draws from
//! its own random stream (the seed's ChaCha stream number is the base's index) and batches are
//! merged in base order, so the candidates do not depend on the thread count or on which
//! thread ran which base. With `time_budget: None` the run stops on `max_bases`,
//! `max_candidates` or [`EarlyStop`] only, and the same seed gives the same candidates, bit
//! for bit. A wall-clock budget makes the number of bases
//! tried depend on the machine's speed and load, so the candidate list then varies between
//! runs (each candidate found is still exactly reproducible from the seed).

use std::collections::HashSet;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use thiserror::Error;

use super::cloud::{CloudError, PointCloud, bounding_box, voxel_keys};
use super::invariant_grid::InvariantGrid;
use super::lcp::lcp_count;
use super::model::ModelIndex;
use super::rigid::fit_rigid;

/// Options of [`match_segment`]. Defaults follow the paper's code (`PhysimGlobalPose`,
/// `super4pcs_test.cc`: δ = 3.5–5 mm, overlap 0.5, 300 samples, 1 s) and the 4PCS reference
/// implementation (`4pcs.cc`) where the paper's code keeps its constants.
#[derive(Debug, Clone, PartialEq)]
pub struct Super4pcsOptions {
    /// LCP distance δ in metres. Default 5 mm (the paper's code uses 3.5–5 mm for
    /// household objects of 10–20 cm). For other object sizes use
    /// [`Super4pcsOptions::for_object_diameter`].
    pub delta: f64,
    /// Estimated fraction of the segment that belongs to the object. Only used to derive the
    /// base count when `max_bases` is `None` (the 4PCS RANSAC bound). Default 0.5 (paper's
    /// code).
    pub overlap: f64,
    /// Segment points kept for base selection and verification. Default 300 (paper's code
    /// `n_points`; the brief's 200–300).
    pub sample_size: usize,
    /// Pair-length, invariant-point and fit-RMS tolerance ε as a multiple of δ. Default 1.
    /// The reference code's `distance_factor` is 2, but with ε = 1 cm a good base matches
    /// ~200 000 near-duplicate sets on the box (each base point lies within ε of about 5
    /// model samples);
    /// measured on the test shapes, ε = δ tries ~10× more bases in the same time and raises
    /// the box's best-LCP rate from 7/10 to 10/10 and the cylinder's from 2/10 to 10/10.
    pub tolerance_factor: f64,
    /// Largest accepted difference, in radians, between a base's normal angles and a model
    /// pair's (and between fitted and observed normals). `None` disables normal tests.
    /// Default 20°: the reference's 10° assumes exact normals; PCA normals (k = 40) of a
    /// 1 mm-noise segment err by 4–5° at the median and more near edges (measured). The
    /// paper's code turns normals off; they cut the pair sets several-fold.
    pub max_normal_difference: Option<f64>,
    /// Candidates explaining less than this fraction of the sampled segment are dropped (and
    /// their verification stops as soon as the fraction is out of reach). Default 0.25: low
    /// enough for an object that is a third of its segment; fits that pass the other tests
    /// almost all clear it (measured), so it mainly cuts the cost of verifying wrong poses.
    pub min_lcp: f64,
    /// Largest distance between base points as a fraction of the model's diameter. The
    /// reference code allows the whole segment; but a base wider than the visible part of the
    /// object must include points of other objects or blurred edge normals. Default 0.7
    /// (measured on the test shapes: the L-prism's best-LCP rate rises from 16/20 at 1.0 to
    /// 20/20 at 0.7; 0.5 leaves too few bases in the budget).
    pub base_diameter_fraction: f64,
    /// Wall-clock budget. Default 1 s (paper's code `max_time_seconds`). `None` stops on the
    /// caps only and makes the run deterministic.
    pub time_budget: Option<Duration>,
    /// Bases to try. `None` (default) derives it from `overlap` as the reference code does:
    /// `ln(1e-5) / ln(1 − overlap⁴) / 0.3` (595 bases for overlap 0.5).
    pub max_bases: Option<usize>,
    /// Poses verified per base, best-fitting first. A base on a planar or symmetric patch is
    /// congruent to a continuum of placements (measured with ε = 2δ: one base on the cylinder
    /// gave 15 200 sets in 2 600 distinct pose cells); the paper's code verifies them all,
    /// which lets one base eat the budget. Default 200 (50 and 1000 gave the same rates on
    /// 20 views per shape). On whole scenes 50 is better with boxes (10.4° instead of 12.8°
    /// on a physcell development set, 3.51° instead of 3.94° on `pybullet_val`) but worse
    /// with masks (the Table-4 set, and the demo's hypotheses of a joke book 21.8 mm off
    /// instead of within 20 mm), so 200 stays (EXPERIMENTS.md, "Interactive speed").
    pub max_verified_per_base: usize,
    /// Stop once this many candidates are kept. Default 20 000 (the paper keeps "approximately
    /// 20,000" per object).
    pub max_candidates: usize,
    /// Random triangles tried per base (the reference's `kNumberOfDiameterTrials`, 1000).
    pub base_trials: usize,
    /// Fewest segment points (after sampling) worth matching. Default 30 (the paper's code
    /// returns a default pose at or below 30 points; we return an error instead).
    pub min_segment_points: usize,
    /// Stop before `max_bases` once the best LCP has converged (see [`EarlyStop`]). Default
    /// `None`: every base is tried. The early stop makes whole estimates 1.6–2.7× faster but
    /// loses near-true hypotheses of stacked objects (measured, EXPERIMENTS.md "Interactive
    /// speed": three-object stacks 4.6° → 7.4° on a physcell set, one more object flipped
    /// of 54 on `pybullet_val`), so it is the fast mode, not the default.
    pub early_stop: Option<EarlyStop>,
    /// Seed of every random choice.
    pub seed: u64,
}

/// When a run stops before `max_bases`: once the best LCP has not risen by `min_gain` for as
/// many bases as it took to reach it, and at least `min_bases` were tried.
///
/// Measured on `pybullet_val` (86 runs of 200 bases, gt-bbox): the best LCP came within 0.02
/// of its final value by base 40 in 80 runs and by base 10 in 66, while the run went on to
/// 180 bases on average. A run whose best keeps rising keeps going (the rule only looks
/// back), and one without a candidate tries every base. But the best LCP is not all the
/// search needs: the later bases add the other poses among which it finds an occluded
/// object's, and stacks lose accuracy without them (see [`Super4pcsOptions::early_stop`]).
/// The rule reads the bases in order, so it stops at the same base whatever the thread count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EarlyStop {
    /// Fewest bases tried before stopping. Default 32.
    pub min_bases: usize,
    /// A rise of the best LCP smaller than this does not count as progress. Default 0.01
    /// (3 points of a 300-point sample).
    pub min_gain: f64,
}

impl Default for EarlyStop {
    fn default() -> Self {
        EarlyStop {
            min_bases: 32,
            min_gain: 0.01,
        }
    }
}

impl EarlyStop {
    /// Whether a run that has tried `tried` bases, and last made progress at base
    /// `progress_at` (1-based, 0 for never), should stop. A run without a candidate yet
    /// never has: it tries every base.
    fn converged(&self, tried: usize, progress_at: usize) -> bool {
        progress_at > 0 && tried >= self.min_bases && tried - progress_at >= progress_at
    }
}

impl Default for Super4pcsOptions {
    fn default() -> Self {
        Self {
            delta: 0.005,
            overlap: 0.5,
            sample_size: 300,
            tolerance_factor: 1.0,
            max_normal_difference: Some(20f64.to_radians()),
            min_lcp: 0.25,
            base_diameter_fraction: 0.7,
            time_budget: Some(Duration::from_secs(1)),
            max_bases: None,
            max_verified_per_base: 200,
            max_candidates: 20_000,
            base_trials: 1000,
            min_segment_points: 30,
            early_stop: None,
            seed: 0,
        }
    }
}

/// δ per metre of object diameter used by [`Super4pcsOptions::for_object_diameter`]: 5 mm for
/// a 15 cm object (the diagonal of the 12 × 8 × 4 cm box), the paper's scale.
pub const DELTA_PER_DIAMETER: f64 = 0.005 / 0.15;

impl Super4pcsOptions {
    /// Defaults with δ scaled to an object of the given diameter (metres).
    pub fn for_object_diameter(diameter: f64) -> Self {
        Self {
            delta: DELTA_PER_DIAMETER * diameter,
            ..Self::default()
        }
    }

    /// Deterministic defaults for tests and replays: no wall-clock budget, `max_bases` bases.
    pub fn deterministic(max_bases: usize, seed: u64) -> Self {
        Self {
            time_budget: None,
            max_bases: Some(max_bases),
            seed,
            ..Self::default()
        }
    }

    /// The model sample spacing [`PairTable`]s should use with these options: 1.5 δ. Denser
    /// tables fit bases more precisely but multiply the congruent sets; measured against 1 δ
    /// (300 ms, 10 views per shape) 1.5 δ recovers as many or more views on every shape
    /// (cylinder 10/10 vs 7/10).
    pub fn model_spacing(&self) -> f64 {
        1.5 * self.delta
    }

    fn epsilon(&self) -> f64 {
        self.tolerance_factor * self.delta
    }

    fn bases(&self) -> usize {
        self.max_bases.unwrap_or_else(|| {
            let p = self.overlap.powi(4);
            let n = (1e-5f64).ln() / (1.0 - p).ln() / 0.3;
            n.ceil().clamp(4.0, 1e7) as usize
        })
    }
}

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
    Converged,
}

/// Counters of a run, for tuning and for RESULTS.md.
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
        max: usize,
    },
}

/// Mixed into the seed of the segment subsampling so that it draws a different stream from
/// base selection.
const SAMPLE_SEED_SALT: u64 = 0x9e37_79b9_7f4a_7c15;

/// One unordered model pair `(i, j)`, `i < j`, with its rigid invariants.
#[derive(Debug, Clone, Copy)]
struct Pair {
    i: u32,
    j: u32,
    /// `|q_j − q_i|`.
    dist: f32,
    /// Angle between `n_i` and `u = (q_j − q_i) / dist`.
    alpha_i: f32,
    /// Angle between `n_j` and `u`.
    alpha_j: f32,
    /// Angle between `n_i` and `n_j`.
    beta: f32,
}

/// All pairs of a model sample sorted by length: the per-model pair index (see the module
/// docs). Build it once per object and reuse it for every segment.
#[derive(Debug, Clone)]
pub struct PairTable {
    samples: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    pairs: Vec<Pair>,
    spacing: f64,
    lo: Point3<f64>,
    hi: Point3<f64>,
}

impl PairTable {
    /// Most model samples a table may hold: 3000 samples are 4.5 million pairs, 108 MB.
    pub const MAX_SAMPLES: usize = 3000;

    /// Samples `model` on a voxel grid of side `spacing` (the model point nearest each voxel's
    /// centroid, so normals stay exact) and tabulates all pairs.
    ///
    /// # Errors
    /// [`MatchError::InvalidOption`] for a non-positive spacing or one of a quarter of the
    /// model's diameter or more,
    /// [`MatchError::TooFewModelSamples`], [`MatchError::TooManyModelSamples`].
    pub fn new(model: &ModelIndex, spacing: f64) -> Result<Self, MatchError> {
        if !(spacing.is_finite() && spacing > 0.0) {
            return Err(MatchError::InvalidOption {
                name: "spacing",
                value: spacing,
                expected: "finite and > 0",
            });
        }
        if spacing >= 0.25 * model.diameter() {
            return Err(MatchError::InvalidOption {
                name: "spacing",
                value: spacing,
                expected: "below a quarter of the model diameter (units mix-up?)",
            });
        }
        let pts = model.points();
        let keys = voxel_keys(pts, spacing).map_err(|_| MatchError::InvalidOption {
            name: "spacing",
            value: spacing,
            expected: "not so small that voxel coordinates overflow",
        })?;
        let mut order: Vec<usize> = (0..pts.len()).collect();
        order.sort_by_key(|&i| keys[i]);
        let mut chosen = Vec::new();
        let mut s = 0;
        while s < order.len() {
            let mut e = s;
            let mut sum = Vector3::zeros();
            while e < order.len() && keys[order[e]] == keys[order[s]] {
                sum += pts[order[e]].coords;
                e += 1;
            }
            let c = Point3::from(sum / (e - s) as f64);
            let pick = order[s..e]
                .iter()
                .copied()
                .min_by(|&a, &b| {
                    (pts[a] - c)
                        .norm_squared()
                        .total_cmp(&(pts[b] - c).norm_squared())
                })
                .unwrap_or(order[s]);
            chosen.push(pick);
            s = e;
        }
        if chosen.len() < 4 {
            return Err(MatchError::TooFewModelSamples {
                samples: chosen.len(),
                spacing,
            });
        }
        if chosen.len() > Self::MAX_SAMPLES {
            return Err(MatchError::TooManyModelSamples {
                samples: chosen.len(),
                spacing,
                max: Self::MAX_SAMPLES,
            });
        }
        let samples: Vec<Point3<f64>> = chosen.iter().map(|&i| pts[i]).collect();
        let normals: Vec<Vector3<f64>> = chosen.iter().map(|&i| model.normals()[i]).collect();
        let n = samples.len();
        let mut pairs = Vec::with_capacity(n * (n - 1) / 2);
        for i in 0..n {
            for j in i + 1..n {
                let d = samples[j] - samples[i];
                let dist = d.norm();
                if dist <= 0.0 {
                    continue;
                }
                let u = d / dist;
                pairs.push(Pair {
                    i: i as u32,
                    j: j as u32,
                    dist: dist as f32,
                    alpha_i: angle(&normals[i], &u) as f32,
                    alpha_j: angle(&normals[j], &u) as f32,
                    beta: angle(&normals[i], &normals[j]) as f32,
                });
            }
        }
        // Stable sort: equal lengths keep generation order, so the table is deterministic.
        pairs.sort_by(|a, b| a.dist.total_cmp(&b.dist));
        let (lo, hi) = bounding_box(&samples).unwrap_or((Point3::origin(), Point3::origin()));
        Ok(Self {
            samples,
            normals,
            pairs,
            spacing,
            lo,
            hi,
        })
    }

    /// Number of model samples.
    pub fn sample_count(&self) -> usize {
        self.samples.len()
    }

    /// Number of unordered pairs tabulated.
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// Spacing the model was sampled at.
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    /// Pairs with length in `[lo, hi]`.
    fn window(&self, lo: f64, hi: f64) -> &[Pair] {
        let lo = lo as f32;
        let hi = hi as f32;
        let a = self.pairs.partition_point(|p| p.dist < lo);
        let b = self.pairs.partition_point(|p| p.dist <= hi);
        &self.pairs[a..b.max(a)]
    }
}

/// Angle in `[0, π]` between two unit vectors.
fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.dot(b).clamp(-1.0, 1.0).acos()
}

/// A base: 4 segment sample indices ordered as two segments `(0,1)` and `(2,3)`.
struct Base {
    idx: [usize; 4],
    r1: f64,
    r2: f64,
}

/// Normal invariants of an ordered pair: angle of each normal to the direction, and between.
#[derive(Clone, Copy)]
struct PairFeatures {
    alpha_a: f64,
    alpha_b: f64,
    beta: f64,
}

/// Sampled segment: points and (when normal tests are on) normals.
struct Sample {
    points: Vec<Point3<f64>>,
    normals: Option<Vec<Vector3<f64>>>,
}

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

/// Bases matched at once, in parallel. Their outcomes are merged in base order and each base
/// draws from its own random stream, so a run's candidates do not depend on the thread count;
/// a batch is the most a converged or capped run computes in vain.
const BASE_BATCH: usize = 8;

/// The candidates and counters of the bases merged so far, in base order.
#[derive(Default)]
struct Merged {
    candidates: Vec<Candidate>,
    bases_tried: usize,
    bases_rejected: usize,
    sets: usize,
    duplicates: usize,
    verified: usize,
    best_lcp: f64,
    /// The base (1-based) after which the best LCP last rose by `EarlyStop::min_gain`.
    progress_at: usize,
}

impl Merged {
    /// Matches bases `0..bases` in batches until a cap, the budget or convergence stops it.
    fn run(&mut self, context: &RunContext<'_>, bases: usize) -> StopReason {
        let pool = Mutex::new(Vec::new());
        let mut next = 0;
        while next < bases {
            if context.deadline.is_some_and(|d| Instant::now() >= d) {
                return StopReason::TimeBudget;
            }
            let batch = next..(next + BASE_BATCH).min(bases);
            next = batch.end;
            let outcomes: Vec<BaseOutcome> = batch
                .into_par_iter()
                .map(|b| {
                    let mut scratch = pool
                        .lock()
                        .ok()
                        .and_then(|mut p| p.pop())
                        .unwrap_or_else(|| Scratch::new(context));
                    let outcome = context.try_base(b, &mut scratch);
                    if let Ok(mut p) = pool.lock() {
                        p.push(scratch);
                    }
                    outcome
                })
                .collect();
            for outcome in outcomes {
                if let Some(stop) = self.merge(outcome, context.options) {
                    return stop;
                }
            }
        }
        if self.candidates.len() >= context.options.max_candidates {
            StopReason::MaxCandidates
        } else {
            StopReason::MaxBases
        }
    }

    /// Adds one base's outcome; `Some` when the run must stop after it.
    fn merge(&mut self, outcome: BaseOutcome, options: &Super4pcsOptions) -> Option<StopReason> {
        self.bases_tried += 1;
        self.bases_rejected += usize::from(outcome.rejected);
        self.sets += outcome.sets;
        self.duplicates += outcome.duplicates;
        self.verified += outcome.verified;
        let room = options.max_candidates - self.candidates.len();
        let capped = outcome.candidates.len() >= room;
        for c in outcome.candidates.into_iter().take(room) {
            if c.lcp >= self.best_lcp + options.early_stop.map_or(0.0, |e| e.min_gain) {
                self.progress_at = self.bases_tried;
            }
            self.best_lcp = self.best_lcp.max(c.lcp);
            self.candidates.push(c);
        }
        if outcome.timed_out {
            return Some(StopReason::TimeBudget);
        }
        if capped {
            return Some(StopReason::MaxCandidates);
        }
        options
            .early_stop
            .filter(|e| e.converged(self.bases_tried, self.progress_at))
            .map(|_| StopReason::Converged)
    }
}

fn validate_options(o: &Super4pcsOptions) -> Result<(), MatchError> {
    let bad = |name, value: f64, expected| {
        Err(MatchError::InvalidOption {
            name,
            value,
            expected,
        })
    };
    if !(o.delta.is_finite() && o.delta > 0.0) {
        return bad("delta", o.delta, "finite and > 0");
    }
    if !(o.overlap > 0.0 && o.overlap <= 1.0) {
        return bad("overlap", o.overlap, "in (0, 1]");
    }
    if o.sample_size < 4 {
        return bad("sample_size", o.sample_size as f64, ">= 4");
    }
    if !(o.tolerance_factor.is_finite() && o.tolerance_factor > 0.0) {
        return bad("tolerance_factor", o.tolerance_factor, "finite and > 0");
    }
    if let Some(a) = o.max_normal_difference
        && !(a > 0.0 && a <= std::f64::consts::PI)
    {
        return bad("max_normal_difference", a, "in (0, π] radians");
    }
    if !(0.0..=1.0).contains(&o.min_lcp) {
        return bad("min_lcp", o.min_lcp, "in [0, 1]");
    }
    if !(o.base_diameter_fraction > 0.0 && o.base_diameter_fraction <= 1.0) {
        return bad(
            "base_diameter_fraction",
            o.base_diameter_fraction,
            "in (0, 1]",
        );
    }
    if o.max_verified_per_base == 0 {
        return bad("max_verified_per_base", 0.0, ">= 1");
    }
    if o.max_candidates == 0 {
        return bad("max_candidates", 0.0, ">= 1");
    }
    if o.base_trials == 0 {
        return bad("base_trials", 0.0, ">= 1");
    }
    if o.max_bases == Some(0) {
        return bad("max_bases", 0.0, ">= 1");
    }
    Ok(())
}

/// Validates the segment and samples it (voxel grid at δ, then a seeded subset).
fn sample_segment(segment: &PointCloud, options: &Super4pcsOptions) -> Result<Sample, MatchError> {
    segment.validate().map_err(|e| match e {
        CloudError::NonFinite { index } => MatchError::NonFinite { index },
        CloudError::NormalsLength { points, normals } => {
            MatchError::NormalsLength { points, normals }
        }
        _ => MatchError::EmptySegment,
    })?;
    let use_normals = options.max_normal_difference.is_some();
    if use_normals {
        let normals = segment.normals.as_ref().ok_or(MatchError::MissingNormals)?;
        if let Some(index) = normals
            .iter()
            .position(|n| !n.iter().all(|c| c.is_finite()))
        {
            return Err(MatchError::NonFiniteNormal { index });
        }
    }
    let extent = segment.extent();
    if !(options.delta < extent && options.delta >= 1e-4 * extent) {
        return Err(MatchError::DeltaOutOfScale {
            delta: options.delta,
            extent,
        });
    }
    let cloud = if use_normals {
        segment.clone()
    } else {
        PointCloud::new(segment.points.clone())
    };
    let voxels =
        cloud
            .voxel_downsample(options.delta)
            .map_err(|_| MatchError::DeltaOutOfScale {
                delta: options.delta,
                extent,
            })?;
    let mut idx: Vec<usize> = (0..voxels.len()).collect();
    if idx.len() > options.sample_size {
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed ^ SAMPLE_SEED_SALT);
        for k in 0..options.sample_size {
            let j = rng.random_range(k..idx.len());
            idx.swap(k, j);
        }
        idx.truncate(options.sample_size);
        // Back to voxel order: consecutive LCP queries then fall in nearby tree cells.
        idx.sort_unstable();
    }
    if idx.len() < options.min_segment_points.max(4) {
        return Err(MatchError::TooFewPoints {
            got: idx.len(),
            needed: options.min_segment_points.max(4),
        });
    }
    let picked = voxels.select(&idx);
    Ok(Sample {
        points: picked.points,
        normals: picked.normals,
    })
}

/// Fits queued per base, as a multiple of `max_verified_per_base`, before enumeration of its
/// congruent sets stops: on a continuum (a cylinder's side) the enumeration alone otherwise
/// costs ~28 ms a base (measured), and 8 fits per verified pose leave the dedup plenty to
/// choose from.
const FIT_QUEUE_FACTOR: usize = 8;

/// Draws of a base that lies on one planar patch before such a base is accepted.
const FLAT_BASE_REDRAWS: usize = 8;

/// Draws a base, re-drawing (up to [`FLAT_BASE_REDRAWS`] times) bases whose four normals all
/// agree within the normal tolerance. Such a base lies on one planar patch and fixes only 3 of
/// the 6 degrees of freedom: every placement sliding over any planar model face is congruent
/// to it, so it yields thousands of sets that only LCP can tell apart, where a base spanning
/// two faces yields few. A segment that shows
/// only one face still gets flat bases after the re-draws.
fn draw_base(
    sample: &Sample,
    max_diameter: f64,
    eps: f64,
    options: &Super4pcsOptions,
    rng: &mut ChaCha8Rng,
) -> Option<Base> {
    let (Some(tol), Some(normals)) = (options.max_normal_difference, &sample.normals) else {
        return select_base(&sample.points, max_diameter, eps, options, rng);
    };
    let mut last = None;
    for _ in 0..=FLAT_BASE_REDRAWS {
        let base = select_base(&sample.points, max_diameter, eps, options, rng);
        let Some(b) = &base else {
            continue;
        };
        let flat = (0..4)
            .all(|i| (i + 1..4).all(|j| angle(&normals[b.idx[i]], &normals[b.idx[j]]) <= tol));
        if !flat {
            return base;
        }
        last = base;
    }
    last
}

/// Draws a base as the reference code does (see the module docs). `None` if no wide,
/// nearly planar quadrilateral was found in this draw.
fn select_base(
    pts: &[Point3<f64>],
    max_diameter: f64,
    eps: f64,
    options: &Super4pcsOptions,
    rng: &mut ChaCha8Rng,
) -> Option<Base> {
    let n = pts.len();
    let max_d2 = max_diameter * max_diameter;
    let first = rng.random_range(0..n);
    let p0 = pts[first];
    let mut best: Option<(usize, usize, f64)> = None;
    for _ in 0..options.base_trials {
        let s = rng.random_range(0..n);
        let t = rng.random_range(0..n);
        let u = pts[s] - p0;
        let w = pts[t] - p0;
        let wide = u.cross(&w).norm();
        if wide > best.map_or(0.0, |b| b.2)
            && u.norm_squared() < max_d2
            && w.norm_squared() < max_d2
            && (pts[t] - pts[s]).norm_squared() < max_d2
        {
            best = Some((s, t, wide));
        }
    }
    let (s, t, _) = best?;
    let normal = (pts[s] - p0).cross(&(pts[t] - p0)).try_normalize(1e-12)?;
    // The 4th point: the one nearest the triangle's plane that keeps the base spread out
    // (reference: at least 0.2 × max base diameter from each corner).
    let too_close2 = (0.2 * max_diameter).powi(2);
    let corners = [first, s, t];
    let mut fourth: Option<(usize, f64)> = None;
    for (i, p) in pts.iter().enumerate() {
        if corners.iter().any(|&c| {
            (p - pts[c]).norm_squared() < too_close2 || (p - pts[c]).norm_squared() >= max_d2
        }) {
            continue;
        }
        let off = normal.dot(&(p - p0)).abs();
        if fourth.is_none_or(|f| off < f.1) {
            fourth = Some((i, off));
        }
    }
    let (f, _) = fourth?;
    let quad = [first, s, t, f];
    // Split into the two segments whose lines pass closest to each other.
    let splits = [[0, 1, 2, 3], [0, 2, 1, 3], [0, 3, 1, 2]];
    let (gap, order, r1, r2) = splits
        .iter()
        .map(|o| {
            let (g, r1, r2) = segment_closest(
                &pts[quad[o[0]]],
                &pts[quad[o[1]]],
                &pts[quad[o[2]]],
                &pts[quad[o[3]]],
            );
            (g, *o, r1, r2)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    // The invariant points of the matching model pairs lie `gap` apart too; beyond ε/2 the
    // base would only match thanks to noise.
    if gap > 0.5 * eps {
        return None;
    }
    Some(Base {
        idx: order.map(|k| quad[k]),
        r1,
        r2,
    })
}

/// Quaternion-component cell of [`pose_key`]: 0.04, about 4.6° of rotation.
const ROTATION_CELL: f64 = 0.04;

/// Cell of a pose in a grid of `cell` metres in translation and [`ROTATION_CELL`] per
/// quaternion component. One base's congruent sets in the same cell are near-duplicates — the
/// base points matched to neighbouring model samples, all within the ε tolerance — and only
/// the best-fitting one is verified (a good base otherwise yields ~2000 such poses, measured).
fn pose_key(pose: &Isometry3<f64>, cell: f64) -> [i64; 7] {
    let t = pose.translation.vector / cell;
    let q = pose.rotation.coords;
    let q = if q.w < 0.0 { -q } else { q };
    let r = q / ROTATION_CELL;
    [t.x, t.y, t.z, r.x, r.y, r.z, r.w].map(|v| v.round() as i64)
}

/// Closest points of segments `p1p2` and `q1q2`: their distance and parameters along each.
fn segment_closest(
    p1: &Point3<f64>,
    p2: &Point3<f64>,
    q1: &Point3<f64>,
    q2: &Point3<f64>,
) -> (f64, f64, f64) {
    let u = p2 - p1;
    let v = q2 - q1;
    let w = p1 - q1;
    let a = u.dot(&u);
    let b = u.dot(&v);
    let c = v.dot(&v);
    let d = u.dot(&w);
    let e = v.dot(&w);
    let den = a * c - b * b;
    let mut s = if den > 1e-12 * a * c {
        ((b * e - c * d) / den).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = if c > 0.0 { (b * s + e) / c } else { 0.0 };
    if t < 0.0 {
        t = 0.0;
        s = if a > 0.0 {
            (-d / a).clamp(0.0, 1.0)
        } else {
            0.0
        };
    } else if t > 1.0 {
        t = 1.0;
        s = if a > 0.0 {
            ((b - d) / a).clamp(0.0, 1.0)
        } else {
            0.0
        };
    }
    let gap = (w + u * s - v * t).norm();
    (gap, s, t)
}

/// Slack of [`CrossNormals`]' cosine ranges against rounding.
const COSINE_SLACK: f64 = 1e-9;

/// The four point pairs across a base's two segments, `(0, 2), (0, 3), (1, 2), (1, 3)`.
const CROSS_PAIRS: [(usize, usize); 4] = [(0, 2), (0, 3), (1, 2), (1, 3)];

/// The cosine ranges the angles between a congruent set's model normals across the base's two
/// segments must fall in, before its fit is computed.
///
/// A rotation keeps angles between normals, so if the fitted pose turns each model normal to
/// within `tol` of its observed normal (the test [`RunContext::fit_set`] makes), the angle
/// between two model normals is within `2 tol` of the angle between the two observed ones
/// (the triangle inequality on the sphere). The pair tables already hold the normals within
/// each segment to this; across segments nothing did: 84 % of the sets whose distances all
/// agree failed the normal test only after their fit, and this test drops 46 % of them before
/// it (measured on `pybullet_val`'s first scene). It drops no set the fit would keep.
struct CrossNormals {
    /// Per [`CROSS_PAIRS`] entry, the admitted range `(lo, hi)` of the normals' dot product.
    cos: [(f64, f64); 4],
}

impl CrossNormals {
    /// The ranges for a base with unit normals `observed` and the normal tolerance `tol`.
    fn new(observed: [Vector3<f64>; 4], tol: f64) -> Self {
        CrossNormals {
            cos: CROSS_PAIRS.map(|(i, j)| {
                let between = angle(&observed[i], &observed[j]);
                let (lo, hi) = (between - 2.0 * tol, between + 2.0 * tol);
                // The slack keeps rounding from refusing a set (two equal unit normals can
                // have a dot product of 1 + 2⁻⁵²).
                (
                    hi.min(std::f64::consts::PI).cos() - COSINE_SLACK,
                    lo.max(0.0).cos() + COSINE_SLACK,
                )
            }),
        }
    }

    /// Whether the model normals of `set` can pass the fitted-normal test.
    fn admit(&self, normals: &[Vector3<f64>], set: [usize; 4]) -> bool {
        CROSS_PAIRS
            .iter()
            .zip(&self.cos)
            .all(|(&(i, j), &(lo, hi))| (lo..=hi).contains(&normals[set[i]].dot(&normals[set[j]])))
    }
}

/// What every base of one matching run reads.
struct RunContext<'a> {
    model: &'a ModelIndex,
    table: &'a PairTable,
    sample: &'a Sample,
    options: &'a Super4pcsOptions,
    eps: f64,
    max_base_diameter: f64,
    min_count: usize,
    deadline: Option<Instant>,
}

/// One worker's buffers, reused from base to base.
struct Scratch {
    grid: InvariantGrid,
    first: Vec<(u32, u32)>,
    second: Vec<(u32, u32)>,
    e1: Vec<Point3<f64>>,
    dir1: Vec<Vector3<f64>>,
    hits: Vec<usize>,
    fits: Vec<(f64, Isometry3<f64>)>,
    seen: HashSet<[i64; 7]>,
}

impl Scratch {
    fn new(context: &RunContext<'_>) -> Self {
        Scratch {
            grid: InvariantGrid::new(context.table.lo, context.table.hi, context.eps),
            first: Vec::new(),
            second: Vec::new(),
            e1: Vec::new(),
            dir1: Vec::new(),
            hits: Vec::new(),
            fits: Vec::new(),
            seen: HashSet::new(),
        }
    }
}

/// What one base gave.
#[derive(Default)]
struct BaseOutcome {
    /// No valid base was drawn.
    rejected: bool,
    sets: usize,
    duplicates: usize,
    verified: usize,
    /// Verified candidates, best-fitting first.
    candidates: Vec<Candidate>,
    /// The budget ran out in the middle of the base.
    timed_out: bool,
}

impl<'a> RunContext<'a> {
    fn new(
        model: &'a ModelIndex,
        table: &'a PairTable,
        sample: &'a Sample,
        options: &'a Super4pcsOptions,
        deadline: Option<Instant>,
    ) -> Self {
        RunContext {
            model,
            table,
            sample,
            options,
            eps: options.epsilon(),
            max_base_diameter: options.base_diameter_fraction * model.diameter(),
            min_count: (options.min_lcp * sample.points.len() as f64).ceil() as usize,
            deadline,
        }
    }

    fn timed_out(&self) -> bool {
        self.deadline.is_some_and(|t| Instant::now() >= t)
    }

    /// Draws base number `b` from its own random stream and matches it.
    fn try_base(&self, b: usize, scratch: &mut Scratch) -> BaseOutcome {
        let mut rng = ChaCha8Rng::seed_from_u64(self.options.seed);
        rng.set_stream(b as u64);
        let Some(base) = draw_base(
            self.sample,
            self.max_base_diameter,
            self.eps,
            self.options,
            &mut rng,
        ) else {
            return BaseOutcome {
                rejected: true,
                ..BaseOutcome::default()
            };
        };
        let mut outcome = BaseOutcome::default();
        let [i0, i1, i2, i3] = base.idx;
        let mut first = std::mem::take(&mut scratch.first);
        let mut second = std::mem::take(&mut scratch.second);
        self.collect_pairs(i0, i1, &mut first);
        self.collect_pairs(i2, i3, &mut second);
        // The table is in length order, which is nearly spatial order; shuffled, a fit queue
        // cut short by FIT_QUEUE_FACTOR samples the base's sets evenly.
        for k in (1..second.len()).rev() {
            second.swap(k, rng.random_range(0..=k));
        }
        if !first.is_empty() && !second.is_empty() {
            self.match_sets(&base, &first, &second, scratch, &mut outcome);
            if !outcome.timed_out {
                self.verify_fits(scratch, &mut outcome);
            }
        }
        scratch.first = first;
        scratch.second = second;
        outcome
    }

    /// Features of the base pair `(a, b)` (segment sample indices).
    fn base_features(&self, a: usize, b: usize) -> Option<PairFeatures> {
        let n = self.sample.normals.as_ref()?;
        let u = (self.sample.points[b] - self.sample.points[a]).normalize();
        Some(PairFeatures {
            alpha_a: angle(&n[a], &u),
            alpha_b: angle(&n[b], &u),
            beta: angle(&n[a], &n[b]),
        })
    }

    /// Ordered model pairs congruent to the base pair `(a, b)`.
    fn collect_pairs(&self, a: usize, b: usize, out: &mut Vec<(u32, u32)>) {
        out.clear();
        let d = (self.sample.points[b] - self.sample.points[a]).norm();
        let feats = self.base_features(a, b);
        let tol = self.options.max_normal_difference.unwrap_or(0.0) as f32;
        let pi = std::f32::consts::PI;
        for p in self.table.window(d - self.eps, d + self.eps) {
            match feats {
                None => {
                    out.push((p.i, p.j));
                    out.push((p.j, p.i));
                }
                Some(f) => {
                    let (fa, fb, fbeta) = (f.alpha_a as f32, f.alpha_b as f32, f.beta as f32);
                    if (p.beta - fbeta).abs() > tol {
                        continue;
                    }
                    // (i → j): (alpha_i, alpha_j); (j → i): (π − alpha_j, π − alpha_i).
                    if (p.alpha_i - fa).abs() <= tol && (p.alpha_j - fb).abs() <= tol {
                        out.push((p.i, p.j));
                    }
                    if (pi - p.alpha_j - fa).abs() <= tol && (pi - p.alpha_i - fb).abs() <= tol {
                        out.push((p.j, p.i));
                    }
                }
            }
        }
    }

    /// Finds the congruent sets of `base` and queues the fits that pass their tests.
    fn match_sets(
        &self,
        base: &Base,
        first: &[(u32, u32)],
        second: &[(u32, u32)],
        scratch: &mut Scratch,
        outcome: &mut BaseOutcome,
    ) {
        let q = &self.table.samples;
        let bp = base.idx.map(|k| self.sample.points[k]);
        let base_angle = angle(&(bp[1] - bp[0]).normalize(), &(bp[3] - bp[2]).normalize());
        let d_min = (bp[1] - bp[0]).norm().min((bp[3] - bp[2]).norm());
        // A direction whose ends move by up to ε turns by up to about 2ε/d.
        let angle_tol = (2.0 * self.eps / d_min).min(std::f64::consts::PI);
        // The angle test as a dot-product range (no acos in the inner loop).
        let cos_lo = (base_angle + angle_tol).min(std::f64::consts::PI).cos();
        let cos_hi = (base_angle - angle_tol).max(0.0).cos();
        let mut cross = [0.0; 16];
        for (i, j) in CROSS_PAIRS {
            cross[i * 4 + j] = (bp[i] - bp[j]).norm();
        }
        let cross_normals = self.cross_normal_ranges(&base.idx);

        let Scratch {
            grid,
            e1,
            dir1,
            hits,
            fits,
            ..
        } = scratch;
        e1.clear();
        dir1.clear();
        for &(a, b) in first {
            let (qa, qb) = (q[a as usize], q[b as usize]);
            e1.push(qa + (qb - qa) * base.r1);
            dir1.push((qb - qa).normalize());
        }
        grid.fill(e1, dir1);
        fits.clear();
        let queue_limit = FIT_QUEUE_FACTOR * self.options.max_verified_per_base;
        for (n, &(c, d)) in second.iter().enumerate() {
            if fits.len() >= queue_limit {
                break;
            }
            if n % 32 == 31 && self.timed_out() {
                outcome.timed_out = true;
                break;
            }
            let (qc, qd) = (q[c as usize], q[d as usize]);
            let e2 = qc + (qd - qc) * base.r2;
            let dir2 = (qd - qc).normalize();
            hits.clear();
            grid.for_each_within(&e2, self.eps, |k, dir1| {
                let (a, b) = first[k];
                if a != c
                    && a != d
                    && b != c
                    && b != d
                    && (cos_lo..=cos_hi).contains(&dir1.dot(&dir2))
                {
                    hits.push(k);
                }
            });
            for &k in hits.iter() {
                let (a, b) = first[k];
                outcome.sets += 1;
                let set = [a as usize, b as usize, c as usize, d as usize];
                // The 4 cross distances are rigid invariants that the pair and invariant-point
                // tests leave loose; holding them to the same ε as the pair lengths is ~20×
                // cheaper than the fit it saves.
                let cross_ok = CROSS_PAIRS.iter().all(|&(i, j)| {
                    ((q[set[i]] - q[set[j]]).norm() - cross[i * 4 + j]).abs() <= self.eps
                });
                let normals_ok = cross_ok
                    && cross_normals
                        .as_ref()
                        .is_none_or(|r| r.admit(&self.table.normals, set));
                if normals_ok && let Some(fit) = self.fit_set(set, &bp, &base.idx) {
                    fits.push(fit);
                }
            }
        }
    }

    /// The cross-pair normal angles a congruent set of the base `idx` must have, `None`
    /// without normal tests (see [`CrossNormals`]).
    fn cross_normal_ranges(&self, idx: &[usize; 4]) -> Option<CrossNormals> {
        let tol = self.options.max_normal_difference?;
        let n = self.sample.normals.as_ref()?;
        Some(CrossNormals::new(idx.map(|k| n[k]), tol))
    }

    /// The pose of one congruent set, if its fit and normals agree: `(rms, pose)`.
    fn fit_set(
        &self,
        model_idx: [usize; 4],
        base_pts: &[Point3<f64>; 4],
        base_idx: &[usize; 4],
    ) -> Option<(f64, Isometry3<f64>)> {
        let q = &self.table.samples;
        let from = model_idx.map(|k| q[k]);
        let fit = fit_rigid(&from, base_pts)?;
        if fit.rms > self.eps {
            return None;
        }
        if let (Some(tol), Some(sn)) = (self.options.max_normal_difference, &self.sample.normals) {
            let cos_tol = tol.cos();
            let ok = (0..4).all(|k| {
                let nm = fit.transform.rotation * self.table.normals[model_idx[k]];
                nm.dot(&sn[base_idx[k]]) >= cos_tol
            });
            if !ok {
                return None;
            }
        }
        Some((fit.rms, fit.transform))
    }

    /// Verifies the base's queued fits, best fit first, one per pose cell (see [`pose_key`]).
    fn verify_fits(&self, scratch: &mut Scratch, outcome: &mut BaseOutcome) {
        let Scratch { fits, seen, .. } = scratch;
        // Stable: equal residuals keep discovery order, so runs are reproducible.
        fits.sort_by(|a, b| a.0.total_cmp(&b.0));
        seen.clear();
        for (n, (_, pose)) in fits.iter().enumerate() {
            if outcome.verified >= self.options.max_verified_per_base {
                break;
            }
            if n % 16 == 15 && self.timed_out() {
                outcome.timed_out = true;
                break;
            }
            if !seen.insert(pose_key(pose, self.eps)) {
                outcome.duplicates += 1;
                continue;
            }
            outcome.verified += 1;
            if let Some(count) = lcp_count(
                self.model,
                &self.sample.points,
                pose,
                self.options.delta,
                self.min_count,
            ) {
                outcome.candidates.push(Candidate {
                    pose: *pose,
                    lcp: count as f64 / self.sample.points.len() as f64,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            if let Some(u) = v.try_normalize(1e-3) {
                return u;
            }
        }
    }

    /// Model normals that a rotation turns to within the tolerance of the observed ones are
    /// always admitted (the test only drops sets the fitted-normal test would drop), equal
    /// normals included; normals far from any rotation of the observed ones are not.
    #[test]
    fn cross_normals_admit_every_set_a_rotation_explains() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let tol = 20f64.to_radians();
        let (mut admitted, mut refused) = (0, 0);
        for trial in 0..20_000 {
            let model = [0; 4].map(|_| unit(&mut rng));
            let rotation = UnitQuaternion::from_scaled_axis(unit(&mut rng) * 2.0);
            // Observed: each rotated model normal tilted by up to `tol`.
            let observed = model.map(|n| {
                let r = rotation * n;
                // A turn about an axis perpendicular to `r` moves it by the full angle.
                let axis = r.cross(&unit(&mut rng)).normalize();
                UnitQuaternion::from_scaled_axis(axis * rng.random_range(0.0..tol * 0.999)) * r
            });
            let ranges = CrossNormals::new(observed, tol);
            assert!(ranges.admit(&model, [0, 1, 2, 3]), "trial {trial}");
            // Identical normals throughout: the rounding case.
            let same = [model[0]; 4];
            assert!(CrossNormals::new(same, tol).admit(&same, [0, 1, 2, 3]));
            // Unrelated model normals are refused often.
            let other = [0; 4].map(|_| unit(&mut rng));
            if ranges.admit(&other, [0, 1, 2, 3]) {
                admitted += 1;
            } else {
                refused += 1;
            }
        }
        assert!(refused > admitted, "{refused} refused, {admitted} admitted");
    }
}
