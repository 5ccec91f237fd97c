//! A loaded, checked cell: its configuration, the robot, the collision world and the joint
//! configurations that reach each named camera viewpoint.
//!
//! Loading fails (with file, field and reason) if the robot cannot reach a viewpoint without
//! collision, so that a cell that loads is a cell the arm can work in.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Isometry3;

use crate::camera::PoseSource;
use crate::config::{CellConfig, ConfigError, Domain, load_cell_config};
use crate::geometry::Support;
use crate::robot::{
    Arm, CollisionChecker, CollisionModel, IkOptions, IkSolver, JointTrajectory, LinkId,
    MotionLimits, MotionPlanner, Obstacle, PackageResolver, PlanError, PlanOptions, RobotModel,
    TrajectoryGenerator, UrdfError, ValidatedUrdf, load_urdf_with,
};

/// What went wrong loading a cell.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CellError {
    /// A configuration or calibration file is wrong.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The robot description is wrong.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    /// A viewpoint cannot be reached without collision.
    #[error("{}: viewpoints[{index}] ({name:?}): {reason}", path.display())]
    UnreachableView {
        /// The cell file.
        path: PathBuf,
        /// Index in the file.
        index: usize,
        /// Viewpoint name.
        name: String,
        /// Why.
        reason: String,
    },
}

/// A viewpoint with the arm configuration that reaches it.
#[derive(Debug, Clone)]
pub struct SolvedView {
    /// Name from the cell file.
    pub name: String,
    /// `T_world_camera` (optical frame).
    pub camera_pose: Isometry3<f64>,
    /// Arm joints (rad) that place the camera there, collision-free.
    pub joints: Vec<f64>,
}

/// The cell, ready to plan in.
#[derive(Clone)]
pub struct Cell {
    /// The configuration as loaded.
    pub config: CellConfig,
    /// The robot description (with its warnings).
    pub urdf: ValidatedUrdf,
    /// Kinematic model.
    pub robot: Arc<RobotModel>,
    /// Robot shapes and static obstacles (surface slab + configured boxes).
    pub collision: Arc<CollisionModel>,
    /// The arm's variables (those moving the flange), root first.
    pub arm_variables: Vec<usize>,
    /// The flange link.
    pub flange: LinkId,
    /// The tool centre point link.
    pub tool: LinkId,
    /// The gripper's finger variable.
    pub gripper_variable: usize,
    /// Planning limits of the arm joints.
    pub limits: MotionLimits,
    /// Home configuration (arm joints).
    pub home: Vec<f64>,
    /// Viewpoints with their joint solutions, in file order.
    pub views: Vec<SolvedView>,
    /// Sensor domain of the simulated camera.
    pub camera_domain: Domain,
    /// Sensor domain of synthetic training images.
    pub training_domain: Domain,
}

