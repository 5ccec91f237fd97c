//! The hand-eye equation AX = XB for a camera on the flange (eye-in-hand): from the flange's
//! poses and the target's poses in the camera at several stations, the camera's pose on the
//! flange, `X = T_flange_camera`. Two closed-form methods, as OpenCV's `calibrateHandEye`
//! offers them, so that a user can compare them:
//! - [`Method::ParkMartin`] (Park & Martin 1994): the rotation from the rotation vectors of the
//!   motions (`log R_A = R_X log R_B`, solved as an orthogonal Procrustes problem), then the
//!   translation by linear least squares;
//! - [`Method::Daniilidis`] (Daniilidis 1999): rotation and translation at once, from the dual
//!   quaternions of the motions, by one SVD.
//!
//! The target is fixed in the base frame, so for stations `i`, `j` (flange `F`, target in the
//! camera `C`): `F_i X C_i = F_j X C_j`, that is `A X = X B` with `A = F_j⁻¹ F_i` (the flange's
//! motion) and `B = C_j C_i⁻¹` (the camera's). Every pair of stations is one motion.
//!
//! A set of motions that cannot determine `X` is refused with why: fewer than two motions that
//! rotate, or rotations all about one axis (a translation along it is then unobservable).

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Quaternion, Rotation3, SMatrix, Translation3, UnitQuaternion,
    Vector3, Vector4,
};

/// The smallest rotation between two stations that counts as a motion that rotates, rad
/// (5°): smaller ones carry the rotation axis poorly under noise.
pub const MIN_MOTION_ANGLE: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// The smallest angle between two motions' rotation axes that makes them distinct, rad (10°).
pub const MIN_AXIS_SPREAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// A closed-form solver of AX = XB.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Rotation vectors, then translation (Park & Martin 1994).
    ParkMartin,
    /// Dual quaternions, both at once (Daniilidis 1999).
    Daniilidis,
}

impl Method {
    /// The method's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Method::ParkMartin => "park-martin",
            Method::Daniilidis => "daniilidis",
        }
    }
}

/// One station: where the flange was and where the camera saw the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Station {
    /// `T_base_flange`, from the arm's joints.
    pub base_flange: Isometry3<f64>,
    /// `T_camera_target`, from the target's detection.
    pub camera_target: Isometry3<f64>,
}

/// Why the stations do not determine the hand-eye transform.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HandEyeError {
    /// Too few stations.
    #[error("{0} stations: the hand-eye needs at least 3 (two motions)")]
    TooFewStations(usize),
    /// A pose with a non-finite number.
    #[error("station {0}: a pose holds a non-finite number")]
    NotFinite(usize),
    /// The flange barely rotated between the stations.
    #[error(
        "the flange rotates by at least {min_deg:.0}° between only {rotating} pairs of stations \
         (largest rotation {largest_deg:.1}°): pure translations cannot determine the camera's \
         rotation on the flange; move the camera through rotations about at least two axes"
    )]
    NoRotation {
        /// Motions that rotate enough.
        rotating: usize,
        /// The threshold.
        min_deg: f64,
        /// The largest rotation between any two stations.
        largest_deg: f64,
    },
    /// All rotations are about (nearly) one axis.
    #[error(
        "every rotation between stations is within {spread_deg:.1}° of one axis (at least \
         {min_deg:.0}° needed between two motions' axes): the camera's offset along that axis \
         cannot be determined; tilt the camera about a second axis"
    )]
    OneAxis {
        /// The largest angle between two motions' axes.
        spread_deg: f64,
        /// The threshold.
        min_deg: f64,
    },
}

/// How well a solution closes the equation on each motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionResidual {
    /// The two stations.
    pub stations: (usize, usize),
    /// Rotation of `(A X)⁻¹ X B`, rad.
    pub rotation: f64,
    /// Translation of `(A X)⁻¹ X B`, m.
    pub translation: f64,
}

/// The motions between every pair of stations: `(i, j, A, B)`.
fn motions(stations: &[Station]) -> Vec<(usize, usize, Isometry3<f64>, Isometry3<f64>)> {
    let mut out = Vec::new();
    for i in 0..stations.len() {
        for j in i + 1..stations.len() {
            let a = stations[j].base_flange.inverse() * stations[i].base_flange;
            let b = stations[j].camera_target * stations[i].camera_target.inverse();
            out.push((i, j, a, b));
        }
    }
    out
}

