//! Seeded RANSAC plane fit: finds the resting surface inside a segment so that its points can
//! be removed before matching (a box's bottom face and the table are otherwise
//! indistinguishable to a congruent-set matcher).

use nalgebra::{Matrix3, Point3, SymmetricEigen, Unit, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use super::cloud::{PointCloud, first_non_finite};

/// A plane `normal · x + offset = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal. Oriented so that the frame origin (the camera, for a segment in the camera
    /// frame) lies on its positive side, which makes the sign reproducible.
    pub normal: Unit<Vector3<f64>>,
    /// Offset: `-normal · p` for any point `p` on the plane.
    pub offset: f64,
}

impl Plane {
    /// Signed distance of `p` from the plane (positive on the origin's side).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) + self.offset
    }
}

/// Options of [`fit_plane_ransac`].
#[derive(Debug, Clone, PartialEq)]
pub struct RansacPlaneOptions {
    /// Inlier distance in metres. Default 5 mm: several times the ~1 mm depth noise of
    /// Kinect-class cameras at 0.6 m (the paper's sensors, and the test data), the same as the
    /// matcher's δ.
    pub distance_threshold: f64,
    /// Hypotheses drawn. Default 1000 (Open3D's `segment_plane` example value): with 30 %
    /// outliers a 3-point sample is all-inlier with probability 0.34, so 1000 draws miss with
    /// probability below 1e-100.
    pub iterations: usize,
    /// Whether to refit the plane to the best hypothesis' inliers by least squares (PCA) and
    /// recount; default `true`, it removes the bias of a 3-point plane.
    pub refine: bool,
    /// Seed of the sampling; the same seed gives the same plane and inliers.
    pub seed: u64,
}

impl Default for RansacPlaneOptions {
    fn default() -> Self {
        Self {
            distance_threshold: 0.005,
            iterations: 1000,
            refine: true,
            seed: 0,
        }
    }
}

/// The plane found and which points lie on it.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFit {
    /// The fitted plane.
    pub plane: Plane,
    /// Indices of the points within `distance_threshold` of it, ascending.
    pub inliers: Vec<usize>,
}

/// Why [`fit_plane_ransac`] failed.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PlaneFitError {
    /// Fewer than 3 points.
    #[error("{got} points, a plane needs at least 3")]
    TooFewPoints {
        /// Points given.
        got: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Index of the offending point.
        index: usize,
    },
    /// An option is out of range.
    #[error("option `{name}` = {value} is out of range ({expected})")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// What would have been accepted.
        expected: &'static str,
    },
    /// Every sample was degenerate (collinear or coincident points).
    #[error("no non-degenerate 3-point sample in {iterations} draws (points collinear?)")]
    Degenerate {
        /// Draws made.
        iterations: usize,
    },
}

/// Fits the dominant plane of `cloud` by RANSAC (Fischler & Bolles 1981): the 3-point plane
/// with the most inliers, optionally refined by least squares.
///
/// # Errors
/// See [`PlaneFitError`].
pub fn fit_plane_ransac(
    cloud: &PointCloud,
    options: &RansacPlaneOptions,
) -> Result<PlaneFit, PlaneFitError> {
    let pts = &cloud.points;
    if pts.len() < 3 {
        return Err(PlaneFitError::TooFewPoints { got: pts.len() });
    }
    if let Some(index) = first_non_finite(pts) {
        return Err(PlaneFitError::NonFinite { index });
    }
    let t = options.distance_threshold;
    if !(t.is_finite() && t > 0.0) {
        return Err(PlaneFitError::InvalidOption {
            name: "distance_threshold",
            value: t,
            expected: "finite and > 0",
        });
    }
    if options.iterations == 0 {
        return Err(PlaneFitError::InvalidOption {
            name: "iterations",
            value: 0.0,
            expected: ">= 1",
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let n = pts.len();
    let mut best: Option<(Plane, usize)> = None;
    for _ in 0..options.iterations {
        let a = rng.random_range(0..n);
        let b = rng.random_range(0..n);
        let c = rng.random_range(0..n);
        if a == b || b == c || a == c {
            continue;
        }
        let Some(plane) = plane_through(&pts[a], &pts[b], &pts[c]) else {
            continue;
        };
        let count = pts
            .iter()
            .filter(|p| plane.signed_distance(p).abs() <= t)
            .count();
        if best.is_none_or(|(_, c)| count > c) {
            best = Some((plane, count));
        }
    }
    let Some((mut plane, _)) = best else {
        return Err(PlaneFitError::Degenerate {
            iterations: options.iterations,
        });
    };
    let mut inliers = inliers_of(pts, &plane, t);
    if options.refine
        && let Some(refined) = least_squares_plane(pts, &inliers)
    {
        let refined_inliers = inliers_of(pts, &refined, t);
        if refined_inliers.len() >= inliers.len() {
            plane = refined;
            inliers = refined_inliers;
        }
    }
    Ok(PlaneFit { plane, inliers })
}

fn inliers_of(pts: &[Point3<f64>], plane: &Plane, t: f64) -> Vec<usize> {
    (0..pts.len())
        .filter(|&i| plane.signed_distance(&pts[i]).abs() <= t)
        .collect()
}

/// Orients `normal` so the origin is on the positive side and builds the plane through `p`.
fn oriented(normal: Unit<Vector3<f64>>, p: &Point3<f64>) -> Plane {
    let offset = -normal.dot(&p.coords);
    if offset < 0.0 {
        Plane {
            normal: -normal,
            offset: -offset,
        }
    } else {
        Plane { normal, offset }
    }
}

fn plane_through(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Option<Plane> {
    let n = (b - a).cross(&(c - a));
    // Relative test: reject slivers whose normal is dominated by rounding.
    let scale = (b - a).norm() * (c - a).norm();
    if n.norm() <= 1e-9 * scale || scale == 0.0 {
        return None;
    }
    Some(oriented(Unit::new_normalize(n), a))
}

fn least_squares_plane(pts: &[Point3<f64>], idx: &[usize]) -> Option<Plane> {
    if idx.len() < 3 {
        return None;
    }
    let mean = idx.iter().fold(Vector3::zeros(), |a, &i| a + pts[i].coords) / idx.len() as f64;
    let mut cov = Matrix3::zeros();
    for &i in idx {
        let d = pts[i].coords - mean;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let n = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
    let n = Unit::try_new(n, 1e-12)?;
    Some(oriented(n, &Point3::from(mean)))
}
