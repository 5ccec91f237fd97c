//! Pose of a planar calibration target from its detected corners (planar PnP).
//!
//! Hand-eye calibration needs, at every station, where the target sits in the
//! camera frame. The target is flat, so a first pose follows in closed form
//! from the plane-to-image homography (Zhang's decomposition). That estimate
//! minimises an algebraic error, not the pixel error the corner detector
//! actually makes, so it is polished by Levenberg–Marquardt on the pixel
//! reprojection error. The small least-squares machinery used for that is
//! shared with the joint hand-eye refinement next door.
//!
//! Conventions: pinhole camera without lens distortion, OpenCV pixel
//! convention (u = fx·x/z + cx, v = fy·y/z + cy, pixel centres at integer
//! coordinates); target points lie in the z = 0 plane of the target frame;
//! `T_a_b` maps points of frame b into frame a.

use std::f64::consts::SQRT_2;

use nalgebra::{
    DMatrix, Isometry3, Matrix2, Matrix2x3, Matrix3, Point2, Point3, Rotation3, SMatrix, SVector,
    UnitQuaternion, Vector2, Vector3, Vector6,
};
use thiserror::Error;

/// Target points farther than this from the z = 0 plane (metres) are refused.
const PLANE_TOLERANCE: f64 = 1e-9;
/// Smallest-to-largest eigenvalue ratio of the target scatter below which the
/// target points count as collinear.
const COLLINEAR_RATIO: f64 = 1e-6;
/// Second-smallest-to-largest singular value ratio of the DLT system below
/// which the homography is not determined by the data.
const DLT_DEGENERACY_RATIO: f64 = 1e-9;
/// Iteration cap of the pose refinement.
const MAX_ITERATIONS: usize = 50;
/// Levenberg–Marquardt stops when a step is shorter than this (rad and m).
const STEP_TOLERANCE: f64 = 1e-12;
/// Levenberg–Marquardt stops when an accepted step lowers the cost by less
/// than this fraction.
const COST_TOLERANCE: f64 = 1e-12;

/// Pinhole intrinsics in pixels, without distortion: the camera model shared
/// by the PnP and hand-eye solvers, so both agree on what a pixel means.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along u, in pixels.
    pub fx: f64,
    /// Focal length along v, in pixels.
    pub fy: f64,
    /// Principal point u, in pixels (pixel centres at integers).
    pub cx: f64,
    /// Principal point v, in pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// Whether these intrinsics can project at all (finite, positive focal
    /// lengths, finite principal point). The solvers check this first so a
    /// misconfigured camera is reported as such, not as a failed fit.
    pub fn is_valid(&self) -> bool {
        let focal = |f: f64| f.is_finite() && f > 0.0;
        focal(self.fx) && focal(self.fy) && self.cx.is_finite() && self.cy.is_finite()
    }
}

impl From<&crate::config::CameraIntrinsics> for Intrinsics {
    /// The cell's camera model without its distortion (the solvers assume rectified images;
    /// the simulated camera has none).
    fn from(k: &crate::config::CameraIntrinsics) -> Self {
        Intrinsics {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        }
    }
}

/// One detected corner: where it is on the target (metres, z = 0 in the target
/// frame) and where the detector found it in the image (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Corner on the target, metres, z = 0 in the target frame.
    pub target: Point3<f64>,
    /// Detected corner, pixels.
    pub image: Point2<f64>,
}

/// A refined target pose with its fit quality, so callers can reject stations
/// whose detections do not agree with a rigid planar target.
#[derive(Debug, Clone, PartialEq)]
pub struct PnpSolution {
    /// `T_camera_target`: maps target points into the camera frame.
    pub target_in_camera: Isometry3<f64>,
    /// RMS over all 2·n pixel coordinates, √(Σ(du² + dv²) / 2n). For isotropic
    /// detector noise of σ px per axis this estimates σ; it is 1/√2 of the RMS
    /// of `residuals_px`.
    pub rms_px: f64,
    /// Per correspondence, the pixel distance between detection and
    /// reprojection, in input order, to find outlying corners.
    pub residuals_px: Vec<f64>,
}

