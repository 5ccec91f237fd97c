//! Hand-eye and target pose refined jointly by pixel reprojection error.
//!
//! An eye-in-hand camera on the flange looks at a target fixed in the robot
//! base frame from several stations. Closed-form hand-eye solvers work on
//! per-station PnP poses and weigh their errors arbitrarily; this module
//! instead fits both unknowns, `X = T_flange_camera` and `Y = T_base_target`,
//! to every detected corner at once, so the result minimises the error the
//! detector actually makes and comes with a Gauss–Newton uncertainty of X.
//!
//! Model: target point p is seen at station i at
//! `project(k, (T_base_flange_i · X)⁻¹ · Y · p)`.

use nalgebra::{Isometry3, Point3, Quaternion, SMatrix, SVector, UnitQuaternion, Vector3, Vector4};
use thiserror::Error;

use super::pnp::{self, Correspondence, Intrinsics, Normal, levenberg_marquardt, perturb};

/// Unknowns: rotation vector and translation of X, then the same for Y.
const PARAMETERS: usize = 12;
/// Iteration cap of the joint refinement.
const MAX_ITERATIONS: usize = 100;
/// Smallest-to-largest eigenvalue ratio of JᵀJ (px²/rad², px²/m²) below which
/// some combination of the unknowns counts as undetermined by the views.
const OBSERVABILITY_RATIO: f64 = 1e-12;

/// One station: the flange pose reported by the arm and the corners detected
/// there.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// `T_base_flange` at this station.
    pub base_flange: Isometry3<f64>,
    /// Target corners detected at this station (any target geometry works).
    pub corners: Vec<Correspondence>,
}

/// 1-σ uncertainty of the hand-eye estimate: the square root of the largest
/// eigenvalue of X's translation and rotation covariance blocks, i.e. the
/// standard deviation along the worst-determined direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    /// Of X's translation, metres.
    pub translation_m: f64,
    /// Of X's rotation (as a left rotation vector), radians.
    pub rotation_rad: f64,
}

/// Result of the joint refinement.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSolution {
    /// X = `T_flange_camera`.
    pub flange_camera: Isometry3<f64>,
    /// Y = `T_base_target`.
    pub base_target: Isometry3<f64>,
    /// RMS over all pixel coordinates, √(Σ(du² + dv²) / 2n): for isotropic
    /// noise of σ px per axis this estimates σ.
    pub rms_px: f64,
    /// The same RMS per view, in input order, to spot a bad station.
    pub view_rms_px: Vec<f64>,
    /// Levenberg–Marquardt trial steps taken (accepted or rejected).
    pub iterations: usize,
    /// 1-σ uncertainty of X, to judge whether the stations were diverse enough.
    pub spread: Spread,
}

/// Why the refinement was not run or has no answer; each names where.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RefineError {
    /// The camera model cannot project (see [`Intrinsics::is_valid`]).
    #[error("intrinsics: focal lengths must be finite and positive, principal point finite")]
    InvalidIntrinsics,
    /// Hand-eye needs at least 3 stations; carries the count given.
    #[error("joint refinement needs at least 3 views, got {0}")]
    TooFewViews(usize),
    /// An initial guess holds NaN or infinity; names which one.
    #[error("initial {0}: non-finite pose")]
    NonFiniteGuess(&'static str),
    /// A flange pose holds NaN or infinity; carries the view index.
    #[error("view {0}: non-finite flange pose")]
    NonFiniteFlange(usize),
    /// A station without detections; carries the view index.
    #[error("view {0}: no corners")]
    EmptyView(usize),
    /// A corner holds NaN or infinity.
    #[error("view {view}, corner {corner}: non-finite coordinates")]
    NonFiniteCorner {
        /// Index of the view.
        view: usize,
        /// Index of the corner within it.
        corner: usize,
    },
    /// No more residuals than unknowns: no fit and no noise estimate.
    #[error("only {0} residuals for 12 unknowns: need more corners")]
    TooFewResiduals(usize),
    /// The initial guess puts a corner behind the camera: a bad guess.
    #[error("view {view}, corner {corner}: behind the camera at the initial guess")]
    BehindCamera {
        /// Index of the view.
        view: usize,
        /// Index of the corner within it.
        corner: usize,
    },
    /// The stations leave some combination of the unknowns free (e.g. the
    /// flange only translated), so neither X nor its spread is meaningful.
    #[error("hand-eye not observable from these views (singular normal equations)")]
    Unobservable,
}

