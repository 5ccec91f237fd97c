//! Point clouds and the filters that turn a raw depth segment into matcher input: voxel-grid
//! downsampling, normal estimation, statistical outlier removal.
//!
//! Segments arrive in the camera frame from [`extract_segment`](super::segment::extract_segment);
//! models arrive in their own frame, sampled from the mesh. Both are a [`PointCloud`].

use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, Vector3};
use thiserror::Error;

use super::kdtree::{PointTree, TreeError};

/// Points with optional per-point unit normals.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// The points, in whatever frame the producer documents (camera frame for segments, model
    /// frame for models).
    pub points: Vec<Point3<f64>>,
    /// Unit normals, one per point when present. Segment normals point towards the camera;
    /// model normals point out of the object.
    pub normals: Option<Vec<Vector3<f64>>>,
}

/// Why a cloud operation failed.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum CloudError {
    /// The cloud has no points.
    #[error("the point cloud is empty")]
    Empty,
    /// A point coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Index of the offending point.
        index: usize,
    },
    /// The normals vector does not have one entry per point.
    #[error("{normals} normals for {points} points")]
    NormalsLength {
        /// Number of points.
        points: usize,
        /// Number of normals.
        normals: usize,
    },
    /// Fewer points than the operation needs.
    #[error("{got} points, at least {needed} needed")]
    TooFewPoints {
        /// Minimum the operation needs.
        needed: usize,
        /// Points in the cloud.
        got: usize,
    },
    /// More points than a k-d tree can index.
    #[error("{len} points exceed the k-d tree's index range")]
    TooManyPoints {
        /// Points in the cloud.
        len: usize,
    },
    /// A parameter is out of its valid range.
    #[error("parameter `{name}` = {value} is out of range ({expected})")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// What would have been accepted.
        expected: &'static str,
    },
}

impl From<TreeError> for CloudError {
    fn from(e: TreeError) -> Self {
        match e {
            TreeError::Empty => Self::Empty,
            TreeError::NonFinite { index } => Self::NonFinite { index },
            TreeError::TooManyPoints { len } => Self::TooManyPoints { len },
        }
    }
}

/// Result of [`PointCloud::remove_statistical_outliers`].
#[derive(Debug, Clone, PartialEq)]
pub struct OutlierRemoval {
    /// The points that were kept, in their original order.
    pub cloud: PointCloud,
    /// Index in the input of each kept point.
    pub kept: Vec<usize>,
}

impl PointCloud {
    /// A cloud without normals.
    pub fn new(points: Vec<Point3<f64>>) -> Self {
        Self {
            points,
            normals: None,
        }
    }

    /// A cloud with one normal per point.
    ///
    /// # Errors
    /// [`CloudError::NormalsLength`] if the lengths differ.
    pub fn with_normals(
        points: Vec<Point3<f64>>,
        normals: Vec<Vector3<f64>>,
    ) -> Result<Self, CloudError> {
        if points.len() != normals.len() {
            return Err(CloudError::NormalsLength {
                points: points.len(),
                normals: normals.len(),
            });
        }
        Ok(Self {
            points,
            normals: Some(normals),
        })
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Checks that the cloud is non-empty, every coordinate is finite, and normals (if any)
    /// match the points in number.
    ///
    /// # Errors
    /// [`CloudError::Empty`], [`CloudError::NonFinite`], [`CloudError::NormalsLength`].
    pub fn validate(&self) -> Result<(), CloudError> {
        if self.points.is_empty() {
            return Err(CloudError::Empty);
        }
        if let Some(index) = first_non_finite(&self.points) {
            return Err(CloudError::NonFinite { index });
        }
        if let Some(n) = &self.normals
            && n.len() != self.points.len()
        {
            return Err(CloudError::NormalsLength {
                points: self.points.len(),
                normals: n.len(),
            });
        }
        Ok(())
    }

    /// The cloud mapped by `pose` (normals rotated with it).
    pub fn transformed(&self, pose: &Isometry3<f64>) -> PointCloud {
        PointCloud {
            points: self.points.iter().map(|p| pose * p).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|n| n.iter().map(|v| pose.rotation * v).collect()),
        }
    }