/// Why no pose was computed; each names the offending input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PnpError {
    /// The camera model cannot project (see [`Intrinsics::is_valid`]).
    #[error("intrinsics: focal lengths must be finite and positive, principal point finite")]
    InvalidIntrinsics,
    /// A homography needs four points; carries the count given.
    #[error("planar pose needs at least 4 points, got {0}")]
    TooFewPoints(usize),
    /// A NaN or infinite coordinate; carries the point's index.
    #[error("point {0}: non-finite coordinates")]
    NonFinite(usize),
    /// A target point not on the z = 0 plane: the wrong target model.
    #[error("point {index}: target z = {z} m is off the target plane z = 0")]
    OffPlane {
        /// Index of the point.
        index: usize,
        /// Its target z, metres.
        z: f64,
    },
    /// All target points lie within a thin strip, so rotation about it is free.
    #[error("target points are (nearly) collinear: a planar pose needs a 2D spread")]
    Collinear,
    /// The DLT system has more than one solution (e.g. coincident image points).
    #[error("homography undetermined: image points collinear or too few in general position")]
    DegenerateHomography,
    /// The closed-form pose puts a point behind the camera: inconsistent data.
    #[error("point {0}: behind the camera at the closed-form pose")]
    BehindCamera(usize),
}

/// Projects a camera-frame point to pixels; `None` when it is not in front of
/// the camera (z ≤ 0), where the pinhole model has no meaning.
pub fn project(k: &Intrinsics, camera_point: &Point3<f64>) -> Option<Point2<f64>> {
    let p = camera_point;
    (p.z > 0.0).then(|| Point2::new(k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy))
}

/// Pixel position of a camera-frame point and its derivative with respect to
/// that point, so the solvers get analytic Jacobians by the chain rule.
pub(super) fn project_with_jacobian(
    k: &Intrinsics,
    p: &Point3<f64>,
) -> Option<(Point2<f64>, Matrix2x3<f64>)> {
    let uv = project(k, p)?;
    let iz = 1.0 / p.z;
    let (fx, fy) = (k.fx * iz, k.fy * iz);
    let j = Matrix2x3::new(fx, 0.0, -fx * p.x * iz, 0.0, fy, -fy * p.y * iz);
    Some((uv, j))
}

/// Applies a pose update [δ, dt]: rotation vector δ on the left
/// (R ← exp([δ]×) R) and dt added to the translation. Local updates keep the
/// rotation parametrisation free of singularities wherever the pose is.
pub(super) fn perturb(pose: &Isometry3<f64>, step: &Vector6<f64>) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_scaled_axis(step.xyz()) * pose.rotation;
    let translation = pose.translation.vector + step.fixed_rows::<3>(3);
    Isometry3::from_parts(translation.into(), rotation)
}

/// Gauss–Newton normal equations JᵀJ δ = −Jᵀr of a pixel least-squares
/// problem at one parameter value, with the cost Σr² and each residual's
/// pixel distance there (in the order added), so fit reports need no second
/// pass.
pub(super) struct Normal<const N: usize> {
    pub(super) jtj: SMatrix<f64, N, N>,
    pub(super) jtr: SVector<f64, N>,
    pub(super) cost: f64,
    pub(super) distances: Vec<f64>,
}

impl<const N: usize> Default for Normal<N> {
    /// Empty equations, to accumulate residuals into.
    fn default() -> Self {
        let (jtj, jtr) = (SMatrix::zeros(), SVector::zeros());
        Self {
            jtj,
            jtr,
            cost: 0.0,
            distances: Vec::new(),
        }
    }
}

impl<const N: usize> Normal<N> {
    /// Adds one pixel residual `r` with Jacobian `j` (2 × N).
    pub(super) fn add(&mut self, j: &SMatrix<f64, 2, N>, r: &Vector2<f64>) {
        self.jtj += j.transpose() * j;
        self.jtr += j.transpose() * r;
        self.cost += r.norm_squared();
        self.distances.push(r.norm());
    }
}

