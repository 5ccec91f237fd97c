//! Two-level clustering of pose candidates into a few hypotheses per object (paper Alg. 2,
//! lines 5–9): k-means on translations, then, inside each translation cluster, clustering of
//! rotations under a caller-supplied rotation distance.
//!
//! The second level is k-medoids (alternating Voronoi iteration, Park & Jun 2009) rather than
//! the paper's kernel k-means: both need only pairwise distances, so any symmetry-aware
//! distance plugs in, and the paper itself takes as representative "the point minimising the
//! sum of kernel distances to every other point in the cluster", which is a medoid. Distances
//! are O(m²) in the cluster size m, so clusters larger than `medoid_sample_size` are clustered
//! on a seeded subsample and every member is then assigned to its nearest medoid (CLARA,
//! Kaufman & Rousseeuw 1990); that keeps 20 000 candidates well inside the time budget where
//! the full kernel matrix (4·10⁸ entries) would take seconds, the cost the paper reports.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use super::super4pcs::Candidate;

/// Which member stands for a rotation cluster.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Representative {
    /// The medoid: the member with the least summed rotation distance to the others (on the
    /// subsample when the cluster was subsampled). The paper's choice; a real candidate, so
    /// translation and rotation stay consistent.
    Medoid,
    /// The member with the largest LCP: the candidate that best explains the segment.
    /// Default: the search starts from the pose that explains the observed points best.
    #[default]
    MaxLcp,
}

/// Options of [`cluster_candidates`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterOptions {
    /// Level-1 clusters (k of the translation k-means). Default 5: with 5 rotation clusters
    /// each, the paper's 25 hypotheses per object.
    pub translation_clusters: usize,
    /// Level-2 clusters per translation cluster. Default 5.
    pub rotation_clusters: usize,
    /// Iteration cap of both levels. Default 100 (both usually settle in under 20).
    pub max_iterations: usize,
    /// Largest translation cluster clustered on all its members; bigger ones are subsampled
    /// to this many. Default 256 (65 536 distances per cluster).
    pub medoid_sample_size: usize,
    /// How each rotation cluster's hypothesis is chosen. Default [`Representative::MaxLcp`].
    pub representative: Representative,
    /// Seed of the k-means++ / k-medoids++ seeding and of the subsampling.
    pub seed: u64,
}

impl Default for ClusterOptions {
    fn default() -> Self {
        Self {
            translation_clusters: 5,
            rotation_clusters: 5,
            max_iterations: 100,
            medoid_sample_size: 256,
            representative: Representative::default(),
            seed: 0,
        }
    }
}

/// One clustered pose hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hypothesis {
    /// The representative candidate's pose (`T_camera_model`).
    pub pose: Isometry3<f64>,
    /// The representative's LCP.
    pub lcp: f64,
    /// Largest LCP in the cluster.
    pub best_lcp: f64,
    /// Number of candidates in the cluster.
    pub size: usize,
    /// Index of the representative in the candidate slice.
    pub candidate: usize,
    /// Which translation cluster it came from.
    pub translation_cluster: usize,
}

/// Output of [`cluster_candidates`]: hypotheses sorted by `best_lcp`, largest first (the order
/// the scene search should try them in), ties by cluster size.
#[derive(Debug, Clone, PartialEq)]
pub struct Clustering {
    /// The hypotheses.
    pub hypotheses: Vec<Hypothesis>,
}

/// Why clustering failed.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ClusterError {
    /// No candidates to cluster.
    #[error("no candidates to cluster")]
    NoCandidates,
    /// A candidate's translation is not finite.
    #[error("candidate {index} has a non-finite translation")]
    NonFiniteCandidate {
        /// Offending index.
        index: usize,
    },
    /// The rotation distance returned NaN, infinity or a negative value.
    #[error("the rotation distance returned {value} for candidates {a} and {b}")]
    BadDistance {
        /// First candidate.
        a: usize,
        /// Second candidate.
        b: usize,
        /// Value returned.
        value: f64,
    },
    /// An option is out of range.
    #[error("option `{name}` = {value} must be >= 1")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Value given.
        value: usize,
    },
}

