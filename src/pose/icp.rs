//! Trimmed point-to-plane ICP (Chetverikov et al. 2002 trimming; Chen & Medioni 1991
//! point-to-plane), the local refinement of the scene search (paper Alg. 4, line 5).
//!
//! The model's closest-point grid is built once in the model frame ([`ModelIndex`]); each
//! iteration moves the scene points into the model frame with the inverse of the current pose
//! and queries it, so a hypothesis costs no index build. Each iteration keeps the `trim_ratio` fraction of scene
//! points with the nearest correspondences (within `max_correspondence_distance`), optionally
//! down-weights them with a robust kernel, and solves the linearised point-to-plane problem
//! (6×6 normal equations) for a pose update. All buffers live in an [`IcpWorkspace`], so
//! repeated calls allocate nothing once the workspace has grown to the largest segment.

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use thiserror::Error;

use super::model::ModelIndex;

/// Robust kernel applied to point-to-plane residuals.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub enum RobustKernel {
    /// Plain least squares (default: trimming already rejects the outliers).
    #[default]
    None,
    /// Huber: weight `min(1, k / |r|)`; `k` in metres.
    Huber {
        /// Threshold in metres.
        k: f64,
    },
    /// Tukey biweight: weight `(1 − (r/k)²)²` inside `k`, 0 outside; `k` in metres.
    Tukey {
        /// Threshold in metres.
        k: f64,
    },
}

impl RobustKernel {
    fn weight(self, r: f64) -> f64 {
        match self {
            Self::None => 1.0,
            Self::Huber { k } => {
                let a = r.abs();
                if a <= k { 1.0 } else { k / a }
            }
            Self::Tukey { k } => {
                let t = r / k;
                if t.abs() < 1.0 {
                    (1.0 - t * t).powi(2)
                } else {
                    0.0
                }
            }
        }
    }
}

/// Options of [`trimmed_icp`].
#[derive(Debug, Clone, PartialEq)]
pub struct IcpOptions {
    /// Correspondences farther than this (metres) are never used. Default 1.5 cm: the
    /// clustered hypotheses are within ~1–2 cm of the truth (paper Table 1), and the
    /// hypotheses' own translation error bounds how far a true correspondence can be.
    pub max_correspondence_distance: f64,
    /// Fraction of scene points kept each iteration, those with the nearest correspondences
    /// (Chetverikov's overlap parameter ξ). Default 0.8: segments carry ~20 % points of other
    /// objects. Set it to the expected inlier fraction, not lower: what is trimmed beyond the
    /// outliers is the outline of the view, the only thing that holds point-to-plane ICP
    /// along flat faces (measured on clean views of the notched box: worst 4 mm at 0.8,
    /// 1.2 mm at 1.0). 1.0 disables trimming.
    pub trim_ratio: f64,
    /// Iteration cap. Default 30 (Open3D's `ICPConvergenceCriteria`).
    pub max_iterations: usize,
    /// Stop when the inlier RMSE changes by less than this fraction between iterations.
    /// Default 1e-6 (Open3D's `relative_rmse`).
    pub relative_rmse: f64,
    /// Stop when the fitness changes by less than this fraction between iterations (both
    /// criteria must hold). Default 1e-6 (Open3D's `relative_fitness`).
    pub relative_fitness: f64,
    /// Robust kernel on the kept residuals. Default none.
    pub kernel: RobustKernel,
}

impl Default for IcpOptions {
    fn default() -> Self {
        Self {
            max_correspondence_distance: 0.015,
            trim_ratio: 0.8,
            max_iterations: 30,
            relative_rmse: 1e-6,
            relative_fitness: 1e-6,
            kernel: RobustKernel::None,
        }
    }
}

/// Result of [`trimmed_icp`], as Open3D's `RegistrationResult`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// Refined `T_camera_model`.
    pub transform: Isometry3<f64>,
    /// Fraction of scene points with a model point within `max_correspondence_distance` at
    /// the final pose.
    pub fitness: f64,
    /// RMS point-to-point distance of those inliers (metres; 0 when there are none).
    pub inlier_rmse: f64,
    /// Pose updates performed.
    pub iterations: usize,
}

