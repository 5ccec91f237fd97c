//! Collision-checked motion planning for the arm: chained point-to-point segments through
//! joint waypoints, and Cartesian straight-line approaches sampled through IK.

use std::sync::Arc;

use nalgebra::{Isometry3, UnitQuaternion};

use super::collision::{CollisionChecker, MotionCollision};
use super::ik::{IkOptions, IkSolver};
use super::model::RobotModel;
use super::motion::{JointTrajectory, MotionError, TrajectoryGenerator};

/// Options for [`MotionPlanner`].
#[derive(Debug, Clone)]
pub struct PlanOptions {
    /// No point of the robot moves more than this between two collision checks (m).
    /// Default 0.01 (1 cm).
    pub collision_resolution: f64,
    /// Spacing of IK samples along a Cartesian line (m). Default 0.005.
    pub cartesian_step: f64,
    /// Largest joint change allowed between consecutive Cartesian samples (rad); a larger
    /// jump means the IK branch flipped and the line is rejected. Default 0.2.
    pub max_joint_jump: f64,
    /// Largest deviation of the executed tool path from the straight line (m). Default 0.002.
    pub cartesian_tolerance: f64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            collision_resolution: 0.01,
            cartesian_step: 0.005,
            max_joint_jump: 0.2,
            cartesian_tolerance: 0.002,
        }
    }
}

/// Why a plan was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// Trajectory generation failed.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// The motion collides.
    #[error("collision {:.3} s into the motion: {}", time_s, collision.collision)]
    Collision {
        /// Time from the start of the trajectory, s.
        time_s: f64,
        /// What collides, and where along the sampled motion.
        collision: MotionCollision,
    },
    /// IK found no solution for a Cartesian sample.
    #[error("Cartesian line: no IK solution {distance_m:.3} m along the line")]
    Unreachable {
        /// Distance from the start of the line.
        distance_m: f64,
    },
    /// Consecutive Cartesian samples need a joint jump (IK branch change).
    #[error("Cartesian line: joint {joint} jumps {jump_rad:.3} rad at {distance_m:.3} m")]
    Discontinuous {
        /// Joint index (within the arm's joints).
        joint: usize,
        /// The jump.
        jump_rad: f64,
        /// Where along the line.
        distance_m: f64,
    },
}

/// Plans arm motions: the arm's variables move, every other variable (e.g. the fingers) stays
/// at the value in `rest`.
pub struct MotionPlanner {
    robot: Arc<RobotModel>,
    arm_variables: Vec<usize>,
    rest: Vec<f64>,
    generator: TrajectoryGenerator,
    checker: CollisionChecker,
    options: PlanOptions,
}

impl MotionPlanner {
    /// A planner for the `arm_variables` of `robot`, with the other variables at `rest`.
    pub fn new(
        robot: Arc<RobotModel>,
        arm_variables: Vec<usize>,
        rest: Vec<f64>,
        generator: TrajectoryGenerator,
        checker: CollisionChecker,
        options: PlanOptions,
    ) -> Self {
        MotionPlanner {
            robot,
            arm_variables,
            rest,
            generator,
            checker,
            options,
        }
    }

    /// The options in use.
    pub fn options(&self) -> &PlanOptions {
        &self.options
    }

    /// The trajectory generator (limits, sample period).
    pub fn generator(&self) -> &TrajectoryGenerator {
        &self.generator
    }

    /// Sets the value of a non-arm variable (e.g. the finger opening) for later checks.
    pub fn set_rest(&mut self, variable: usize, value: f64) {
        self.rest[variable] = value;
    }

    /// The full configuration for arm joints `arm_q`.
    pub fn full_configuration(&self, arm_q: &[f64]) -> Vec<f64> {
        let mut q = self.rest.clone();
        for (&v, &x) in self.arm_variables.iter().zip(arm_q) {
            q[v] = x;
        }
        q
    }

    /// The collision checker (for single-configuration checks).
    pub fn checker_mut(&mut self) -> &mut CollisionChecker {
        &mut self.checker
    }