/// Checks that `stations` determine X: enough of them, finite, rotating about two axes.
///
/// # Errors
/// See [`HandEyeError`].
pub fn check_stations(stations: &[Station]) -> Result<(), HandEyeError> {
    if stations.len() < 3 {
        return Err(HandEyeError::TooFewStations(stations.len()));
    }
    let finite = |p: &Isometry3<f64>| {
        p.translation.vector.iter().all(|v| v.is_finite())
            && p.rotation.coords.iter().all(|v| v.is_finite())
    };
    if let Some(i) = stations
        .iter()
        .position(|s| !finite(&s.base_flange) || !finite(&s.camera_target))
    {
        return Err(HandEyeError::NotFinite(i));
    }
    let axes: Vec<Vector3<f64>> = motions(stations)
        .iter()
        .filter_map(|(_, _, a, _)| a.rotation.axis_angle())
        .filter(|(_, angle)| *angle >= MIN_MOTION_ANGLE)
        .map(|(axis, _)| axis.into_inner())
        .collect();
    if axes.len() < 2 {
        let largest = motions(stations)
            .iter()
            .map(|(_, _, a, _)| a.rotation.angle())
            .fold(0.0, f64::max);
        return Err(HandEyeError::NoRotation {
            rotating: axes.len(),
            min_deg: MIN_MOTION_ANGLE.to_degrees(),
            largest_deg: largest.to_degrees(),
        });
    }
    let spread = axes
        .iter()
        .enumerate()
        .flat_map(|(k, a)| axes[k + 1..].iter().map(move |b| a.cross(b).norm().asin()))
        .fold(0.0, f64::max);
    if spread < MIN_AXIS_SPREAD {
        return Err(HandEyeError::OneAxis {
            spread_deg: spread.to_degrees(),
            min_deg: MIN_AXIS_SPREAD.to_degrees(),
        });
    }
    Ok(())
}

/// `X = T_flange_camera` from `stations` by `method`.
///
/// # Errors
/// Stations that do not determine it ([`check_stations`]).
pub fn solve(stations: &[Station], method: Method) -> Result<Isometry3<f64>, HandEyeError> {
    check_stations(stations)?;
    let motions = motions(stations);
    Ok(match method {
        Method::ParkMartin => park_martin(&motions),
        Method::Daniilidis => daniilidis(&motions),
    })
}

/// How far `x` is from closing AX = XB on each motion of `stations`.
pub fn residuals(stations: &[Station], x: &Isometry3<f64>) -> Vec<MotionResidual> {
    motions(stations)
        .into_iter()
        .map(|(i, j, a, b)| {
            let gap = (a * x).inverse() * (x * b);
            MotionResidual {
                stations: (i, j),
                rotation: gap.rotation.angle(),
                translation: gap.translation.vector.norm(),
            }
        })
        .collect()
}

type Motion = (usize, usize, Isometry3<f64>, Isometry3<f64>);