/// Why [`trimmed_icp`] could not run.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum IcpError {
    /// No scene points.
    #[error("the scene cloud is empty")]
    EmptyScene,
    /// A scene coordinate is NaN or infinite.
    #[error("scene point {index} has a non-finite coordinate")]
    NonFinite {
        /// Offending index.
        index: usize,
    },
    /// The initial pose has a non-finite entry.
    #[error("the initial pose is not finite")]
    NonFiniteInitialPose,
    /// An option is out of range.
    #[error("option `{name}` = {value} is out of range ({expected})")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
}

/// One scene point's correspondence in the current iteration.
#[derive(Debug, Clone, Copy)]
struct Correspondence {
    /// Scene point in the model frame.
    p: Point3<f64>,
    /// Model point index (`u32::MAX`: none within the correspondence distance).
    model: u32,
    /// Squared point-to-point distance (infinite: none).
    d2: f64,
}

/// Reusable buffers of [`trimmed_icp`]; keep one per thread and pass it to every call.
#[derive(Debug, Default)]
pub struct IcpWorkspace {
    corr: Vec<Correspondence>,
    d2: Vec<f64>,
}

impl IcpWorkspace {
    /// An empty workspace; it grows on first use.
    pub fn new() -> Self {
        Self::default()
    }
}

/// Refines `initial` (`T_camera_model`) so that the model explains `scene` (camera frame).
///
/// # Errors
/// See [`IcpError`]. A degenerate configuration (e.g. too few correspondences, or a singular
/// system on a plane) is not an error: iteration stops and the current pose is returned.
pub fn trimmed_icp(
    model: &ModelIndex,
    scene: &[Point3<f64>],
    initial: &Isometry3<f64>,
    options: &IcpOptions,
    workspace: &mut IcpWorkspace,
) -> Result<IcpResult, IcpError> {
    validate(scene, initial, options)?;
    let max_d2 = options.max_correspondence_distance.powi(2);
    let keep_target = ((options.trim_ratio * scene.len() as f64).ceil() as usize).max(1);
    // Work with U = T⁻¹ (camera → model) so that only scene points move.
    let mut inverse = initial.inverse();
    let max_d = options.max_correspondence_distance;
    let mut prev = evaluate(model, scene, &inverse, max_d, workspace);
    let mut iterations = 0;
    while iterations < options.max_iterations {
        let Some(update) = solve_step(model, options, keep_target, max_d2, workspace) else {
            break;
        };
        inverse = update * inverse;
        iterations += 1;
        let now = evaluate(model, scene, &inverse, max_d, workspace);
        let small =
            |a: f64, b: f64, tol: f64| (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-12);
        let converged = small(prev.0, now.0, options.relative_fitness)
            && small(prev.1, now.1, options.relative_rmse);
        prev = now;
        if converged {
            break;
        }
    }
    Ok(IcpResult {
        transform: inverse.inverse(),
        fitness: prev.0,
        inlier_rmse: prev.1,
        iterations,
    })
}

fn validate(
    scene: &[Point3<f64>],
    initial: &Isometry3<f64>,
    o: &IcpOptions,
) -> Result<(), IcpError> {
    if scene.is_empty() {
        return Err(IcpError::EmptyScene);
    }
    if let Some(index) = scene
        .iter()
        .position(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(IcpError::NonFinite { index });
    }
    if !initial.to_homogeneous().iter().all(|c| c.is_finite()) {
        return Err(IcpError::NonFiniteInitialPose);
    }
    let bad = |name, value: f64, expected| {
        Err(IcpError::InvalidOption {
            name,
            value,
            expected,
        })
    };
    let d = o.max_correspondence_distance;
    if !(d.is_finite() && d > 0.0) {
        return bad("max_correspondence_distance", d, "finite and > 0");
    }
    if !(o.trim_ratio > 0.0 && o.trim_ratio <= 1.0) {
        return bad("trim_ratio", o.trim_ratio, "in (0, 1]");
    }
    if !(o.relative_rmse >= 0.0 && o.relative_fitness >= 0.0) {
        return bad(
            "relative_rmse / relative_fitness",
            o.relative_rmse.min(o.relative_fitness),
            ">= 0",
        );
    }
    match o.kernel {
        RobustKernel::Huber { k } | RobustKernel::Tukey { k } if !(k.is_finite() && k > 0.0) => {
            bad("kernel k", k, "finite and > 0")
        }
        _ => Ok(()),
    }
}