/// Clusters `candidates` into at most `translation_clusters × rotation_clusters` hypotheses.
/// `rotation_distance` must be a non-negative, symmetric distance on rotations, e.g.
/// [`geodesic_distance`](super::rigid::geodesic_distance) or a symmetry-aware one.
///
/// # Errors
/// See [`ClusterError`].
pub fn cluster_candidates<D>(
    candidates: &[Candidate],
    options: &ClusterOptions,
    rotation_distance: D,
) -> Result<Clustering, ClusterError>
where
    D: Fn(&UnitQuaternion<f64>, &UnitQuaternion<f64>) -> f64,
{
    if candidates.is_empty() {
        return Err(ClusterError::NoCandidates);
    }
    for (name, value) in [
        ("translation_clusters", options.translation_clusters),
        ("rotation_clusters", options.rotation_clusters),
        ("max_iterations", options.max_iterations),
        ("medoid_sample_size", options.medoid_sample_size),
    ] {
        if value == 0 {
            return Err(ClusterError::InvalidOption { name, value });
        }
    }
    if let Some(index) = candidates
        .iter()
        .position(|c| !c.pose.translation.vector.iter().all(|v| v.is_finite()))
    {
        return Err(ClusterError::NonFiniteCandidate { index });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let translations: Vec<Vector3<f64>> = candidates
        .iter()
        .map(|c| c.pose.translation.vector)
        .collect();
    let groups = kmeans(
        &translations,
        options.translation_clusters,
        options.max_iterations,
        &mut rng,
    );
    let dist = |a: usize, b: usize| -> Result<f64, ClusterError> {
        let v = rotation_distance(&candidates[a].pose.rotation, &candidates[b].pose.rotation);
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(ClusterError::BadDistance { a, b, value: v })
        }
    };
    let mut hypotheses = Vec::new();
    for (t, members) in groups.iter().enumerate() {
        for cluster in kmedoids(members, options, &mut rng, &dist)? {
            let best = *cluster
                .members
                .iter()
                .max_by(|&&a, &&b| {
                    candidates[a]
                        .lcp
                        .total_cmp(&candidates[b].lcp)
                        .then(b.cmp(&a))
                })
                .unwrap_or(&cluster.medoid);
            let rep = match options.representative {
                Representative::Medoid => cluster.medoid,
                Representative::MaxLcp => best,
            };
            hypotheses.push(Hypothesis {
                pose: candidates[rep].pose,
                lcp: candidates[rep].lcp,
                best_lcp: candidates[best].lcp,
                size: cluster.members.len(),
                candidate: rep,
                translation_cluster: t,
            });
        }
    }
    hypotheses.sort_by(|a, b| {
        b.best_lcp
            .total_cmp(&a.best_lcp)
            .then(b.size.cmp(&a.size))
            .then(a.candidate.cmp(&b.candidate))
    });
    Ok(Clustering { hypotheses })
}