/// Levenberg–Marquardt (Marquardt's diagonal damping) over a state updated by
/// `retract`, shared by the PnP and hand-eye solvers. A trial state that
/// `linearize` refuses (a point behind the camera) counts as a rejected step;
/// only a refusal at `start` is returned as the error. Returns the final
/// state, its normal equations and the number of trial steps taken.
pub(super) fn levenberg_marquardt<S, E, const N: usize>(
    start: S,
    max_iterations: usize,
    linearize: impl Fn(&S) -> Result<Normal<N>, E>,
    retract: impl Fn(&S, &SVector<f64, N>) -> S,
) -> Result<(S, Normal<N>, usize), E> {
    let mut state = start;
    let mut at = linearize(&state)?;
    let mut lambda = 1e-3;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let mut damped = at.jtj;
        for i in 0..N {
            damped[(i, i)] *= 1.0 + lambda;
        }
        let Some(cholesky) = damped.cholesky() else {
            lambda *= 10.0;
            continue;
        };
        let step = -cholesky.solve(&at.jtr);
        if step.norm() < STEP_TOLERANCE {
            break;
        }
        let trial = retract(&state, &step);
        match linearize(&trial) {
            Ok(next) if next.cost < at.cost => {
                let decrease = at.cost - next.cost;
                let converged = decrease <= COST_TOLERANCE * at.cost;
                state = trial;
                at = next;
                lambda = (lambda * 0.1).max(1e-12);
                if converged {
                    break;
                }
            }
            _ => lambda *= 10.0,
        }
    }
    Ok((state, at, iterations))
}

/// Pose of a planar target in the camera frame (`T_camera_target`) from at
/// least four corner correspondences: closed-form homography estimate, then
/// Levenberg–Marquardt on the pixel reprojection error. Runs to convergence
/// or 50 steps, whichever comes first; `rms_px` tells how well it fits.
///
/// # Errors
///
/// [`PnpError::InvalidIntrinsics`], [`PnpError::TooFewPoints`] (fewer than 4),
/// [`PnpError::NonFinite`], [`PnpError::OffPlane`] (|z| > 1e-9 m),
/// [`PnpError::Collinear`] (target points within a thin strip),
/// [`PnpError::DegenerateHomography`] (image points do not determine a
/// homography) and [`PnpError::BehindCamera`] (the data imply a point behind
/// the camera).
pub fn planar_pose(k: &Intrinsics, points: &[Correspondence]) -> Result<PnpSolution, PnpError> {
    validate(k, points)?;
    let initial = decompose(&homography(k, points)?)?;
    let (pose, normal, _) = levenberg_marquardt(
        initial,
        MAX_ITERATIONS,
        |pose| normal_equations(k, points, pose),
        perturb,
    )?;
    Ok(PnpSolution {
        target_in_camera: pose,
        rms_px: (normal.cost / (2 * points.len()) as f64).sqrt(),
        residuals_px: normal.distances,
    })
}

fn validate(k: &Intrinsics, points: &[Correspondence]) -> Result<(), PnpError> {
    if !k.is_valid() {
        return Err(PnpError::InvalidIntrinsics);
    }
    if points.len() < 4 {
        return Err(PnpError::TooFewPoints(points.len()));
    }
    for (index, c) in points.iter().enumerate() {
        if !c.target.iter().chain(c.image.iter()).all(|v| v.is_finite()) {
            return Err(PnpError::NonFinite(index));
        }
        if c.target.z.abs() > PLANE_TOLERANCE {
            return Err(PnpError::OffPlane {
                index,
                z: c.target.z,
            });
        }
    }
    let xy: Vec<Vector2<f64>> = points.iter().map(|c| c.target.xy().coords).collect();
    let mean = xy.iter().sum::<Vector2<f64>>() / xy.len() as f64;
    let scatter: Matrix2<f64> = xy.iter().map(|p| (p - mean) * (p - mean).transpose()).sum();
    let eigenvalues = scatter.symmetric_eigen().eigenvalues;
    let (smallest, largest) = (eigenvalues.min(), eigenvalues.max());
    if !(largest > 0.0 && smallest >= COLLINEAR_RATIO * largest) {
        return Err(PnpError::Collinear);
    }
    Ok(())
}

/// Hartley normalisation: the similarity moving the points' centroid to the
/// origin and their mean distance from it to √2, which conditions the DLT.
fn normaliser(points: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let mean = points.iter().sum::<Vector2<f64>>() / n;
    let spread = points.iter().map(|p| (p - mean).norm()).sum::<f64>() / n;
    (spread > 0.0).then(|| {
        let s = SQRT_2 / spread;
        Matrix3::new(s, 0.0, -s * mean.x, 0.0, s, -s * mean.y, 0.0, 0.0, 1.0)
    })
}