impl Cell {
    /// Loads and checks a cell file (e.g. `sim/cell.toml`).
    pub fn load(path: &Path) -> Result<Cell, CellError> {
        let config = load_cell_config(path)?;
        let packages = PackageResolver::from_env(config.robot.packages.clone());
        let urdf = load_urdf_with(&config.robot.urdf, &packages)?;
        let robot = RobotModel::from_urdf(&urdf);
        let cfg_path = config.path.clone();
        let no_link = |field: &str, name: &str| {
            ConfigError::invalid(
                &cfg_path,
                field,
                name,
                format!("no such link in {}", config.robot.urdf.display()),
            )
        };
        let flange = robot
            .link_id(&config.robot.flange_link)
            .ok_or_else(|| no_link("robot.flange_link", &config.robot.flange_link))?;
        let tool = robot
            .link_id(&config.robot.tool_link)
            .ok_or_else(|| no_link("robot.tool_link", &config.robot.tool_link))?;
        let gripper_variable = robot
            .variable_index(&config.robot.gripper_joint)
            .ok_or_else(|| {
                ConfigError::invalid(
                    &cfg_path,
                    "robot.gripper_joint",
                    &config.robot.gripper_joint,
                    "no such movable, non-mimic joint in the URDF",
                )
            })?;
        let arm_variables = robot.variables_to(flange);
        let n = arm_variables.len();
        let expand = |field: &str, v: &crate::config::PerJoint| {
            v.expand(n).ok_or_else(|| {
                ConfigError::invalid(
                    &cfg_path,
                    field,
                    format!("{v:?}"),
                    format!("needs one value or {n} values (one per arm joint)"),
                )
            })
        };
        let acc = expand("motion.max_acceleration", &config.motion.max_acceleration)?;
        let jerk = expand("motion.max_jerk", &config.motion.max_jerk)?;
        let limits = MotionLimits::for_variables(
            &robot,
            &arm_variables,
            config.motion.velocity_scale,
            &acc,
            &jerk,
        );

        let home = config.robot.home.clone();
        if home.len() != n {
            return Err(ConfigError::invalid(
                &cfg_path,
                "robot.home",
                format!("{home:?}"),
                format!("needs {n} values (one per arm joint)"),
            )
            .into());
        }
        for (i, (&q, &v)) in home.iter().zip(&arm_variables).enumerate() {
            let var = &robot.variables[v];
            if q < var.lower || q > var.upper {
                return Err(ConfigError::invalid(
                    &cfg_path,
                    format!("robot.home[{i}]"),
                    q,
                    format!(
                        "outside the limits of joint {:?} [{}, {}]",
                        var.name, var.lower, var.upper
                    ),
                )
                .into());
            }
        }

        let mut obstacles: Vec<Obstacle> = config
            .surface_support()
            .boxes()
            .into_iter()
            .map(|(pose, size)| Obstacle::cuboid("surface", pose, size))
            .collect();
        obstacles.extend(
            config
                .obstacles
                .iter()
                .map(|o| Obstacle::cuboid(o.name.clone(), o.pose(), o.size)),
        );
        let collision = Arc::new(CollisionModel::new(&robot, &urdf, obstacles));
        let robot = Arc::new(robot);

        let camera_domain = Domain::load(&config.sim.camera_domain)?;
        let training_domain = Domain::load(&config.sim.training_domain)?;
        let mut cell = Cell {
            config,
            urdf,
            robot,
            collision,
            arm_variables,
            flange,
            tool,
            gripper_variable,
            limits,
            home,
            views: Vec::new(),
            camera_domain,
            training_domain,
        };
        let mut checker = cell.collision_checker();
        if let Some(c) = checker.check(&cell.full_configuration(&cell.home)) {
            return Err(ConfigError::invalid(
                &cfg_path,
                "robot.home",
                format!("{:?}", cell.home),
                format!("in collision: {c}"),
            )
            .into());
        }
        cell.views = cell.solve_views(&mut checker)?;
        Ok(cell)
    }

    fn solve_views(&self, checker: &mut CollisionChecker) -> Result<Vec<SolvedView>, CellError> {
        let ik = IkSolver::new(&self.robot, self.flange);
        let seed = self.full_configuration(&self.home);
        let hand_eye_inv = self.config.hand_eye.inverse();
        let mut out = Vec::new();
        for (index, (view, camera_pose)) in self
            .config
            .viewpoints
            .iter()
            .zip(&self.config.viewpoint_poses)
            .enumerate()
        {
            let flange_target = camera_pose * hand_eye_inv;
            let options = IkOptions::default().with_seed(index as u64);
            let sol = ik.solve(&self.robot, &flange_target, &seed, &options, |q| {
                checker.check(q).is_none()
            });
            if !sol.success {
                return Err(CellError::UnreachableView {
                    path: self.config.path.clone(),
                    index,
                    name: view.name.clone(),
                    reason: format!(
                        "camera pose is not reachable without collision (best IK error {:.4} m, {:.4} rad)",
                        sol.position_error, sol.rotation_error
                    ),
                });
            }
            out.push(SolvedView {
                name: view.name.clone(),
                camera_pose: *camera_pose,
                joints: self.arm_joints(&sol.q),
            });
        }
        Ok(out)
    }

    /// A full configuration from arm joints, with the gripper open.
    pub fn full_configuration(&self, arm_q: &[f64]) -> Vec<f64> {
        let mut q = self.robot.neutral_configuration();
        q[self.gripper_variable] = self.robot.variables[self.gripper_variable].upper;
        for (&v, &x) in self.arm_variables.iter().zip(arm_q) {
            q[v] = x;
        }
        q
    }

    /// The arm joints of a full configuration.
    pub fn arm_joints(&self, q: &[f64]) -> Vec<f64> {
        self.arm_variables.iter().map(|&v| q[v]).collect()
    }

