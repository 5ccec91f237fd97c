//! A plane in a point cloud: RANSAC for the inliers, then the total least squares plane of
//! those inliers (their centroid and the scatter's least direction).
//!
//! Why both: RANSAC alone gives a plane through three points, as noisy as they are; the least
//! squares fit alone is pulled by whatever else is in view (an object, the board, a wall).

use nalgebra::{Matrix3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A plane `n · p = d` with a unit normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: Vector3<f64>,
    /// Offset along the normal, m.
    pub offset: f64,
}

impl Plane {
    /// Signed distance of `p` from the plane, m.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.offset
    }

    /// The same plane with its normal on the side of `towards`.
    pub fn facing(self, towards: &Vector3<f64>) -> Plane {
        if self.normal.dot(towards) < 0.0 {
            Plane {
                normal: -self.normal,
                offset: -self.offset,
            }
        } else {
            self
        }
    }
}

/// How the plane is searched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneOptions {
    /// A point within this of a candidate plane is its inlier, m (3 mm: several times the
    /// depth noise at arm's length, less than a flat object's thickness).
    pub inlier_distance: f64,
    /// RANSAC candidates.
    pub iterations: usize,
    /// Seeds the candidates.
    pub seed: u64,
}

impl Default for PlaneOptions {
    fn default() -> Self {
        PlaneOptions {
            inlier_distance: 0.003,
            iterations: 200,
            seed: 1,
        }
    }
}

/// A fitted plane and its support.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFit {
    /// The least squares plane of the inliers.
    pub plane: Plane,
    /// Indices of the inliers in the input.
    pub inliers: Vec<usize>,
    /// The inliers' RMS distance from the plane, m.
    pub rms: f64,
}

/// The dominant plane of `points`; `None` with fewer than 3 points or no plane through
/// three of them.
pub fn fit_plane(points: &[Point3<f64>], options: &PlaneOptions) -> Option<PlaneFit> {
    if points.len() < 3 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..options.iterations {
        let [a, b, c] = [0; 3].map(|_| points[rng.random_range(0..points.len())]);
        let Some(normal) = (b - a).cross(&(c - a)).try_normalize(1e-12) else {
            continue;
        };
        let candidate = Plane {
            normal,
            offset: normal.dot(&a.coords),
        };
        let count = points
            .iter()
            .filter(|p| candidate.distance(p).abs() <= options.inlier_distance)
            .count();
        if best.is_none_or(|(n, _)| count > n) {
            best = Some((count, candidate));
        }
    }
    let (_, candidate) = best?;
    let inliers: Vec<usize> = (0..points.len())
        .filter(|&i| candidate.distance(&points[i]).abs() <= options.inlier_distance)
        .collect();
    let plane = least_squares(inliers.iter().map(|&i| &points[i]))?.facing(&candidate.normal);
    let rms = (inliers
        .iter()
        .map(|&i| plane.distance(&points[i]).powi(2))
        .sum::<f64>()
        / inliers.len() as f64)
        .sqrt();
    Some(PlaneFit {
        plane,
        inliers,
        rms,
    })
}

/// The total least squares plane of `points`.
pub fn least_squares<'a>(points: impl Iterator<Item = &'a Point3<f64>> + Clone) -> Option<Plane> {
    let n = points.clone().count();
    if n < 3 {
        return None;
    }
    let centroid = points.clone().map(|p| p.coords).sum::<Vector3<f64>>() / n as f64;
    let mut scatter = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        scatter += d * d.transpose();
    }
    let eig = scatter.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let normal = eig.eigenvectors.column(k).into_owned();
    Some(Plane {
        normal,
        offset: normal.dot(&centroid),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tilted_plane_is_found_among_clutter_and_fitted_exactly_without_noise() {
        let normal = Vector3::new(0.02, -0.01, 1.0).normalize();
        let plane = Plane {
            normal,
            offset: 0.1,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut points = Vec::new();
        for _ in 0..2000 {
            let (x, y) = (rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
            // z on the plane: n·p = d.
            let z = (plane.offset - normal.x * x - normal.y * y) / normal.z;
            points.push(Point3::new(x, y, z));
        }
        // A box standing on it and a wall beside it: a third of the points.
        for _ in 0..1000 {
            points.push(Point3::new(
                rng.random_range(0.0..0.1),
                rng.random_range(0.0..0.1),
                0.1 + rng.random_range(0.01..0.08),
            ));
        }
        let fit = fit_plane(&points, &PlaneOptions::default()).unwrap();
        assert!(fit.inliers.len() >= 2000 && fit.inliers.len() < 2100);
        let fit = fit.plane.facing(&Vector3::z());
        assert!((fit.normal - normal).norm() < 1e-9, "{:?}", fit.normal);
        assert!((fit.offset - 0.1).abs() < 1e-9);
        assert!(fit_plane(&points[..2], &PlaneOptions::default()).is_none());
    }
}