/// Homography H with [x y 1]ᵀ ∝ H [X Y 1]ᵀ from target-plane coordinates to
/// normalised image coordinates ((u − cx)/fx, (v − cy)/fy), by normalised DLT.
fn homography(k: &Intrinsics, points: &[Correspondence]) -> Result<Matrix3<f64>, PnpError> {
    let src: Vec<Vector2<f64>> = points.iter().map(|c| c.target.xy().coords).collect();
    let dst: Vec<Vector2<f64>> = points
        .iter()
        .map(|c| Vector2::new((c.image.x - k.cx) / k.fx, (c.image.y - k.cy) / k.fy))
        .collect();
    let degenerate = PnpError::DegenerateHomography;
    let t_src = normaliser(&src).ok_or(degenerate.clone())?;
    let t_dst = normaliser(&dst).ok_or(degenerate.clone())?;
    // Zero rows pad 4 points' 8 equations to 9, so the SVD yields the null vector.
    let mut a = DMatrix::zeros((2 * points.len()).max(9), 9);
    for (i, (s, d)) in src.iter().zip(&dst).enumerate() {
        let (p, q) = (t_src * s.push(1.0), t_dst * d.push(1.0));
        // Rows [−pᵀ 0 x·pᵀ] and [0 −pᵀ y·pᵀ]; p and q have w = 1.
        let p = p.transpose();
        a.fixed_view_mut::<1, 3>(2 * i, 0).copy_from(&-p);
        a.fixed_view_mut::<1, 3>(2 * i, 6).copy_from(&(p * q.x));
        a.fixed_view_mut::<1, 3>(2 * i + 1, 3).copy_from(&-p);
        a.fixed_view_mut::<1, 3>(2 * i + 1, 6).copy_from(&(p * q.y));
    }
    let svd = a.svd(false, true);
    let sv = &svd.singular_values; // sorted in descending order
    let determined = sv[7] > DLT_DEGENERACY_RATIO * sv[0];
    if !determined {
        return Err(degenerate);
    }
    let v_t = svd.v_t.as_ref().ok_or(degenerate.clone())?;
    let h = v_t.row(8);
    let h_norm = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let t_dst_inv = t_dst.try_inverse().ok_or(degenerate)?;
    Ok(t_dst_inv * h_norm * t_src)
}

/// Zhang's decomposition of a plane-to-normalised-image homography into the
/// target pose, with [r1 r2 r1×r2] projected onto the nearest rotation.
fn decompose(h: &Matrix3<f64>) -> Result<Isometry3<f64>, PnpError> {
    let (h1, h2, h3) = (h.column(0), h.column(1), h.column(2));
    let norm = h1.norm();
    if !(norm.is_finite() && norm > 0.0) {
        return Err(PnpError::DegenerateHomography);
    }
    // The homography's sign is arbitrary; choose the one with the target in front.
    let lambda = if h3.z < 0.0 { -1.0 / norm } else { 1.0 / norm };
    let (r1, r2) = (h1 * lambda, h2 * lambda);
    let m = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(PnpError::DegenerateHomography);
    };
    let flip = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, (u * v_t).determinant().signum()));
    let nearest = Rotation3::from_matrix_unchecked(u * flip * v_t);
    let rotation = UnitQuaternion::from_rotation_matrix(&nearest);
    Ok(Isometry3::from_parts((h3 * lambda).into(), rotation))
}