    /// The points at `indices` (in that order), with their normals.
    ///
    /// # Panics
    /// If an index is out of bounds.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        PointCloud {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|n| indices.iter().map(|&i| n[i]).collect()),
        }
    }

    /// Every point except those at `indices` (e.g. the inliers of the resting plane).
    /// Out-of-range indices are ignored.
    pub fn without(&self, indices: &[usize]) -> PointCloud {
        let mut drop = vec![false; self.points.len()];
        for &i in indices {
            if let Some(d) = drop.get_mut(i) {
                *d = true;
            }
        }
        let keep: Vec<usize> = (0..self.points.len()).filter(|&i| !drop[i]).collect();
        self.select(&keep)
    }

    /// Axis-aligned bounding box `(min, max)`, or `None` for an empty cloud.
    pub fn bounding_box(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        bounding_box(&self.points)
    }

    /// Length of the bounding-box diagonal (0 for an empty cloud): the scale against which
    /// distance parameters are sanity-checked.
    pub fn extent(&self) -> f64 {
        self.bounding_box().map_or(0.0, |(lo, hi)| (hi - lo).norm())
    }

    /// Mean of the points, or `None` for an empty cloud.
    pub fn centroid(&self) -> Option<Point3<f64>> {
        if self.points.is_empty() {
            return None;
        }
        let sum = self
            .points
            .iter()
            .fold(Vector3::zeros(), |acc, p| acc + p.coords);
        Some(Point3::from(sum / self.points.len() as f64))
    }

    /// Voxel-grid downsampling: one point per occupied cube of side `voxel_size`, the centroid
    /// of the points that fell in it (as Open3D's `voxel_down_sample`), so the output keeps the
    /// surface's position rather than snapping to a lattice. Normals are averaged and
    /// renormalised. The output is ordered by voxel coordinate, so it does not depend on the
    /// input order's accidents beyond which points share a voxel.
    ///
    /// # Errors
    /// [`CloudError::InvalidParameter`] for a non-positive or non-finite voxel, or one so
    /// small that voxel coordinates would overflow; the errors of [`PointCloud::validate`].
    pub fn voxel_downsample(&self, voxel_size: f64) -> Result<PointCloud, CloudError> {
        self.validate()?;
        if !(voxel_size.is_finite() && voxel_size > 0.0) {
            return Err(CloudError::InvalidParameter {
                name: "voxel_size",
                value: voxel_size,
                expected: "finite and > 0",
            });
        }
        let keys = voxel_keys(&self.points, voxel_size)?;
        let mut order: Vec<usize> = (0..self.points.len()).collect();
        order.sort_by_key(|&i| keys[i]);
        let mut points = Vec::new();
        let mut normals = self.normals.as_ref().map(|_| Vec::new());
        let mut start = 0;
        while start < order.len() {
            let key = keys[order[start]];
            let mut end = start;
            let mut sum = Vector3::zeros();
            let mut nsum = Vector3::zeros();
            while end < order.len() && keys[order[end]] == key {
                let i = order[end];
                sum += self.points[i].coords;
                if let Some(n) = &self.normals {
                    nsum += n[i];
                }
                end += 1;
            }
            points.push(Point3::from(sum / (end - start) as f64));
            if let (Some(out), Some(n)) = (normals.as_mut(), &self.normals) {
                // Opposing normals in one voxel cancel; fall back to the first one.
                out.push(nsum.try_normalize(1e-12).unwrap_or(n[order[start]]));
            }
            start = end;
        }
        Ok(PointCloud { points, normals })
    }

    /// Estimates a unit normal per point by principal component analysis of its `k` nearest
    /// neighbours (itself included): the eigenvector of the smallest eigenvalue of their
    /// covariance. Each normal is flipped to face `viewpoint` (for a segment in the camera
    /// frame, the origin), which is the orientation the matcher's normal tests assume.
    /// Where the neighbourhood is degenerate (all points coincide) the normal is the unit
    /// direction to the viewpoint.
    ///
    /// # Errors
    /// [`CloudError::InvalidParameter`] if `k < 3`; [`CloudError::TooFewPoints`] if the cloud
    /// has fewer than 3 points; the errors of [`PointCloud::validate`].
    pub fn estimate_normals(
        &mut self,
        k: usize,
        viewpoint: &Point3<f64>,
    ) -> Result<(), CloudError> {
        self.normals = None;
        self.validate()?;
        if k < 3 {
            return Err(CloudError::InvalidParameter {
                name: "k",
                value: k as f64,
                expected: ">= 3",
            });
        }
        if self.points.len() < 3 {
            return Err(CloudError::TooFewPoints {
                needed: 3,
                got: self.points.len(),
            });
        }
        let tree = PointTree::new(&self.points)?;
        let normals = self
            .points
            .iter()
            .map(|p| {
                let nbrs = tree.k_nearest(p, k);
                let mean = nbrs
                    .iter()
                    .fold(Vector3::zeros(), |a, n| a + self.points[n.index].coords)
                    / nbrs.len() as f64;
                let mut cov = Matrix3::zeros();
                for n in &nbrs {
                    let d = self.points[n.index].coords - mean;
                    cov += d * d.transpose();
                }
                let to_view = viewpoint - p;
                let normal = smallest_eigenvector(&cov)
                    .or_else(|| to_view.try_normalize(1e-12))
                    .unwrap_or_else(Vector3::z);
                if normal.dot(&to_view) < 0.0 {
                    -normal
                } else {
                    normal
                }
            })
            .collect();
        self.normals = Some(normals);
        Ok(())
    }

    /// Statistical outlier removal (as PCL's `StatisticalOutlierRemoval` and Open3D's
    /// `remove_statistical_outlier`): for each point the mean distance to its `k` nearest
    /// neighbours; points whose mean exceeds the cloud-wide mean by more than
    /// `std_ratio` standard deviations are dropped. Removes the flying pixels and stray
    /// returns that a segment picks up at depth discontinuities.
    ///
    /// # Errors
    /// [`CloudError::InvalidParameter`] if `k == 0` or `std_ratio` is not finite;
    /// [`CloudError::TooFewPoints`] if the cloud has at most `k` points; the errors of
    /// [`PointCloud::validate`].
    pub fn remove_statistical_outliers(
        &self,
        k: usize,
        std_ratio: f64,
    ) -> Result<OutlierRemoval, CloudError> {
        self.validate()?;
        if k == 0 {
            return Err(CloudError::InvalidParameter {
                name: "k",
                value: 0.0,
                expected: ">= 1",
            });
        }
        if !std_ratio.is_finite() {
            return Err(CloudError::InvalidParameter {
                name: "std_ratio",
                value: std_ratio,
                expected: "finite",
            });
        }
        if self.points.len() <= k {
            return Err(CloudError::TooFewPoints {
                needed: k + 1,
                got: self.points.len(),
            });
        }
        let tree = PointTree::new(&self.points)?;
        let mean_dist: Vec<f64> = self
            .points
            .iter()
            .map(|p| {
                // The first neighbour is the point itself.
                let nbrs = tree.k_nearest(p, k + 1);
                nbrs.iter()
                    .skip(1)
                    .map(|n| n.distance_squared.sqrt())
                    .sum::<f64>()
                    / k as f64
            })
            .collect();
        let n = mean_dist.len() as f64;
        let mean = mean_dist.iter().sum::<f64>() / n;
        let var = mean_dist.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n;
        let limit = mean + std_ratio * var.sqrt();
        let kept: Vec<usize> = (0..mean_dist.len())
            .filter(|&i| mean_dist[i] <= limit)
            .collect();
        Ok(OutlierRemoval {
            cloud: self.select(&kept),
            kept,
        })
    }
}