    /// `T_world_camera` for arm joints `arm_q`: FK of the flange · hand-eye calibration.
    pub fn camera_pose(&self, arm_q: &[f64]) -> Isometry3<f64> {
        self.robot
            .link_pose(&self.full_configuration(arm_q), self.flange)
            * self.config.hand_eye
    }

    /// Where the wrist camera is, read live from `arm`: FK of the flange for the arm's
    /// current joints · the hand-eye calibration. Feeds a camera that reports its pose.
    pub fn camera_pose_source(&self, arm: Arc<dyn Arm>) -> PoseSource {
        self.camera_mount().pose_source(arm)
    }

    /// How the wrist camera is mounted, to make pose sources from later.
    pub fn camera_mount(&self) -> CameraMount {
        CameraMount {
            robot: self.robot.clone(),
            flange: self.flange,
            hand_eye: self.config.hand_eye,
            base: self.full_configuration(&self.home),
            variables: self.arm_variables.clone(),
        }
    }

    /// `T_world_tool` for arm joints `arm_q`.
    pub fn tool_pose(&self, arm_q: &[f64]) -> Isometry3<f64> {
        self.robot
            .link_pose(&self.full_configuration(arm_q), self.tool)
    }

    /// A collision checker over this cell.
    pub fn collision_checker(&self) -> CollisionChecker {
        CollisionChecker::new(self.robot.clone(), self.collision.clone())
    }

    /// The view named `name`.
    pub fn view(&self, name: &str) -> Option<&SolvedView> {
        self.views.iter().find(|v| v.name == name)
    }

    /// Control period of the arm, s.
    pub fn control_dt(&self) -> f64 {
        1.0 / self.config.motion.control_rate_hz
    }

    /// A motion planner for the arm (trajectories sampled at the control rate).
    pub fn planner(&self) -> MotionPlanner {
        self.planner_in(self.collision.clone())
    }

    /// A motion planner that checks against `world` (this cell's model with objects added,
    /// see [`CollisionModel::with`]).
    pub fn planner_in(&self, world: Arc<CollisionModel>) -> MotionPlanner {
        MotionPlanner::new(
            self.robot.clone(),
            self.arm_variables.clone(),
            self.full_configuration(&self.home),
            TrajectoryGenerator::new(self.limits.clone(), self.control_dt()),
            CollisionChecker::new(self.robot.clone(), world),
            PlanOptions::default(),
        )
    }

    /// A collision-checked trajectory from arm joints `from` to `to`: direct when that is
    /// collision-free, else through home (the cell's safe configuration).
    ///
    /// # Errors
    /// Neither path is collision-free, or the joints are out of limits.
    pub fn plan_move(
        &self,
        planner: &mut MotionPlanner,
        from: &[f64],
        to: &[f64],
    ) -> Result<JointTrajectory, PlanError> {
        match planner.plan(&[from.to_vec(), to.to_vec()]) {
            Err(PlanError::Collision { .. }) => {
                planner.plan(&[from.to_vec(), self.home.clone(), to.to_vec()])
            }
            other => other,
        }
    }

    /// The resting surface (table, bin or shelf).
    pub fn support(&self) -> Support {
        self.config.surface_support()
    }

    /// Everything objects can rest on or hit: the resting surface and the static obstacles.
    pub fn supports(&self) -> Vec<Support> {
        self.config.supports()
    }
}

/// The wrist camera's mount: the robot's kinematics, the flange and the hand-eye calibration.
#[derive(Clone)]
pub struct CameraMount {
    robot: Arc<RobotModel>,
    flange: LinkId,
    hand_eye: Isometry3<f64>,
    base: Vec<f64>,
    variables: Vec<usize>,
}

impl CameraMount {
    /// The camera's pose read live from `arm`: FK of the flange · hand-eye.
    pub fn pose_source(&self, arm: Arc<dyn Arm>) -> PoseSource {
        let mount = self.clone();
        let mut q = mount.base.clone();
        Box::new(move || {
            let state = arm.state();
            for (&v, &x) in mount.variables.iter().zip(state.positions()) {
                q[v] = x;
            }
            Ok(mount.robot.link_pose(&q, mount.flange) * mount.hand_eye)
        })
    }
}