/// Refines X = `T_flange_camera` and Y = `T_base_target` from initial guesses
/// (e.g. a closed-form hand-eye solution and [`initial_target`]) by
/// Levenberg–Marquardt on all corners' pixel reprojection errors, and reports
/// the fit and the uncertainty of X.
///
/// The spread is σ² (JᵀJ)⁻¹ at the solution with σ² = Σr² / (2n − 12),
/// which assumes independent, equal pixel noise and a correct model.
///
/// # Errors
///
/// [`RefineError::InvalidIntrinsics`], [`RefineError::TooFewViews`] (fewer
/// than 3), [`RefineError::NonFiniteGuess`], [`RefineError::NonFiniteFlange`],
/// [`RefineError::EmptyView`], [`RefineError::NonFiniteCorner`],
/// [`RefineError::TooFewResiduals`] (no more residuals than unknowns),
/// [`RefineError::BehindCamera`] (a corner behind the camera at the initial
/// guess) and [`RefineError::Unobservable`] (the stations do not determine all
/// 12 unknowns, e.g. the flange never rotated).
pub fn refine(
    k: &Intrinsics,
    views: &[View],
    x0: &Isometry3<f64>,
    y0: &Isometry3<f64>,
) -> Result<JointSolution, RefineError> {
    validate(k, views, x0, y0)?;
    let residual_count = 2 * views.iter().map(|v| v.corners.len()).sum::<usize>();
    if residual_count <= PARAMETERS {
        return Err(RefineError::TooFewResiduals(residual_count));
    }
    let ((x, y), normal, iterations) = levenberg_marquardt(
        (*x0, *y0),
        MAX_ITERATIONS,
        |(x, y)| normal_equations(k, views, x, y),
        retract,
    )?;
    let mut distances = normal.distances.iter();
    let view_rms_px = views
        .iter()
        .map(|v| {
            let n = v.corners.len();
            let sum: f64 = distances.by_ref().take(n).map(|d| d * d).sum();
            (sum / (2 * n) as f64).sqrt()
        })
        .collect();
    Ok(JointSolution {
        flange_camera: x,
        base_target: y,
        rms_px: (normal.cost / residual_count as f64).sqrt(),
        view_rms_px,
        iterations,
        spread: spread(&normal, residual_count)?,
    })
}

/// Initial Y = `T_base_target` from per-view PnP poses `camera_targets`
/// (`T_camera_target_i`, paired with `views` by index) and a hand-eye guess
/// `x`: the mean of `T_base_flange_i · X · T_camera_target_i`, translations
/// averaged and rotations by the normalised mean of sign-aligned quaternions.
/// That is accurate for the nearly equal estimates a fixed target gives,
/// which is all the refinement needs to start from.
///
/// Extra entries of the longer slice are ignored; with no pairs at all the
/// identity is returned, so callers should pass at least one view.
pub fn initial_target(
    views: &[View],
    x: &Isometry3<f64>,
    camera_targets: &[Isometry3<f64>],
) -> Isometry3<f64> {
    let estimates: Vec<Isometry3<f64>> = views
        .iter()
        .zip(camera_targets)
        .map(|(v, c)| v.base_flange * x * c)
        .collect();
    let Some(first) = estimates.first() else {
        return Isometry3::identity();
    };
    let n = estimates.len() as f64;
    let translation = estimates
        .iter()
        .map(|e| e.translation.vector)
        .sum::<Vector3<f64>>()
        / n;
    let align = |q: Vector4<f64>| q * q.dot(&first.rotation.coords).signum();
    let aligned = estimates.iter().map(|e| align(e.rotation.coords));
    // Every aligned term has a non-negative dot product with the first, itself
    // a unit vector, so the sum cannot vanish and normalising is safe.
    let rotation = UnitQuaternion::new_normalize(Quaternion::from(aligned.sum::<Vector4<f64>>()));
    Isometry3::from_parts(translation.into(), rotation)
}

fn is_finite(pose: &Isometry3<f64>) -> bool {
    pose.translation
        .vector
        .iter()
        .chain(pose.rotation.coords.iter())
        .all(|v| v.is_finite())
}