/// Index of the first point with a non-finite coordinate.
pub(crate) fn first_non_finite(points: &[Point3<f64>]) -> Option<usize> {
    points
        .iter()
        .position(|p| !p.coords.iter().all(|c| c.is_finite()))
}

/// Axis-aligned bounding box of `points`.
pub(crate) fn bounding_box(points: &[Point3<f64>]) -> Option<(Point3<f64>, Point3<f64>)> {
    let first = points.first()?;
    Some(
        points
            .iter()
            .fold((*first, *first), |(lo, hi), p| (lo.inf(p), hi.sup(p))),
    )
}

/// Integer voxel coordinates of each point.
pub(crate) fn voxel_keys(points: &[Point3<f64>], voxel: f64) -> Result<Vec<[i64; 3]>, CloudError> {
    // 2^52 keeps the floor exact and far from i64 overflow.
    const LIMIT: f64 = 4.5e15;
    points
        .iter()
        .map(|p| {
            let s = p.coords / voxel;
            if s.iter().any(|c| c.abs() > LIMIT) {
                return Err(CloudError::InvalidParameter {
                    name: "voxel_size",
                    value: voxel,
                    expected: "large enough that coordinates / voxel_size fit in i64",
                });
            }
            Ok([s.x.floor() as i64, s.y.floor() as i64, s.z.floor() as i64])
        })
        .collect()
}

/// Unit eigenvector of the smallest eigenvalue, or `None` if the matrix is (numerically) zero.
fn smallest_eigenvector(cov: &Matrix3<f64>) -> Option<Vector3<f64>> {
    if cov.norm() <= f64::MIN_POSITIVE {
        return None;
    }
    let eig = SymmetricEigen::new(*cov);
    let i = eig.eigenvalues.imin();
    eig.eigenvectors.column(i).into_owned().try_normalize(1e-12)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normals_of_a_plane_face_the_viewpoint() {
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                pts.push(Point3::new(i as f64 * 0.005, j as f64 * 0.005, 0.6));
            }
        }
        let mut c = PointCloud::new(pts);
        c.estimate_normals(10, &Point3::origin()).unwrap();
        for n in c.normals.as_ref().unwrap() {
            assert!((n - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9, "{n}");
        }
    }

    #[test]
    fn with_normals_checks_lengths() {
        let e = PointCloud::with_normals(vec![Point3::origin()], vec![]).unwrap_err();
        assert_eq!(
            e,
            CloudError::NormalsLength {
                points: 1,
                normals: 0
            }
        );
    }

    #[test]
    fn without_drops_listed_points() {
        let c = PointCloud::new((0..5).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect());
        let w = c.without(&[1, 3, 99]);
        assert_eq!(
            w.points.iter().map(|p| p.x).collect::<Vec<_>>(),
            vec![0.0, 2.0, 4.0]
        );
    }
}