/// Finds every scene point's nearest model point within `max_d` at pose `inverse` (camera →
/// model) and returns `(fitness, inlier_rmse)`.
///
/// Exact, through [`ModelIndex::nearest_within`]: a closest-point grid lookup (~20 ns) for
/// the default correspondence distance, the k-d tree beyond the grid's reach.
fn evaluate(
    model: &ModelIndex,
    scene: &[Point3<f64>],
    inverse: &Isometry3<f64>,
    max_d: f64,
    ws: &mut IcpWorkspace,
) -> (f64, f64) {
    ws.corr.clear();
    let mut inliers = 0usize;
    let mut sum = 0.0;
    ws.corr.extend(scene.iter().map(|s| {
        let p = inverse * s;
        match model.nearest_within(&p, max_d) {
            Some(n) => {
                inliers += 1;
                sum += n.distance_squared;
                Correspondence {
                    p,
                    model: n.index as u32,
                    d2: n.distance_squared,
                }
            }
            None => Correspondence {
                p,
                model: u32::MAX,
                d2: f64::INFINITY,
            },
        }
    }));
    let fitness = inliers as f64 / scene.len() as f64;
    let rmse = if inliers > 0 {
        (sum / inliers as f64).sqrt()
    } else {
        0.0
    };
    (fitness, rmse)
}

/// One Gauss–Newton step on the trimmed, weighted point-to-plane residuals of the current
/// correspondences; `None` if there are too few or the system is singular.
fn solve_step(
    model: &ModelIndex,
    options: &IcpOptions,
    keep_target: usize,
    max_d2: f64,
    ws: &mut IcpWorkspace,
) -> Option<Isometry3<f64>> {
    // Trim: the distance of the keep_target-th nearest correspondence (within max_d2).
    ws.d2.clear();
    ws.d2
        .extend(ws.corr.iter().map(|c| c.d2).filter(|&d| d <= max_d2));
    if ws.d2.len() < 6 {
        return None;
    }
    let threshold = if ws.d2.len() > keep_target {
        let (_, t, _) = ws
            .d2
            .select_nth_unstable_by(keep_target - 1, f64::total_cmp);
        *t
    } else {
        max_d2
    };
    let points = model.points();
    let normals = model.normals();
    let mut ata = Matrix6::zeros();
    let mut atb = Vector6::zeros();
    let mut used = 0usize;
    for c in &ws.corr {
        if c.d2 > threshold {
            continue;
        }
        let q = points[c.model as usize];
        let n = normals[c.model as usize];
        let r = n.dot(&(c.p - q));
        let w = options.kernel.weight(r);
        if w <= 0.0 {
            continue;
        }
        // r(ξ) ≈ r + (p × n)·ω + n·v for the left update p ← p + ω × p + v.
        let pxn = c.p.coords.cross(&n);
        let j = Vector6::new(pxn.x, pxn.y, pxn.z, n.x, n.y, n.z);
        ata.syger(w, &j, &j, 1.0);
        atb.axpy(-w * r, &j, 1.0);
        used += 1;
    }
    if used < 6 {
        return None;
    }
    // A whisper of damping keeps planar (rank-deficient) scenes solvable without biasing
    // well-posed ones.
    let damping = 1e-12 * ata.trace().max(f64::MIN_POSITIVE);
    for k in 0..6 {
        ata[(k, k)] += damping;
    }
    let x = ata.cholesky()?.solve(&atb);
    if !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2]));
    Some(Isometry3::from_parts(
        Translation3::new(x[3], x[4], x[5]),
        rotation,
    ))
}