/// Normal equations of the pixel reprojection error over [rotation vector,
/// translation]; `Err` names a point behind the camera.
fn normal_equations(
    k: &Intrinsics,
    points: &[Correspondence],
    pose: &Isometry3<f64>,
) -> Result<Normal<6>, PnpError> {
    let mut normal = Normal::default();
    for (i, c) in points.iter().enumerate() {
        let rotated = pose.rotation * c.target.coords;
        let camera_point = Point3::from(rotated + pose.translation.vector);
        let (uv, jp) = project_with_jacobian(k, &camera_point).ok_or(PnpError::BehindCamera(i))?;
        let mut j = SMatrix::<f64, 2, 6>::zeros();
        j.fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&(-jp * rotated.cross_matrix()));
        j.fixed_view_mut::<2, 3>(0, 3).copy_from(&jp);
        normal.add(&j, &(uv - c.image));
    }
    Ok(normal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    const K: Intrinsics = Intrinsics {
        fx: 800.0,
        fy: 805.0,
        cx: 639.5,
        cy: 359.5,
    };

    /// A 6 × 6 grid of corners 3 cm apart, origin at a corner.
    fn grid() -> Vec<Point3<f64>> {
        (0..36)
            .map(|i| Point3::new(0.03 * (i % 6) as f64, 0.03 * (i / 6) as f64, 0.0))
            .collect()
    }

    /// The target facing the camera 0.6 m away, its normal tilted by `tilt_deg`
    /// from the optical axis and twisted about itself.
    fn pose(tilt_deg: f64) -> Isometry3<f64> {
        let rotation =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI + tilt_deg.to_radians())
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.35);
        let centre = rotation * Vector3::new(0.075, 0.075, 0.0);
        let translation = Vector3::new(0.01, -0.02, 0.6) - centre;
        Isometry3::from_parts(translation.into(), rotation)
    }

    /// Standard normal sample by Box–Muller.
    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        let (u1, u2) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }

    fn observe(pose: &Isometry3<f64>, sigma_px: f64, rng: &mut ChaCha8Rng) -> Vec<Correspondence> {
        grid()
            .into_iter()
            .map(|target| {
                let uv = project(&K, &(pose * target)).expect("test target is in front");
                let image = uv + Vector2::new(gaussian(rng), gaussian(rng)) * sigma_px;
                Correspondence { target, image }
            })
            .collect()
    }

    /// Translation (m) and rotation (rad) difference of two poses.
    fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        let d = a.inverse() * b;
        (d.translation.vector.norm(), d.rotation.angle())
    }

    #[test]
    fn noise_free_recovers_pose_exactly_even_at_70_degrees() {
        for tilt in [50.0, 70.0] {
            let truth = pose(tilt);
            let points = observe(&truth, 0.0, &mut ChaCha8Rng::seed_from_u64(1));
            let sol = planar_pose(&K, &points).unwrap();
            let (dt, dr) = pose_error(&sol.target_in_camera, &truth);
            assert!(dt < 1e-9 && dr < 1e-9, "{tilt}°: dt {dt:e} dr {dr:e}");
            assert!(sol.rms_px < 1e-9 && sol.residuals_px.len() == 36);
        }
    }

    #[test]
    fn noisy_pose_is_close_and_rms_matches_noise() {
        let truth = pose(50.0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let sol = planar_pose(&K, &observe(&truth, 0.2, &mut rng)).unwrap();
        let (dt, dr) = pose_error(&sol.target_in_camera, &truth);
        assert!(dt < 1e-3 && dr < 0.2f64.to_radians(), "dt {dt:e} dr {dr:e}");
        assert!((0.15..0.25).contains(&sol.rms_px), "rms {}", sol.rms_px);
        let rms_distance = (sol.residuals_px.iter().map(|r| r * r).sum::<f64>() / 36.0).sqrt();
        assert!((rms_distance - SQRT_2 * sol.rms_px).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_refused() {
        let good = observe(&pose(30.0), 0.0, &mut ChaCha8Rng::seed_from_u64(1));
        let fails = |k: &Intrinsics, points: &[Correspondence]| planar_pose(k, points).err();
        assert_eq!(fails(&K, &good[..3]), Some(PnpError::TooFewPoints(3)));
        let mut nan = good.clone();
        nan[4].image.y = f64::NAN;
        assert_eq!(fails(&K, &nan), Some(PnpError::NonFinite(4)));
        let mut off = good.clone();
        off[2].target.z = 1e-3;
        let off_plane = PnpError::OffPlane { index: 2, z: 1e-3 };
        assert_eq!(fails(&K, &off), Some(off_plane));
        assert_eq!(fails(&K, &good[12..18]), Some(PnpError::Collinear));
        let bad_k = Intrinsics { fx: 0.0, ..K };
        assert_eq!(fails(&bad_k, &good), Some(PnpError::InvalidIntrinsics));
        let mut blob = good.clone();
        blob.iter_mut()
            .for_each(|c| c.image = Point2::new(10.0, 20.0));
        assert_eq!(fails(&K, &blob), Some(PnpError::DegenerateHomography));
        // Three of four points collinear: no homography in general position.
        let three_in_line = [good[0], good[1], good[2], good[9]];
        assert_eq!(
            fails(&K, &three_in_line),
            Some(PnpError::DegenerateHomography)
        );
    }

    #[test]
    fn project_refuses_points_behind_camera() {
        assert_eq!(project(&K, &Point3::new(0.1, 0.0, -1.0)), None);
        assert_eq!(
            project(&K, &Point3::new(0.0, 0.0, 2.0)),
            Some(Point2::new(K.cx, K.cy))
        );
    }
}
