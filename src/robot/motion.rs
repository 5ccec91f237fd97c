//! Jerk-limited, time-synchronised joint trajectories (ruckig), sampled at the control rate.
//!
//! Every segment is rest-to-rest and point-to-point; multi-segment motions are chained
//! segments. Ruckig's intermediate waypoints are never used: in the Community Version they
//! call a cloud API and abort the process (DESIGN.md).

use ruckig::{InputParameter, Ruckig, Synchronization, Trajectory};

use super::model::RobotModel;

/// Kinematic limits of a set of joints (one entry per joint, same order as configurations).
#[derive(Debug, Clone, PartialEq)]
pub struct MotionLimits {
    /// rad/s (m/s for prismatic joints).
    pub max_velocity: Vec<f64>,
    /// rad/s².
    pub max_acceleration: Vec<f64>,
    /// rad/s³.
    pub max_jerk: Vec<f64>,
    /// Lower position limits.
    pub lower: Vec<f64>,
    /// Upper position limits.
    pub upper: Vec<f64>,
}

impl MotionLimits {
    /// Limits for `variables` of `model`: velocities from the URDF scaled by `velocity_scale`,
    /// accelerations and jerks as given (one per variable).
    pub fn for_variables(
        model: &RobotModel,
        variables: &[usize],
        velocity_scale: f64,
        max_acceleration: &[f64],
        max_jerk: &[f64],
    ) -> Self {
        let vars = variables.iter().map(|&v| &model.variables[v]);
        MotionLimits {
            max_velocity: vars
                .clone()
                .map(|v| v.max_velocity * velocity_scale)
                .collect(),
            max_acceleration: max_acceleration.to_vec(),
            max_jerk: max_jerk.to_vec(),
            lower: vars.clone().map(|v| v.lower).collect(),
            upper: vars.map(|v| v.upper).collect(),
        }
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.max_velocity.len()
    }
}

/// What went wrong generating a trajectory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MotionError {
    /// A configuration has the wrong number of joints.
    #[error("configuration has {got} joints, expected {expected}")]
    DofMismatch {
        /// Expected.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// A configuration contains NaN or infinity.
    #[error("joint {joint} of the {what} configuration is not finite")]
    NonFinite {
        /// Which configuration (`start` or `target`).
        what: &'static str,
        /// Joint index.
        joint: usize,
    },
    /// A configuration is outside the joint limits.
    #[error("joint {joint} of the {what} configuration is {value}, outside [{lower}, {upper}]")]
    OutOfLimits {
        /// Which configuration.
        what: &'static str,
        /// Joint index.
        joint: usize,
        /// The value.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// Ruckig refused the input.
    #[error("ruckig could not compute the trajectory: {0}")]
    Ruckig(String),
}

/// A trajectory sampled every `dt` seconds: sample `k` is the state at `t = k·dt` (the last
/// sample is the target, at rest). The controller interpolates linearly between samples.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    dof: usize,
    dt: f64,
    positions: Vec<f64>,
    velocities: Vec<f64>,
    accelerations: Vec<f64>,
}

impl JointTrajectory {
    /// A trajectory that holds `q` (one sample).
    pub fn hold(q: &[f64], dt: f64) -> Self {
        JointTrajectory {
            dof: q.len(),
            dt,
            positions: q.to_vec(),
            velocities: vec![0.0; q.len()],
            accelerations: vec![0.0; q.len()],
        }
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Sample period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Number of samples (≥ 1).
    pub fn len(&self) -> usize {
        self.positions.len() / self.dof.max(1)
    }

    /// Always false: a trajectory has at least its start sample.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Duration, s.
    pub fn duration(&self) -> f64 {
        (self.len() - 1) as f64 * self.dt
    }

    /// Position at sample `k`.
    pub fn position(&self, k: usize) -> &[f64] {
        &self.positions[k * self.dof..(k + 1) * self.dof]
    }

    /// Velocity at sample `k`.
    pub fn velocity(&self, k: usize) -> &[f64] {
        &self.velocities[k * self.dof..(k + 1) * self.dof]
    }

    /// Acceleration at sample `k`.
    pub fn acceleration(&self, k: usize) -> &[f64] {
        &self.accelerations[k * self.dof..(k + 1) * self.dof]
    }

    /// The final (target) position.
    pub fn last_position(&self) -> &[f64] {
        self.position(self.len() - 1)
    }

    /// Positions as one configuration per sample (for collision checking).
    pub fn position_samples(&self) -> impl Iterator<Item = &[f64]> {
        self.positions.chunks_exact(self.dof)
    }

    /// Appends `next`, which must start where this one ends (its first sample is dropped).
    pub fn append(&mut self, next: &JointTrajectory) {
        debug_assert_eq!(self.dof, next.dof);
        let skip = self.dof;
        self.positions.extend_from_slice(&next.positions[skip..]);
        self.velocities.extend_from_slice(&next.velocities[skip..]);
        self.accelerations
            .extend_from_slice(&next.accelerations[skip..]);
    }
}

/// Computes rest-to-rest trajectories with ruckig for fixed limits and sample period.
pub struct TrajectoryGenerator {
    limits: MotionLimits,
    dt: f64,
    ruckig: Ruckig,
    input: InputParameter,
    trajectory: Trajectory,
}

impl TrajectoryGenerator {
    /// A generator for `limits`, sampling every `dt` seconds.
    pub fn new(limits: MotionLimits, dt: f64) -> Self {
        let dof = limits.dof();
        let mut input = InputParameter::new(dof);
        input.synchronization = Synchronization::Phase;
        input.max_velocity = limits.max_velocity.clone();
        input.max_acceleration = limits.max_acceleration.clone();
        input.max_jerk = limits.max_jerk.clone();
        input.min_position = limits.lower.clone();
        input.max_position = limits.upper.clone();
        TrajectoryGenerator {
            limits,
            dt,
            ruckig: Ruckig::new_direct_and_offline(dof),
            input,
            trajectory: Trajectory::new_direct(dof),
        }
    }