/// Lloyd's k-means with k-means++ seeding (Arthur & Vassilvitskii 2007). Returns the member
/// indices of each non-empty cluster, ascending.
fn kmeans(
    points: &[Vector3<f64>],
    k: usize,
    max_iter: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<usize>> {
    let n = points.len();
    let mut centers = vec![points[rng.random_range(0..n)]];
    let mut d2: Vec<f64> = points
        .iter()
        .map(|p| (p - centers[0]).norm_squared())
        .collect();
    while centers.len() < k {
        let total: f64 = d2.iter().sum();
        if total <= 0.0 {
            break; // Fewer distinct points than k.
        }
        let next = points[weighted_pick(&d2, total, rng)];
        for (d, p) in d2.iter_mut().zip(points) {
            *d = d.min((p - next).norm_squared());
        }
        centers.push(next);
    }
    let mut assign: Vec<usize> = points.iter().map(|p| nearest_center(&centers, p)).collect();
    for _ in 0..max_iter {
        let mut sums = vec![(Vector3::zeros(), 0usize); centers.len()];
        for (a, p) in assign.iter().zip(points) {
            sums[*a].0 += p;
            sums[*a].1 += 1;
        }
        for (c, (s, m)) in centers.iter_mut().zip(&sums) {
            if *m > 0 {
                *c = s / *m as f64;
            }
        }
        let mut changed = false;
        for (a, p) in assign.iter_mut().zip(points) {
            let best = nearest_center(&centers, p);
            changed |= best != *a;
            *a = best;
        }
        if !changed {
            break;
        }
    }
    let mut groups = vec![Vec::new(); centers.len()];
    for (i, a) in assign.iter().enumerate() {
        groups[*a].push(i);
    }
    groups.retain(|g| !g.is_empty());
    groups
}

fn nearest_center(centers: &[Vector3<f64>], p: &Vector3<f64>) -> usize {
    let mut best = 0;
    let mut bd = f64::INFINITY;
    for (i, c) in centers.iter().enumerate() {
        let d = (p - c).norm_squared();
        if d < bd {
            bd = d;
            best = i;
        }
    }
    best
}

/// Index drawn with probability proportional to `weights` (summing to `total` > 0).
fn weighted_pick(weights: &[f64], total: f64, rng: &mut ChaCha8Rng) -> usize {
    let mut x = rng.random_range(0.0..total);
    for (i, w) in weights.iter().enumerate() {
        if x < *w {
            return i;
        }
        x -= w;
    }
    // Rounding: the last positive weight.
    weights.iter().rposition(|w| *w > 0.0).unwrap_or(0)
}

/// A rotation cluster: candidate indices and the medoid.
struct RotationCluster {
    medoid: usize,
    members: Vec<usize>,
}

/// k-medoids of candidate indices `members` (see the module docs).
fn kmedoids(
    members: &[usize],
    options: &ClusterOptions,
    rng: &mut ChaCha8Rng,
    dist: &dyn Fn(usize, usize) -> Result<f64, ClusterError>,
) -> Result<Vec<RotationCluster>, ClusterError> {
    let k = options.rotation_clusters;
    // The working sample: all members, or a seeded subset.
    let mut sample: Vec<usize> = members.to_vec();
    if sample.len() > options.medoid_sample_size {
        for i in 0..options.medoid_sample_size {
            let j = rng.random_range(i..sample.len());
            sample.swap(i, j);
        }
        sample.truncate(options.medoid_sample_size);
        sample.sort_unstable();
    }
    let s = sample.len();
    let mut m = vec![0.0; s * s];
    for i in 0..s {
        for j in i + 1..s {
            let d = dist(sample[i], sample[j])?;
            m[i * s + j] = d;
            m[j * s + i] = d;
        }
    }
    // k-medoids++ seeding on the sample.
    let mut medoids = vec![rng.random_range(0..s)];
    let mut nearest: Vec<f64> = (0..s).map(|i| m[i * s + medoids[0]].powi(2)).collect();
    while medoids.len() < k {
        let total: f64 = nearest.iter().sum();
        if total <= 0.0 {
            break;
        }
        let next = weighted_pick(&nearest, total, rng);
        for (i, d) in nearest.iter_mut().enumerate() {
            *d = d.min(m[i * s + next].powi(2));
        }
        medoids.push(next);
    }
    let assign_sample = |medoids: &[usize]| -> Vec<usize> {
        (0..s)
            .map(|i| {
                (0..medoids.len())
                    .min_by(|&a, &b| m[i * s + medoids[a]].total_cmp(&m[i * s + medoids[b]]))
                    .unwrap_or(0)
            })
            .collect()
    };
    for _ in 0..options.max_iterations {
        let assign = assign_sample(&medoids);
        let mut changed = false;
        for (c, med) in medoids.iter_mut().enumerate() {
            let group: Vec<usize> = (0..s).filter(|&i| assign[i] == c).collect();
            let best = group
                .iter()
                .copied()
                .min_by(|&a, &b| {
                    let sa: f64 = group.iter().map(|&j| m[a * s + j]).sum();
                    let sb: f64 = group.iter().map(|&j| m[b * s + j]).sum();
                    sa.total_cmp(&sb).then(a.cmp(&b))
                })
                .unwrap_or(*med);
            if best != *med {
                *med = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    // Assign every member (not only the sample) to its nearest medoid.
    let medoid_ids: Vec<usize> = medoids.iter().map(|&i| sample[i]).collect();
    let mut clusters: Vec<RotationCluster> = medoid_ids
        .iter()
        .map(|&medoid| RotationCluster {
            medoid,
            members: Vec::new(),
        })
        .collect();
    for &c in members {
        let mut best = 0;
        let mut bd = f64::INFINITY;
        for (i, &med) in medoid_ids.iter().enumerate() {
            let d = if c == med { 0.0 } else { dist(c, med)? };
            if d < bd {
                bd = d;
                best = i;
            }
        }
        clusters[best].members.push(c);
    }
    clusters.retain(|c| !c.members.is_empty());
    Ok(clusters)
}