    /// A jerk-limited motion through `waypoints` (arm joints; the first is the start), each
    /// segment rest-to-rest, rejected if any part of it collides.
    pub fn plan(&mut self, waypoints: &[Vec<f64>]) -> Result<JointTrajectory, PlanError> {
        let trajectory = self.generator.through(waypoints)?;
        self.check_trajectory(&trajectory)?;
        Ok(trajectory)
    }

    /// Checks the executed motion (the samples, linearly interpolated as the controller does).
    pub fn check_trajectory(&mut self, trajectory: &JointTrajectory) -> Result<(), PlanError> {
        let path: Vec<Vec<f64>> = trajectory
            .position_samples()
            .map(|p| self.full_configuration(p))
            .collect();
        self.checker
            .check_path(&path, self.options.collision_resolution)
            .map_err(|c| PlanError::Collision {
                time_s: (c.segment as f64 + c.fraction) * trajectory.dt(),
                collision: c,
            })
    }

    /// A straight-line motion of `tip` from its pose at `start` (arm joints) to `target`.
    ///
    /// The line is sampled every `cartesian_step` through IK (each sample seeded by the
    /// previous one) and rejected on a joint jump; it is then executed as the fewest chained
    /// rest-to-rest segments through those samples for which the tool stays within
    /// `cartesian_tolerance` of the line, and collision-checked.
    pub fn plan_cartesian(
        &mut self,
        ik: &IkSolver,
        start: &[f64],
        target: &Isometry3<f64>,
    ) -> Result<JointTrajectory, PlanError> {
        let q0 = self.full_configuration(start);
        let from = self.robot.link_pose(&q0, ik.tip());
        let length = (target.translation.vector - from.translation.vector).norm();
        let angle = from.rotation.angle_to(&target.rotation);
        let steps = ((length / self.options.cartesian_step).max(angle / 0.05))
            .ceil()
            .max(1.0) as usize;
        let mut samples = vec![start.to_vec()];
        let mut q = q0;
        let options = IkOptions::default().with_restarts(0);
        for k in 1..=steps {
            let f = k as f64 / steps as f64;
            let pose = interpolate(&from, target, f);
            let sol = ik.solve(&self.robot, &pose, &q, &options, |_| true);
            if !sol.success {
                return Err(PlanError::Unreachable {
                    distance_m: f * length,
                });
            }
            let arm: Vec<f64> = self.arm_variables.iter().map(|&v| sol.q[v]).collect();
            let prev = samples.last().expect("non-empty");
            for (joint, (a, b)) in prev.iter().zip(&arm).enumerate() {
                let jump_rad = (a - b).abs();
                if jump_rad > self.options.max_joint_jump {
                    return Err(PlanError::Discontinuous {
                        joint,
                        jump_rad,
                        distance_m: f * length,
                    });
                }
            }
            q = sol.q;
            samples.push(arm);
        }
        // Fewest rest-to-rest segments (1, 2, 4, ...) that keep the tool on the line.
        let mut segments = 1;
        loop {
            let waypoints: Vec<Vec<f64>> = (0..=segments)
                .map(|s| samples[s * steps / segments].clone())
                .collect();
            let trajectory = self.generator.through(&waypoints)?;
            if segments >= steps
                || self.max_line_deviation(ik, &trajectory, &from, target)
                    <= self.options.cartesian_tolerance
            {
                self.check_trajectory(&trajectory)?;
                return Ok(trajectory);
            }
            segments = (segments * 2).min(steps);
        }
    }

    fn max_line_deviation(
        &self,
        ik: &IkSolver,
        t: &JointTrajectory,
        a: &Isometry3<f64>,
        b: &Isometry3<f64>,
    ) -> f64 {
        let pa = a.translation.vector;
        let d = b.translation.vector - pa;
        let len2 = d.norm_squared().max(1e-18);
        t.position_samples()
            .map(|p| {
                let x = self
                    .robot
                    .link_pose(&self.full_configuration(p), ik.tip())
                    .translation
                    .vector;
                let s = ((x - pa).dot(&d) / len2).clamp(0.0, 1.0);
                (x - (pa + d * s)).norm()
            })
            .fold(0.0, f64::max)
    }
}

fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, f: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, f);
    let r: UnitQuaternion<f64> = a.rotation.slerp(&b.rotation, f);
    Isometry3::from_parts(t.into(), r)
}