fn validate(
    k: &Intrinsics,
    views: &[View],
    x0: &Isometry3<f64>,
    y0: &Isometry3<f64>,
) -> Result<(), RefineError> {
    if !k.is_valid() {
        return Err(RefineError::InvalidIntrinsics);
    }
    if views.len() < 3 {
        return Err(RefineError::TooFewViews(views.len()));
    }
    if !is_finite(x0) {
        return Err(RefineError::NonFiniteGuess("flange_camera"));
    }
    if !is_finite(y0) {
        return Err(RefineError::NonFiniteGuess("base_target"));
    }
    for (view, v) in views.iter().enumerate() {
        if !is_finite(&v.base_flange) {
            return Err(RefineError::NonFiniteFlange(view));
        }
        if v.corners.is_empty() {
            return Err(RefineError::EmptyView(view));
        }
        let bad =
            |c: &Correspondence| !c.target.iter().chain(c.image.iter()).all(|x| x.is_finite());
        if let Some(corner) = v.corners.iter().position(bad) {
            return Err(RefineError::NonFiniteCorner { view, corner });
        }
    }
    Ok(())
}

/// Normal equations over [δX rotation, δX translation, δY rotation, δY
/// translation]; `Err` names a corner behind the camera.
///
/// With q = F⁻¹ Y p in the flange frame and w = q − t_X, the camera point is
/// c = R_Xᵀ w, so ∂c/∂δX = R_Xᵀ [w]×, ∂c/∂t_X = −R_Xᵀ, ∂c/∂δY = −R_Xᵀ R_Fᵀ [R_Y p]×
/// and ∂c/∂t_Y = R_Xᵀ R_Fᵀ.
fn normal_equations(
    k: &Intrinsics,
    views: &[View],
    x: &Isometry3<f64>,
    y: &Isometry3<f64>,
) -> Result<Normal<PARAMETERS>, RefineError> {
    let mut normal = Normal::default();
    let matrix = |q: UnitQuaternion<f64>| q.to_rotation_matrix().into_inner();
    let rx_t = matrix(x.rotation.inverse());
    for (view, v) in views.iter().enumerate() {
        let camera_base = matrix(x.rotation.inverse() * v.base_flange.rotation.inverse());
        for (corner, c) in v.corners.iter().enumerate() {
            let rotated = y.rotation * c.target.coords;
            let w = v.base_flange.inverse_transform_point(&(y * c.target)) - x.translation.vector;
            let (uv, jp) = pnp::project_with_jacobian(k, &Point3::from(rx_t * w.coords))
                .ok_or(RefineError::BehindCamera { view, corner })?;
            let blocks = [
                rx_t * w.coords.cross_matrix(),
                -rx_t,
                -camera_base * rotated.cross_matrix(),
                camera_base,
            ];
            let mut j = SMatrix::<f64, 2, PARAMETERS>::zeros();
            for (i, block) in blocks.iter().enumerate() {
                j.fixed_view_mut::<2, 3>(0, 3 * i).copy_from(&(jp * block));
            }
            normal.add(&j, &(uv - c.image));
        }
    }
    Ok(normal)
}

/// Applies a 12-vector step to (X, Y), X's six components first.
fn retract(
    (x, y): &(Isometry3<f64>, Isometry3<f64>),
    step: &SVector<f64, PARAMETERS>,
) -> (Isometry3<f64>, Isometry3<f64>) {
    let (dx, dy) = (step.fixed_rows::<6>(0), step.fixed_rows::<6>(6));
    (perturb(x, &dx.into()), perturb(y, &dy.into()))
}

