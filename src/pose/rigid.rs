//! Rigid-transform helpers: the closed-form fit of corresponding points and rotation distances.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A rigid transform fitted to correspondences, with its residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidFit {
    /// The transform mapping each `from` point onto its `to` point.
    pub transform: Isometry3<f64>,
    /// Root-mean-square distance between `transform * from[i]` and `to[i]`.
    pub rms: f64,
}

/// Least-squares rigid transform with `transform * from[i] ≈ to[i]` (Kabsch 1976 / Umeyama
/// 1991 without scale: SVD of the cross-covariance, with the reflection fix). Closed-form and
/// exact for noise-free data; used on the 4 correspondences of a congruent set.
///
/// Returns `None` if the slices differ in length, hold fewer than 3 points, or the points are
/// collinear (the rotation about their line is then undetermined).
pub fn fit_rigid(from: &[Point3<f64>], to: &[Point3<f64>]) -> Option<RigidFit> {
    if from.len() != to.len() || from.len() < 3 {
        return None;
    }
    let n = from.len() as f64;
    let cf = from.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let ct = to.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut h = Matrix3::zeros();
    let mut spread = 0.0;
    for (f, t) in from.iter().zip(to) {
        let df = f.coords - cf;
        h += df * (t.coords - ct).transpose();
        spread += df.norm_squared();
    }
    if spread <= 0.0 {
        return None;
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    // Collinear input: the two smallest singular values vanish and the fit is ambiguous.
    let mut sv = svd.singular_values;
    sv.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    if sv[1] <= 1e-12 * spread {
        return None;
    }
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let correction = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    let r = v * correction * u.transpose();
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let translation = ct - rotation * cf;
    let transform = Isometry3::from_parts(Translation3::from(translation), rotation);
    let sq: f64 = from
        .iter()
        .zip(to)
        .map(|(f, t)| (transform * f - t).norm_squared())
        .sum();
    Some(RigidFit {
        transform,
        rms: (sq / n).sqrt(),
    })
}

/// Geodesic distance on SO(3): the angle in radians, in `[0, π]`, of the rotation taking `a`
/// to `b`. The default rotation distance of clustering and reports; it ignores object
/// symmetries, which the main project handles by passing its own distance.
pub fn geodesic_distance(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    // |q_a · q_b| = cos(θ/2); the absolute value identifies q and -q.
    let c = a.coords.dot(&b.coords).abs().min(1.0);
    2.0 * c.acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_known_transform() {
        let from = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(0.0, 0.05, 0.0),
            Point3::new(0.03, 0.02, 0.04),
        ];
        let truth = Isometry3::new(Vector3::new(0.1, -0.2, 0.6), Vector3::new(0.3, -1.2, 2.0));
        let to: Vec<_> = from.iter().map(|p| truth * p).collect();
        let fit = fit_rigid(&from, &to).unwrap();
        assert!(fit.rms < 1e-12);
        assert!((fit.transform.to_homogeneous() - truth.to_homogeneous()).norm() < 1e-12);
    }

    #[test]
    fn fit_handles_coplanar_points_without_reflection() {
        let from = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(0.0, 0.05, 0.0),
            Point3::new(0.1, 0.05, 0.0),
        ];
        let truth = Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::new(2.5, 0.1, 0.0));
        let to: Vec<_> = from.iter().map(|p| truth * p).collect();
        let fit = fit_rigid(&from, &to).unwrap();
        assert!(fit.rms < 1e-12);
        assert!(
            fit.transform
                .rotation
                .to_rotation_matrix()
                .matrix()
                .determinant()
                > 0.0
        );
    }

    #[test]
    fn fit_rejects_collinear_points() {
        let from = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(0.2, 0.0, 0.0),
        ];
        assert!(fit_rigid(&from, &from).is_none());
    }

    #[test]
    fn geodesic_distance_is_the_rotation_angle() {
        let a = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let b = a * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.7);
        assert!((geodesic_distance(&a, &b) - 0.7).abs() < 1e-9);
        let neg = UnitQuaternion::new_unchecked(-b.into_inner());
        assert!((geodesic_distance(&a, &neg) - 0.7).abs() < 1e-9);
    }
}
