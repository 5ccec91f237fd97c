//! Inverse kinematics: damped least squares (Levenberg–Marquardt) with joint limits and
//! seeded random restarts.
//!
//! A solve either reaches the target within the tolerances (and passes the caller's
//! acceptance test, e.g. collision-free) or reports failure with the best error it found; it
//! never returns a configuration that misses the target as a success.

use nalgebra::{Isometry3, Matrix6, Vector3, Vector6};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::model::{JointDrive, JointKind, LinkId, RobotModel};

/// Options for [`IkSolver::solve`]. Defaults suit a 6–7 DoF arm in metres.
#[derive(Debug, Clone)]
pub struct IkOptions {
    /// Converged when the position error is below this (m). Default 1e-7.
    pub position_tolerance: f64,
    /// Converged when the rotation error is below this (rad). Default 1e-6.
    pub rotation_tolerance: f64,
    /// Iterations per attempt. Default 60.
    pub max_iterations: usize,
    /// Random restarts after the seeded attempt. Default 40.
    pub restarts: usize,
    /// Seed of the restart sampler; the same seed gives the same answer. Default 0.
    pub seed: u64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            position_tolerance: 1e-7,
            rotation_tolerance: 1e-6,
            max_iterations: 60,
            restarts: 40,
            seed: 0,
        }
    }
}

impl IkOptions {
    /// Sets the restart seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Sets the number of random restarts.
    pub fn with_restarts(mut self, restarts: usize) -> Self {
        self.restarts = restarts;
        self
    }
}

/// The outcome of an IK solve.
#[derive(Debug, Clone)]
pub struct IkSolution {
    /// True when the target was reached within tolerance and the solution was accepted.
    pub success: bool,
    /// The full configuration (all variables); only the chain's variables were changed.
    pub q: Vec<f64>,
    /// Remaining position error, m.
    pub position_error: f64,
    /// Remaining rotation error, rad.
    pub rotation_error: f64,
    /// Attempts used (1 = the seeded attempt converged).
    pub attempts: usize,
}

/// IK for one tip link over the variables on its path from the root.
#[derive(Debug, Clone)]
pub struct IkSolver {
    tip: LinkId,
    path: Vec<LinkId>,
    /// The chain's variables, root first.
    variables: Vec<usize>,
    /// For each model variable, its column in the Jacobian (if it is in the chain).
    column_of: Vec<Option<usize>>,
}

impl IkSolver {
    /// A solver that moves `tip` with the variables on its path.
    pub fn new(model: &RobotModel, tip: LinkId) -> Self {
        let variables = model.variables_to(tip);
        let mut column_of = vec![None; model.dof()];
        for (c, &v) in variables.iter().enumerate() {
            column_of[v] = Some(c);
        }
        let path = model.path_to(tip).into_iter().skip(1).collect();
        IkSolver {
            tip,
            path,
            variables,
            column_of,
        }
    }

    /// The tip link.
    pub fn tip(&self) -> LinkId {
        self.tip
    }

    /// The variables this solver changes, root first.
    pub fn variables(&self) -> &[usize] {
        &self.variables
    }

    /// Tip pose and geometric Jacobian (world frame; rows: linear, angular) at `q`.
    fn pose_and_jacobian(
        &self,
        model: &RobotModel,
        q: &[f64],
        jac: &mut Vec<Vector6<f64>>,
    ) -> Isometry3<f64> {
        jac.clear();
        jac.resize(self.variables.len(), Vector6::zeros());
        let mut axes = [JointAxis::default(); MAX_CHAIN];
        let mut n_axes = 0;
        let mut pose = Isometry3::identity();
        for &l in &self.path {
            let j = model.links[l.0 as usize]
                .joint
                .as_ref()
                .expect("non-root link has a joint");
            let frame = pose * j.origin;
            let (col, gain) = match j.drive {
                JointDrive::Variable(v) => (self.column_of[v], 1.0),
                JointDrive::Mimic(m) => (self.column_of[m.variable], m.multiplier),
                JointDrive::None => (None, 0.0),
            };
            if let Some(c) = col
                && n_axes < axes.len()
            {
                let axis = frame.rotation * j.axis.into_inner();
                let prismatic = j.kind == JointKind::Prismatic;
                axes[n_axes] = JointAxis {
                    axis,
                    origin: frame.translation.vector,
                    column: c,
                    gain,
                    prismatic,
                };
                n_axes += 1;
            }
            pose = frame * j.motion(j.position(q));
        }
        let tip = pose.translation.vector;
        for &JointAxis {
            axis,
            origin,
            column: c,
            gain,
            prismatic,
        } in &axes[..n_axes]
        {
            let col = if prismatic {
                Vector6::new(axis.x, axis.y, axis.z, 0.0, 0.0, 0.0)
            } else {
                let lin = axis.cross(&(tip - origin));
                Vector6::new(lin.x, lin.y, lin.z, axis.x, axis.y, axis.z)
            };
            jac[c] += col * gain;
        }
        pose
    }