/// 1-σ spread of X from the Gauss–Newton covariance σ² (JᵀJ)⁻¹.
fn spread(normal: &Normal<PARAMETERS>, residual_count: usize) -> Result<Spread, RefineError> {
    let eigenvalues = normal.jtj.symmetric_eigen().eigenvalues;
    let observable = eigenvalues.min() > OBSERVABILITY_RATIO * eigenvalues.max();
    if !observable {
        return Err(RefineError::Unobservable);
    }
    let sigma2 = normal.cost / (residual_count - PARAMETERS) as f64;
    let covariance = normal
        .jtj
        .cholesky()
        .ok_or(RefineError::Unobservable)?
        .inverse()
        * sigma2;
    let worst = |offset: usize| {
        let block = covariance.fixed_view::<3, 3>(offset, offset).into_owned();
        block.symmetric_eigen().eigenvalues.max().max(0.0).sqrt()
    };
    Ok(Spread {
        translation_m: worst(3),
        rotation_rad: worst(0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point2, Rotation3, Translation3, Vector2, Vector6};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    const K: Intrinsics = Intrinsics {
        fx: 900.0,
        fy: 900.0,
        cx: 639.5,
        cy: 479.5,
    };

    /// Hand-eye: camera 7 cm ahead of and 3 cm above the flange, turned −90° about z.
    fn hand_eye() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.07, 0.0, 0.03), Vector3::z() * -PI / 2.0)
    }

    /// A 6 × 8 board with 4 cm pitch lying on the table, centred 0.55 m ahead.
    fn board() -> (Isometry3<f64>, Vec<Point3<f64>>) {
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2);
        let centre = rotation * Vector3::new(0.1, 0.14, 0.0);
        let y = Isometry3::from_parts((Vector3::new(0.55, 0.0, 0.0) - centre).into(), rotation);
        let corners =
            (0..48).map(|i| Point3::new(0.04 * (i % 6) as f64, 0.04 * (i / 6) as f64, 0.0));
        (y, corners.collect())
    }

    /// 15 flange poses putting the camera on a hemisphere 0.4–0.7 m above the
    /// board centre, looking at it with varied tilt and roll (F = C · X⁻¹).
    fn stations(x: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
        let centre = Vector3::new(0.55, 0.0, 0.0);
        (0..15)
            .map(|i| {
                let f = i as f64;
                let polar = (8.0 + 14.0 * (i % 3) as f64).to_radians();
                let dir = UnitQuaternion::from_euler_angles(0.0, polar, 2.4 * f) * Vector3::z();
                let position = centre + dir * (0.4 + 0.3 * f / 14.0);
                let (z, roll) = (-dir, Vector3::z() * (-50.0 + 7.0 * f).to_radians());
                let x_axis = Vector3::x().cross(&z).normalize();
                let basis = Rotation3::from_basis_unchecked(&[x_axis, z.cross(&x_axis), z]);
                let look = UnitQuaternion::from_rotation_matrix(&basis) * UnitQuaternion::new(roll);
                Isometry3::from_parts(position.into(), look) * x.inverse()
            })
            .collect()
    }

    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        let (u1, u2) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }

    /// The synthetic cell's views with `sigma_px` Gaussian noise per axis.
    fn views(sigma_px: f64, seed: u64) -> Vec<View> {
        observe(stations(&hand_eye()), sigma_px, seed)
    }

    /// Views of the board from the given flange poses.
    fn observe(flanges: Vec<Isometry3<f64>>, sigma_px: f64, seed: u64) -> Vec<View> {
        let (x, (y, corners)) = (hand_eye(), board());
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        flanges
            .into_iter()
            .map(|base_flange| {
                let camera_target = (base_flange * x).inverse() * y;
                let corners = corners
                    .iter()
                    .map(|&target| {
                        let uv =
                            pnp::project(&K, &(camera_target * target)).expect("board in view");
                        let noise = Vector2::new(gaussian(&mut rng), gaussian(&mut rng));
                        let image = uv + noise * sigma_px;
                        Correspondence { target, image }
                    })
                    .collect();
                View {
                    base_flange,
                    corners,
                }
            })
            .collect()
    }

    fn nudge(pose: &Isometry3<f64>, metres: f64, degrees: f64) -> Isometry3<f64> {
        let r = Vector3::new(0.3, 1.0, -0.5).normalize() * degrees.to_radians();
        let t = Vector3::new(1.0, -1.0, 0.5).normalize() * metres;
        perturb(pose, &Vector6::new(r.x, r.y, r.z, t.x, t.y, t.z))
    }

    fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        let d = a.inverse() * b;
        (d.translation.vector.norm(), d.rotation.angle())
    }

    #[test]
    fn noise_free_converges_to_truth() {
        let (x, (y, _)) = (hand_eye(), board());
        let (x0, y0) = (nudge(&x, 0.02, 3.0), nudge(&y, 0.01, 2.0));
        let sol = refine(&K, &views(0.0, 1), &x0, &y0).unwrap();
        for (got, want) in [(sol.flange_camera, x), (sol.base_target, y)] {
            let (dt, dr) = pose_error(&got, &want);
            assert!(dt < 1e-8 && dr < 1e-8, "dt {dt:e} dr {dr:e}");
        }
        assert!(sol.rms_px < 1e-8 && sol.view_rms_px.len() == 15);
        assert!(sol.iterations < MAX_ITERATIONS, "{}", sol.iterations);
    }

    #[test]
    fn noisy_pipeline_from_pnp_is_accurate_with_honest_spread() {
        let x = hand_eye();
        let views = views(0.2, 42);
        let camera_targets: Vec<_> = views
            .iter()
            .map(|v| pnp::planar_pose(&K, &v.corners).unwrap().target_in_camera)
            .collect();
        let x0 = nudge(&x, 0.02, 3.0);
        let y0 = initial_target(&views, &x0, &camera_targets);
        let sol = refine(&K, &views, &x0, &y0).unwrap();
        let (dt, dr) = pose_error(&sol.flange_camera, &x);
        assert!(dt < 1e-3 && dr < 0.1f64.to_radians(), "dt {dt:e} dr {dr:e}");
        assert!((0.15..=0.25).contains(&sol.rms_px), "rms {}", sol.rms_px);
        assert!(sol.view_rms_px.iter().all(|r| (0.1..0.3).contains(r)));
        let s = sol.spread;
        assert!(s.translation_m > 0.0 && s.translation_m < 1e-3, "{s:?}");
        assert!(s.rotation_rad > 0.0 && s.rotation_rad < 1e-3, "{s:?}");
        // The actual error is within a few σ of the reported spread.
        assert!(dt < 5.0 * s.translation_m && dr < 5.0 * s.rotation_rad);
    }

    #[test]
    fn initial_target_averages_sign_flipped_quaternions() {
        let (x, (y, _)) = (hand_eye(), board());
        let views = views(0.0, 1);
        let camera_targets: Vec<_> = views
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let c = (v.base_flange * x).inverse() * y;
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                let flipped = UnitQuaternion::new_unchecked(c.rotation.into_inner() * sign);
                Isometry3::from_parts(c.translation, flipped)
            })
            .collect();
        let (dt, dr) = pose_error(&initial_target(&views, &x, &camera_targets), &y);
        assert!(dt < 1e-12 && dr < 1e-12, "dt {dt:e} dr {dr:e}");
        assert_eq!(initial_target(&[], &x, &[]), Isometry3::identity());
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let (x, (y, _)) = (hand_eye(), board());
        let views = views(0.5, 9);
        let (x, y) = (nudge(&x, 0.005, 1.0), nudge(&y, 0.003, 0.5));
        let at = normal_equations(&K, &views, &x, &y).unwrap();
        let h = 1e-6;
        for i in 0..PARAMETERS {
            let cost = |sign: f64| {
                let mut step = SVector::<f64, PARAMETERS>::zeros();
                step[i] = sign * h;
                let (x, y) = retract(&(x, y), &step);
                normal_equations(&K, &views, &x, &y).unwrap().cost
            };
            let numeric = (cost(1.0) - cost(-1.0)) / (2.0 * h);
            let analytic = 2.0 * at.jtr[i];
            assert!(
                (numeric - analytic).abs() <= 1e-5 * analytic.abs().max(1.0),
                "{i}: {numeric} vs {analytic}"
            );
        }
    }

    #[test]
    fn bad_input_is_refused() {
        let (x, (y, _)) = (hand_eye(), board());
        let good = views(0.0, 1);
        let run = |v: &[View]| refine(&K, v, &x, &y).err();
        assert_eq!(run(&good[..2]), Some(RefineError::TooFewViews(2)));
        let mut empty = good.clone();
        empty[1].corners.clear();
        assert_eq!(run(&empty), Some(RefineError::EmptyView(1)));
        let mut nan = good.clone();
        nan[2].corners[5].image = Point2::new(f64::NAN, 1.0);
        let non_finite = RefineError::NonFiniteCorner { view: 2, corner: 5 };
        assert_eq!(run(&nan), Some(non_finite));
        let mut flange = good.clone();
        flange[3].base_flange.translation.vector.x = f64::INFINITY;
        assert_eq!(run(&flange), Some(RefineError::NonFiniteFlange(3)));
        let bad_y = Isometry3::translation(f64::NAN, 0.0, 0.0);
        let err = refine(&K, &good, &x, &bad_y).err();
        assert_eq!(err, Some(RefineError::NonFiniteGuess("base_target")));
        let mut few = good[..3].to_vec();
        few.iter_mut().for_each(|v| v.corners.truncate(2));
        assert_eq!(run(&few), Some(RefineError::TooFewResiduals(12)));
        let looking_away = x * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
        let err = refine(&K, &good, &looking_away, &y).err();
        assert_eq!(err, Some(RefineError::BehindCamera { view: 0, corner: 0 }));
        // Pure flange translations cannot separate X's translation from Y's.
        let f0 = stations(&x)[0];
        let shifted =
            (0..5).map(|i| Translation3::new(0.02 * i as f64, -0.01 * i as f64, 0.0) * f0);
        let unobservable = run(&observe(shifted.collect(), 0.1, 5));
        assert_eq!(unobservable, Some(RefineError::Unobservable));
        let bad_k = Intrinsics { fy: f64::NAN, ..K };
        let err = refine(&bad_k, &good, &x, &y).err();
        assert_eq!(err, Some(RefineError::InvalidIntrinsics));
    }
}