    /// The limits in use.
    pub fn limits(&self) -> &MotionLimits {
        &self.limits
    }

    /// Sample period, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Computes the time-optimal, phase-synchronised jerk-limited motion from rest at `from`
    /// to rest at `to` and returns its duration (s); the result stays inside the generator
    /// until [`Self::sample`] is called. This is the part measured by the "plan" benchmark.
    pub fn compute(&mut self, from: &[f64], to: &[f64]) -> Result<f64, MotionError> {
        self.validate(from, "start")?;
        self.validate(to, "target")?;
        self.input.current_position.copy_from_slice(from);
        self.input.target_position.copy_from_slice(to);
        for v in [
            &mut self.input.current_velocity,
            &mut self.input.current_acceleration,
            &mut self.input.target_velocity,
            &mut self.input.target_acceleration,
        ] {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
        match self.ruckig.calculate(&mut self.input, &mut self.trajectory) {
            ruckig::Result::Working | ruckig::Result::Finished => {
                Ok(self.trajectory.get_duration())
            }
            other => Err(MotionError::Ruckig(format!("{other:?}"))),
        }
    }

    /// Samples the last computed motion every `dt`, ending exactly at the target.
    pub fn sample(&self, to: &[f64]) -> JointTrajectory {
        let dof = self.limits.dof();
        let duration = self.trajectory.get_duration();
        let n = (duration / self.dt).ceil() as usize;
        let mut out = JointTrajectory {
            dof,
            dt: self.dt,
            positions: Vec::with_capacity((n + 1) * dof),
            velocities: Vec::with_capacity((n + 1) * dof),
            accelerations: Vec::with_capacity((n + 1) * dof),
        };
        for k in 0..=n {
            let t = (k as f64 * self.dt).min(duration);
            if k == n {
                out.positions.extend_from_slice(to);
                out.velocities.extend(std::iter::repeat_n(0.0, dof));
                out.accelerations.extend(std::iter::repeat_n(0.0, dof));
            } else {
                let (p, v, a) = self.trajectory.at_time(t);
                out.positions.extend_from_slice(&p);
                out.velocities.extend_from_slice(&v);
                out.accelerations.extend_from_slice(&a);
            }
        }
        out
    }

    /// Plans and samples one rest-to-rest segment.
    pub fn point_to_point(
        &mut self,
        from: &[f64],
        to: &[f64],
    ) -> Result<JointTrajectory, MotionError> {
        self.compute(from, to)?;
        Ok(self.sample(to))
    }

    /// Chains rest-to-rest segments through `waypoints` (the first is the start).
    pub fn through(&mut self, waypoints: &[Vec<f64>]) -> Result<JointTrajectory, MotionError> {
        let Some(first) = waypoints.first() else {
            return Err(MotionError::DofMismatch {
                expected: self.limits.dof(),
                got: 0,
            });
        };
        self.validate(first, "start")?;
        let mut out = JointTrajectory::hold(first, self.dt);
        for pair in waypoints.windows(2) {
            let seg = self.point_to_point(&pair[0], &pair[1])?;
            out.append(&seg);
        }
        Ok(out)
    }

    fn validate(&self, q: &[f64], what: &'static str) -> Result<(), MotionError> {
        let l = &self.limits;
        if q.len() != l.dof() {
            return Err(MotionError::DofMismatch {
                expected: l.dof(),
                got: q.len(),
            });
        }
        for (joint, &value) in q.iter().enumerate() {
            if !value.is_finite() {
                return Err(MotionError::NonFinite { what, joint });
            }
            if value < l.lower[joint] || value > l.upper[joint] {
                return Err(MotionError::OutOfLimits {
                    what,
                    joint,
                    value,
                    lower: l.lower[joint],
                    upper: l.upper[joint],
                });
            }
        }
        Ok(())
    }
}
