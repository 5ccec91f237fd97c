//! The per-model pair index ([`PairTable`]; [the module docs](super) say why it stands in for
//! Super4PCS' sphere rasterisation), the angle invariants of a pair, and the table's query: the
//! model pairs congruent to one pair of a base's points.

use nalgebra::{Point3, Vector3};

use super::MatchError;
use super::verification::RunContext;
use crate::pose::cloud::{bounding_box, voxel_keys};
use crate::pose::model::ModelIndex;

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
    pub(super) samples: Vec<Point3<f64>>,
    pub(super) normals: Vec<Vector3<f64>>,
    pairs: Vec<Pair>,
    pub(super) spacing: f64,
    pub(super) lo: Point3<f64>,
    pub(super) hi: Point3<f64>,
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
pub(super) fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.dot(b).clamp(-1.0, 1.0).acos()
}

/// Normal invariants of an ordered pair: angle of each normal to the direction, and between.
#[derive(Clone, Copy)]
struct PairFeatures {
    alpha_a: f64,
    alpha_b: f64,
    beta: f64,
}

impl RunContext<'_> {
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
    pub(super) fn collect_pairs(&self, a: usize, b: usize, out: &mut Vec<(u32, u32)>) {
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
}
