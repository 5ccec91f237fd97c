//! The options of a matching run ([`Super4pcsOptions`], with its fast-mode [`EarlyStop`] rule)
//! and their validation: every tuning constant of the search, with the measurement behind its
//! default, in one place.

use std::time::Duration;

use super::MatchError;

/// Options of [`match_segment`]. Defaults follow the paper's code (`PhysimGlobalPose`,
/// `super4pcs_test.cc`: δ = 3.5–5 mm, overlap 0.5, 300 samples, 1 s) and the 4PCS reference
/// implementation (`4pcs.cc`) where the paper's code keeps its constants.
///
/// [`match_segment`]: super::match_segment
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
    pub(super) fn converged(&self, tried: usize, progress_at: usize) -> bool {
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
    ///
    /// [`PairTable`]: super::PairTable
    pub fn model_spacing(&self) -> f64 {
        1.5 * self.delta
    }

    pub(super) fn epsilon(&self) -> f64 {
        self.tolerance_factor * self.delta
    }

    pub(super) fn bases(&self) -> usize {
        self.max_bases.unwrap_or_else(|| {
            let p = self.overlap.powi(4);
            let n = (1e-5f64).ln() / (1.0 - p).ln() / 0.3;
            n.ceil().clamp(4.0, 1e7) as usize
        })
    }
}

pub(super) fn validate_options(o: &Super4pcsOptions) -> Result<(), MatchError> {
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