fn park_martin(motions: &[Motion]) -> Isometry3<f64> {
    // log R_A = R_X log R_B for every motion: R_X maps the camera's rotation vectors onto the
    // flange's, the orthogonal Procrustes problem H = Σ α βᵀ = U S Vᵀ, R = U diag(1, 1, ±1) Vᵀ.
    let mut h = Matrix3::zeros();
    for (_, _, a, b) in motions {
        h += a.rotation.scaled_axis() * b.rotation.scaled_axis().transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u.expect("computed"), svd.v_t.expect("computed"));
    let mut d = Matrix3::identity();
    d[(2, 2)] = (u * v_t).determinant().signum();
    let rotation = Rotation3::from_matrix_unchecked(u * d * v_t);
    // (R_A − I) t_X = R_X t_B − t_A, stacked.
    let mut lhs = DMatrix::zeros(3 * motions.len(), 3);
    let mut rhs = DMatrix::zeros(3 * motions.len(), 1);
    for (k, (_, _, a, b)) in motions.iter().enumerate() {
        let block = a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
        lhs.fixed_view_mut::<3, 3>(3 * k, 0).copy_from(&block);
        let r = rotation * b.translation.vector - a.translation.vector;
        rhs.fixed_view_mut::<3, 1>(3 * k, 0).copy_from(&r);
    }
    let t = least_squares(&lhs, &rhs);
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// The least-squares solution of `lhs · x = rhs` (full column rank), by SVD.
fn least_squares(lhs: &DMatrix<f64>, rhs: &DMatrix<f64>) -> DMatrix<f64> {
    lhs.clone()
        .svd(true, true)
        .solve(rhs, 1e-12)
        .expect("the SVD holds U and Vᵀ")
}

/// A rigid transform as a unit dual quaternion `(real, dual)`, `[w, x, y, z]` each.
fn dual_quaternion(p: &Isometry3<f64>) -> (Vector4<f64>, Vector4<f64>) {
    let q = p.rotation.into_inner();
    let t = Quaternion::from_parts(0.0, p.translation.vector);
    let dual = (t * q) * 0.5;
    (wxyz(&q), wxyz(&dual))
}

fn wxyz(q: &Quaternion<f64>) -> Vector4<f64> {
    Vector4::new(q.w, q.i, q.j, q.k)
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

fn daniilidis(motions: &[Motion]) -> Isometry3<f64> {
    // Per motion, with the screws' scalar parts made equal (a quaternion and its negation are
    // the same rotation): [a − b, [a + b]×, 0, 0; a' − b', [a' + b']×, a − b, [a + b]×] · (q, q')
    // = 0, stacked into T (6n × 8); (q, q') lies in the span of T's two right singular vectors
    // of least singular value, where q is a unit quaternion orthogonal to q'.
    let mut t = DMatrix::zeros(6 * motions.len(), 8);
    for (k, (_, _, a, b)) in motions.iter().enumerate() {
        let (qa, da) = dual_quaternion(a);
        let (mut qb, mut db) = dual_quaternion(b);
        if qa[0] * qb[0] < 0.0 {
            qb = -qb;
            db = -db;
        }
        let v = |q: &Vector4<f64>| Vector3::new(q[1], q[2], q[3]);
        let (a_r, b_r, a_d, b_d) = (v(&qa), v(&qb), v(&da), v(&db));
        let mut block = SMatrix::<f64, 6, 8>::zeros();
        block.fixed_view_mut::<3, 1>(0, 0).copy_from(&(a_r - b_r));
        block
            .fixed_view_mut::<3, 3>(0, 1)
            .copy_from(&skew(&(a_r + b_r)));
        block.fixed_view_mut::<3, 1>(3, 0).copy_from(&(a_d - b_d));
        block
            .fixed_view_mut::<3, 3>(3, 1)
            .copy_from(&skew(&(a_d + b_d)));
        block.fixed_view_mut::<3, 1>(3, 4).copy_from(&(a_r - b_r));
        block
            .fixed_view_mut::<3, 3>(3, 5)
            .copy_from(&skew(&(a_r + b_r)));
        t.view_mut((6 * k, 0), (6, 8)).copy_from(&block);
    }
    // The right singular vectors of T are the eigenvectors of TᵀT (8 × 8, symmetric).
    let eigen = (t.transpose() * &t).symmetric_eigen();
    let mut order: Vec<usize> = (0..8).collect();
    order.sort_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j]));
    let column = |i: usize| eigen.eigenvectors.column(order[i]).into_owned();
    let (v7, v8) = (column(0), column(1));
    let (u1, w1) = (v7.rows(0, 4).into_owned(), v7.rows(4, 4).into_owned());
    let (u2, w2) = (v8.rows(0, 4).into_owned(), v8.rows(4, 4).into_owned());
    // λ1 v7 + λ2 v8 with |q| = 1 and q · q' = 0: with s = λ1 / λ2,
    // s² u1·w1 + s (u1·w2 + u2·w1) + u2·w2 = 0; take the root giving the larger |q|².
    let (qa, qb, qc) = (u1.dot(&w1), u1.dot(&w2) + u2.dot(&w1), u2.dot(&w2));
    let norm = |s: f64| s * s * u1.dot(&u1) + 2.0 * s * u1.dot(&u2) + u2.dot(&u2);
    let (l1, l2) = if qa.abs() < 1e-15 {
        // The quadratic is linear (or the second vector alone solves it).
        if qb.abs() < 1e-15 {
            (0.0, 1.0 / u2.norm())
        } else {
            let s = -qc / qb;
            let l2 = 1.0 / norm(s).sqrt();
            (s * l2, l2)
        }
    } else {
        let disc = (qb * qb - 4.0 * qa * qc).max(0.0).sqrt();
        let roots = [(-qb + disc) / (2.0 * qa), (-qb - disc) / (2.0 * qa)];
        let s = if norm(roots[0]) >= norm(roots[1]) {
            roots[0]
        } else {
            roots[1]
        };
        let l2 = 1.0 / norm(s).sqrt();
        (s * l2, l2)
    };
    let real = u1 * l1 + u2 * l2;
    let dual = w1 * l1 + w2 * l2;
    let q = Quaternion::new(real[0], real[1], real[2], real[3]);
    let d = Quaternion::new(dual[0], dual[1], dual[2], dual[3]);
    let translation = (d * q.conjugate()) * 2.0;
    Isometry3::from_parts(
        Translation3::from(translation.vector().into_owned()),
        UnitQuaternion::from_quaternion(q),
    )
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// The sim cell's hand-eye (`calib/sim-cell/hand_eye.toml`).
    fn truth() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.07, 0.0, 0.03),
            UnitQuaternion::from_quaternion(Quaternion::new(
                std::f64::consts::FRAC_1_SQRT_2,
                0.0,
                0.0,
                -std::f64::consts::FRAC_1_SQRT_2,
            )),
        )
    }

    /// A target on the table, and `n` flange poses looking down at it from well-spread
    /// directions; `camera_target` exact for `x`.
    fn stations(n: usize, x: &Isometry3<f64>, seed: u64) -> Vec<Station> {
        let base_target = Isometry3::translation(0.55, 0.0, 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let tilt = UnitQuaternion::from_euler_angles(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-1.5..1.5),
                );
                let down =
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
                let at = Translation3::new(
                    0.55 + rng.random_range(-0.15..0.15),
                    rng.random_range(-0.15..0.15),
                    0.45 + rng.random_range(-0.1..0.1),
                );
                let base_flange = Isometry3::from_parts(at, tilt * down);
                Station {
                    base_flange,
                    camera_target: (base_flange * x).inverse() * base_target,
                }
            })
            .collect()
    }

    #[test]
    fn noise_free_stations_give_the_exact_transform_by_both_methods() {
        let x = truth();
        let s = stations(15, &x, 1);
        for method in [Method::ParkMartin, Method::Daniilidis] {
            let found = solve(&s, method).unwrap();
            let error = x.inverse() * found;
            assert!(
                error.translation.vector.norm() <= 1e-9 && error.rotation.angle() <= 1e-9,
                "{}: {} m, {} rad",
                method.name(),
                error.translation.vector.norm(),
                error.rotation.angle()
            );
            assert!(
                residuals(&s, &found)
                    .iter()
                    .all(|r| r.translation < 1e-9 && r.rotation < 1e-9)
            );
        }
    }

    #[test]
    fn noisy_stations_give_nearby_answers_that_agree() {
        let x = truth();
        let mut s = stations(15, &x, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for st in &mut s {
            // The target's pose by PnP: ~0.5 mm and ~0.05° of noise.
            let dt = Vector3::from_fn(|_, _| rng.random_range(-0.0005..0.0005));
            let dr = Vector3::from_fn(|_, _| rng.random_range(-0.0009..0.0009));
            st.camera_target =
                Isometry3::from_parts(Translation3::from(dt), UnitQuaternion::new(dr))
                    * st.camera_target;
        }
        let park = solve(&s, Method::ParkMartin).unwrap();
        let dani = solve(&s, Method::Daniilidis).unwrap();
        for found in [park, dani] {
            let error = x.inverse() * found;
            assert!(error.translation.vector.norm() < 0.003, "{error}");
            assert!(error.rotation.angle().to_degrees() < 0.2, "{error}");
        }
        let between = park.inverse() * dani;
        assert!(between.translation.vector.norm() < 0.003, "{between}");
    }

    #[test]
    fn pure_translations_and_one_axis_are_refused_with_why() {
        let x = truth();
        let base_target = Isometry3::translation(0.55, 0.0, 0.0);
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let station = |at: Translation3<f64>, turn: f64| {
            let base_flange = Isometry3::from_parts(
                at,
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn) * down,
            );
            Station {
                base_flange,
                camera_target: (base_flange * x).inverse() * base_target,
            }
        };
        let moved: Vec<Station> = (0..6)
            .map(|k| {
                station(
                    Translation3::new(0.5 + 0.02 * k as f64, 0.01 * k as f64, 0.4),
                    0.0,
                )
            })
            .collect();
        let err = solve(&moved, Method::ParkMartin).unwrap_err();
        assert!(
            matches!(err, HandEyeError::NoRotation { rotating: 0, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("pure translations"), "{err}");
        let turned: Vec<Station> = (0..6)
            .map(|k| station(Translation3::new(0.5, 0.01 * k as f64, 0.4), 0.3 * k as f64))
            .collect();
        let err = solve(&turned, Method::Daniilidis).unwrap_err();
        assert!(matches!(err, HandEyeError::OneAxis { .. }), "{err}");
        assert!(matches!(
            solve(&turned[..2], Method::ParkMartin),
            Err(HandEyeError::TooFewStations(2))
        ));
        let mut bad = stations(4, &x, 4);
        bad[2].camera_target.translation.vector.x = f64::NAN;
        assert_eq!(
            solve(&bad, Method::ParkMartin),
            Err(HandEyeError::NotFinite(2))
        );
    }
}
