//! Rigid-transform helpers: the closed-form fit of corresponding points and rotation distances.

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion,
    Vector3, Vector4,
};

/// A rigid transform fitted to correspondences, with its residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidFit {
    /// The transform mapping each `from` point onto its `to` point.
    pub transform: Isometry3<f64>,
    /// Root-mean-square distance between `transform * from[i]` and `to[i]`.
    pub rms: f64,
}

/// Least-squares rigid transform with `transform * from[i] ≈ to[i]`: the rotation is the
/// largest eigenvector of Horn's (1987) quaternion matrix, found as Theobald's (2005) QCP
/// does — Newton's method on its characteristic polynomial, then a null vector from 3 × 3
/// minors — with the SVD of the cross-covariance (Kabsch 1976 / Umeyama 1991 without scale)
/// as the fallback where the eigenvalue is not simple. Closed-form and exact for noise-free
/// data; used on the 4 correspondences of every congruent set, where nalgebra's 3 × 3 SVD
/// was 28 % of a whole `estimate` (perf on `pybullet_val`, 2026-12-24) and QCP is a few
/// hundred flops.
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
    let (mut spread, mut spread_to) = (0.0, 0.0);
    for (f, t) in from.iter().zip(to) {
        let (df, dt) = (f.coords - cf, t.coords - ct);
        h += df * dt.transpose();
        spread += df.norm_squared();
        spread_to += dt.norm_squared();
    }
    if spread <= 0.0 {
        return None;
    }
    let rotation = match qcp_rotation(&h, 0.5 * (spread + spread_to)) {
        Some(r) => r,
        None => kabsch_rotation(&h, spread)?,
    };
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

/// The rotation maximising `Σ (R a_i) · b_i` for the cross-covariance `h = Σ a_i b_iᵀ` by
/// QCP; `upper` = `(Σ|a_i|² + Σ|b_i|²) / 2` bounds the largest eigenvalue from above (Newton
/// starts there and descends onto it). `None` when the eigenvalue is not simple (collinear
/// or degenerate input), for the SVD to decide.
fn qcp_rotation(h: &Matrix3<f64>, upper: f64) -> Option<UnitQuaternion<f64>> {
    let s = |i: usize, j: usize| h[(i, j)];
    // Horn's symmetric, traceless 4 × 4 matrix; its largest eigenvector is (w, x, y, z).
    let m = Matrix4::new(
        s(0, 0) + s(1, 1) + s(2, 2),
        s(1, 2) - s(2, 1),
        s(2, 0) - s(0, 2),
        s(0, 1) - s(1, 0),
        s(1, 2) - s(2, 1),
        s(0, 0) - s(1, 1) - s(2, 2),
        s(0, 1) + s(1, 0),
        s(2, 0) + s(0, 2),
        s(2, 0) - s(0, 2),
        s(0, 1) + s(1, 0),
        -s(0, 0) + s(1, 1) - s(2, 2),
        s(1, 2) + s(2, 1),
        s(0, 1) - s(1, 0),
        s(2, 0) + s(0, 2),
        s(1, 2) + s(2, 1),
        -s(0, 0) - s(1, 1) + s(2, 2),
    );
    // det(m − λI) = λ⁴ + c2 λ² + c1 λ + c0 (traceless: Newton's identities).
    let m2 = m * m;
    let c2 = -0.5 * m2.trace();
    let c1 = -(m2 * m).trace() / 3.0;
    let c0 = m.determinant();
    let mut lambda = upper;
    for _ in 0..50 {
        let p = ((lambda * lambda + c2) * lambda + c1) * lambda + c0;
        let dp = (4.0 * lambda * lambda + 2.0 * c2) * lambda + c1;
        if dp == 0.0 {
            break;
        }
        let step = p / dp;
        lambda -= step;
        if step.abs() <= 1e-13 * upper.max(f64::MIN_POSITIVE) {
            break;
        }
    }
    let a = m - Matrix4::identity() * lambda;
    // A null vector of `a`: the generalised cross product of three of its rows (the cofactors
    // along the fourth), from whichever three give the largest.
    const OTHERS: [[usize; 3]; 4] = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];
    let mut best = Vector4::zeros();
    for rows in OTHERS {
        let minor = |col: usize| {
            let c = OTHERS[col];
            Matrix3::from_fn(|i, j| a[(rows[i], c[j])]).determinant()
        };
        let v = Vector4::new(minor(0), -minor(1), minor(2), -minor(3));
        if v.norm_squared() > best.norm_squared() {
            best = v;
        }
    }
    // Cofactors scale as λ³: below this the eigenvalue is (numerically) repeated.
    let norm = best.norm();
    if norm.is_nan() || norm <= 1e-12 * upper.powi(3) {
        return None;
    }
    let q = Quaternion::new(best[0], best[1], best[2], best[3]);
    Some(UnitQuaternion::from_quaternion(q))
}

/// Kabsch's rotation from the SVD of `h` (with the reflection fix); `None` for collinear
/// input (the two smallest singular values vanish relative to `spread`).
fn kabsch_rotation(h: &Matrix3<f64>, spread: f64) -> Option<UnitQuaternion<f64>> {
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
    Some(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(r),
    ))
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
    fn qcp_agrees_with_the_svd_on_noisy_correspondences() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..500 {
            let n = rng.random_range(3..12);
            let from: Vec<Point3<f64>> = (0..n)
                .map(|_| Point3::from(Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1))))
                .collect();
            let axis = Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0));
            let truth = Isometry3::new(Vector3::new(0.1, -0.2, 0.6), axis);
            let to: Vec<_> = from
                .iter()
                .map(|p| truth * p + Vector3::from_fn(|_, _| rng.random_range(-0.003..0.003)))
                .collect();
            let fit = fit_rigid(&from, &to).unwrap();
            let (cf, ct) = (centroid(&from), centroid(&to));
            let h = from.iter().zip(&to).fold(Matrix3::zeros(), |h, (f, t)| {
                h + (f.coords - cf) * (t.coords - ct).transpose()
            });
            let spread = from.iter().map(|f| (f.coords - cf).norm_squared()).sum();
            let kabsch = kabsch_rotation(&h, spread).unwrap();
            assert!(fit.transform.rotation.angle_to(&kabsch) < 1e-7);
        }
    }

    fn centroid(p: &[Point3<f64>]) -> Vector3<f64> {
        p.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / p.len() as f64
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