    /// Solves for `target` (`T_root_tip`) starting from `seed` (a full configuration), then
    /// from random restarts, until a converged configuration passes `accept`.
    pub fn solve(
        &self,
        model: &RobotModel,
        target: &Isometry3<f64>,
        seed: &[f64],
        options: &IkOptions,
        mut accept: impl FnMut(&[f64]) -> bool,
    ) -> IkSolution {
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
        let mut jac = Vec::with_capacity(self.variables.len());
        let mut best: Option<IkSolution> = None;
        let mut q = seed.to_vec();
        for v in &self.variables {
            q[*v] = model.variables[*v].clamp(q[*v]);
        }
        for attempt in 0..=options.restarts {
            if attempt > 0 {
                for &v in &self.variables {
                    let (lo, hi) = model.variables[v].sampling_range();
                    q[v] = rng.random_range(lo..=hi);
                }
            }
            let (pe, re) = self.descend(model, target, &mut q, options, &mut jac);
            let converged = pe <= options.position_tolerance && re <= options.rotation_tolerance;
            if converged {
                self.unwrap_towards(model, &mut q, seed);
                if accept(&q) {
                    return IkSolution {
                        success: true,
                        q,
                        position_error: pe,
                        rotation_error: re,
                        attempts: attempt + 1,
                    };
                }
            }
            let better = best
                .as_ref()
                .is_none_or(|b| pe + re < b.position_error + b.rotation_error);
            if better && !converged {
                best = Some(IkSolution {
                    success: false,
                    q: q.clone(),
                    position_error: pe,
                    rotation_error: re,
                    attempts: attempt + 1,
                });
            }
        }
        let mut out = best.unwrap_or(IkSolution {
            success: false,
            q: seed.to_vec(),
            position_error: f64::INFINITY,
            rotation_error: f64::INFINITY,
            attempts: 0,
        });
        out.attempts = options.restarts + 1;
        out
    }

    /// One Levenberg–Marquardt descent from `q` (modified in place). Returns the final errors.
    fn descend(
        &self,
        model: &RobotModel,
        target: &Isometry3<f64>,
        q: &mut [f64],
        options: &IkOptions,
        jac: &mut Vec<Vector6<f64>>,
    ) -> (f64, f64) {
        let mut lambda = 1e-3;
        let pose = self.pose_and_jacobian(model, q, jac);
        let mut err = pose_residual(target, &pose);
        let mut trial = q.to_vec();
        let mut trial_jac = Vec::with_capacity(jac.len());
        for _ in 0..options.max_iterations {
            let (pe, re) = (err.fixed_rows::<3>(0).norm(), err.fixed_rows::<3>(3).norm());
            if pe <= options.position_tolerance && re <= options.rotation_tolerance {
                return (pe, re);
            }
            let mut a = Matrix6::identity() * lambda;
            for c in jac.iter() {
                a += c * c.transpose();
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let y = chol.solve(&err);
            // Limit the step so that the descent follows the nearest solution branch
            // instead of jumping across the workspace from a far-off start.
            let largest = jac.iter().map(|c| c.dot(&y).abs()).fold(0.0, f64::max);
            let scale = if largest > MAX_STEP_RAD {
                MAX_STEP_RAD / largest
            } else {
                1.0
            };
            trial.copy_from_slice(q);
            for (c, &v) in jac.iter().zip(&self.variables) {
                trial[v] = model.variables[v].clamp(q[v] + scale * c.dot(&y));
            }
            let trial_pose = self.pose_and_jacobian(model, &trial, &mut trial_jac);
            let trial_err = pose_residual(target, &trial_pose);
            if trial_err.norm() < err.norm() {
                q.copy_from_slice(&trial);
                std::mem::swap(jac, &mut trial_jac);
                err = trial_err;
                lambda = (lambda * 0.3).max(1e-12);
            } else {
                lambda *= 8.0;
                if lambda > 1e6 {
                    break;
                }
            }
        }
        (err.fixed_rows::<3>(0).norm(), err.fixed_rows::<3>(3).norm())
    }

    /// Shifts revolute joints by ±2π towards the seed where the limits allow, so that a
    /// solution does not make a needless full turn.
    fn unwrap_towards(&self, model: &RobotModel, q: &mut [f64], seed: &[f64]) {
        use std::f64::consts::TAU;
        for &v in &self.variables {
            let var = &model.variables[v];
            if !matches!(var.kind, JointKind::Revolute | JointKind::Continuous) {
                continue;
            }
            loop {
                let d = q[v] - seed[v];
                let shifted = if d > std::f64::consts::PI {
                    q[v] - TAU
                } else if d < -std::f64::consts::PI {
                    q[v] + TAU
                } else {
                    break;
                };
                if shifted < var.lower || shifted > var.upper {
                    break;
                }
                q[v] = shifted;
            }
        }
    }
}

/// Longest chain of moving joints on the path to the tip (stack buffer size).
const MAX_CHAIN: usize = 32;

/// A moving joint on the path, in the world frame, and the Jacobian column it feeds.
#[derive(Debug, Clone, Copy, Default)]
struct JointAxis {
    axis: Vector3<f64>,
    origin: Vector3<f64>,
    column: usize,
    /// 1 for the variable's own joint, the multiplier for a mimic.
    gain: f64,
    prismatic: bool,
}

/// Largest change of any joint in one descent step (rad or m).
const MAX_STEP_RAD: f64 = 0.4;

/// Residual `[p_target − p; log(R_target Rᵀ)]` in the world frame.
fn pose_residual(target: &Isometry3<f64>, pose: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - pose.translation.vector;
    let dr = (target.rotation * pose.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}
