//! A k-d tree over 3-D points: the one spatial index every stage of `pose` shares.
//!
//! A thin wrapper over kiddo's immutable tree so that callers speak `Point3<f64>` and `usize`
//! indices, and so that the tree's layout (bucket size, stem strategy) is chosen in one place.
//! Every query here runs without heap allocation except [`PointTree::k_nearest`], which
//! returns a `Vec` and is meant for preprocessing (normals, outlier removal), not hot loops.

use std::num::NonZero;

use kiddo::{Eytzinger, KdTree, SquaredEuclidean, VecOfArenas};
use nalgebra::Point3;
use thiserror::Error;

/// Points per leaf. Kiddo's default is 32; on the small trees used here (a few thousand model
/// points) a nearest-neighbour query is dominated by scanning leaves, and 8 scans fewer points
/// per query (measured with a standalone probe: 255 → 206 ns).
const BUCKET: usize = 8;

type Tree = KdTree<f64, u32, Eytzinger, VecOfArenas<f64, u32, 3, BUCKET>, 3, BUCKET>;

/// Why a [`PointTree`] could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum TreeError {
    /// No points: a tree with nothing in it cannot answer a nearest-neighbour query.
    #[error("cannot build a k-d tree over zero points")]
    Empty,
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Index of the offending point.
        index: usize,
    },
    /// More points than the tree's `u32` item indices can address.
    #[error("{len} points exceed the k-d tree's u32 index range")]
    TooManyPoints {
        /// Number of points passed in.
        len: usize,
    },
}

/// One neighbour found by a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index of the point in the slice the tree was built from.
    pub index: usize,
    /// Squared Euclidean distance from the query point.
    pub distance_squared: f64,
}

/// An immutable k-d tree over a fixed set of 3-D points (never empty).
pub struct PointTree {
    tree: Tree,
    len: usize,
}

impl std::fmt::Debug for PointTree {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointTree").field("len", &self.len).finish()
    }
}

impl PointTree {
    /// Builds the tree; point `i` of `points` is reported as index `i` by every query.
    ///
    /// # Errors
    /// [`TreeError::Empty`], [`TreeError::NonFinite`] or [`TreeError::TooManyPoints`].
    pub fn new(points: &[Point3<f64>]) -> Result<Self, TreeError> {
        if points.is_empty() {
            return Err(TreeError::Empty);
        }
        if u32::try_from(points.len()).is_err() {
            return Err(TreeError::TooManyPoints { len: points.len() });
        }
        let mut coords = Vec::with_capacity(points.len());
        for (index, p) in points.iter().enumerate() {
            if !p.coords.iter().all(|c| c.is_finite()) {
                return Err(TreeError::NonFinite { index });
            }
            coords.push([p.x, p.y, p.z]);
        }
        let tree = Tree::new_from_slice(&coords)
            .map_err(|_| TreeError::TooManyPoints { len: points.len() })?;
        Ok(Self {
            tree,
            len: points.len(),
        })
    }

    /// Number of points in the tree (at least one).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always `false`: a tree is never empty. Present for API symmetry with `len`.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The nearest point to `query` (exact). Does not allocate.
    #[inline]
    pub fn nearest(&self, query: &Point3<f64>) -> Neighbour {
        let r = self
            .tree
            .query(&[query.x, query.y, query.z])
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        Neighbour {
            index: r.item as usize,
            distance_squared: r.distance,
        }
    }

    /// The nearest point to `query` if one lies within `radius` (inclusive), else `None`.
    /// Does not allocate.
    ///
    /// Much cheaper than [`PointTree::nearest`] for queries far from every point (the search
    /// never leaves the `radius` ball; measured 1 µs → 0.13 µs on a 2000-point model for
    /// queries 0–10 cm off it), which is what LCP and ICP ask about outliers and wrong poses.
    #[inline]
    pub fn nearest_within(&self, query: &Point3<f64>, radius: f64) -> Option<Neighbour> {
        let mut best: Option<Neighbour> = None;
        self.for_each_within(query, radius, |n| {
            if best.is_none_or(|b| {
                n.distance_squared < b.distance_squared
                    || (n.distance_squared == b.distance_squared && n.index < b.index)
            }) {
                best = Some(n);
            }
        });
        best
    }

    /// The `k` nearest points to `query`, nearest first (fewer if the tree is smaller).
    /// Allocates the returned vector.
    pub fn k_nearest(&self, query: &Point3<f64>, k: usize) -> Vec<Neighbour> {
        let Some(k) = NonZero::new(k.min(self.len)) else {
            return Vec::new();
        };
        self.tree
            .query(&[query.x, query.y, query.z])
            .nearest_n::<SquaredEuclidean<f64>>(k)
            .execute()
            .into_iter()
            .map(|r| Neighbour {
                index: r.item as usize,
                distance_squared: r.distance,
            })
            .collect()
    }

    /// Calls `visit` for every point within `radius` of `query` (inclusive), in no particular
    /// order. Does not allocate.
    pub fn for_each_within(
        &self,
        query: &Point3<f64>,
        radius: f64,
        mut visit: impl FnMut(Neighbour),
    ) {
        self.tree
            .query(&[query.x, query.y, query.z])
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .unsorted()
            .visit(|r| {
                visit(Neighbour {
                    index: r.item as usize,
                    distance_squared: r.distance,
                })
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Vec<Point3<f64>> {
        let mut v = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                for k in 0..10 {
                    v.push(Point3::new(i as f64, j as f64, k as f64) * 0.01);
                }
            }
        }
        v
    }

    #[test]
    fn nearest_matches_brute_force() {
        let pts = grid();
        let tree = PointTree::new(&pts).unwrap();
        for q in [
            Point3::new(0.0412, 0.0377, 0.0911),
            Point3::new(-0.5, 0.2, 0.3),
            Point3::new(0.05, 0.05, 0.05),
        ] {
            let n = tree.nearest(&q);
            let best = pts
                .iter()
                .map(|p| (p - q).norm_squared())
                .fold(f64::INFINITY, f64::min);
            assert!((n.distance_squared - best).abs() < 1e-15);
            assert!(((pts[n.index] - q).norm_squared() - best).abs() < 1e-15);
        }
    }

    #[test]
    fn within_and_knn_agree_with_brute_force() {
        let pts = grid();
        let tree = PointTree::new(&pts).unwrap();
        let q = Point3::new(0.043, 0.051, 0.049);
        let mut found = Vec::new();
        tree.for_each_within(&q, 0.015, |n| found.push(n.index));
        found.sort_unstable();
        let mut expect: Vec<usize> = (0..pts.len())
            .filter(|&i| (pts[i] - q).norm() <= 0.015)
            .collect();
        expect.sort_unstable();
        assert_eq!(found, expect);
        let nw = tree.nearest_within(&q, 0.015).unwrap();
        assert_eq!(nw, tree.nearest(&q));
        assert!(
            tree.nearest_within(&Point3::new(1.0, 1.0, 1.0), 0.1)
                .is_none()
        );
        let knn = tree.k_nearest(&q, 5);
        assert_eq!(knn.len(), 5);
        assert!(
            knn.windows(2)
                .all(|w| w[0].distance_squared <= w[1].distance_squared)
        );
    }

    #[test]
    fn rejects_empty_and_nan() {
        assert_eq!(PointTree::new(&[]).unwrap_err(), TreeError::Empty);
        let pts = [Point3::new(0.0, 0.0, 0.0), Point3::new(f64::NAN, 0.0, 0.0)];
        assert_eq!(
            PointTree::new(&pts).unwrap_err(),
            TreeError::NonFinite { index: 1 }
        );
    }
}
