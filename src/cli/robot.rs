//! `physcell robot info|fk|ik|plan`.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Subcommand;
use serde_json::json;

use super::args::{numbers, numbers_n};
use physcell::cell::Cell;
use physcell::geometry::{isometry_from_xyz_quat, matrix_row_major, pose_error, quat_wxyz};
use physcell::robot::{IkOptions, IkSolver, LinkId, RobotModel, load_urdf};

#[derive(Debug, Subcommand)]
pub enum RobotCommand {
    /// Links, joints, limits and warnings of a URDF.
    Info {
        /// URDF file.
        #[arg(long)]
        urdf: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Forward kinematics: the pose of a link for given joint values.
    Fk {
        /// URDF file.
        #[arg(long)]
        urdf: PathBuf,
        /// Joint values (rad, m): the joints on the path to the link, or all movable joints.
        #[arg(long, allow_hyphen_values = true)]
        joints: String,
        /// Link (default: `flange`/`tool0` if present, else the end of the arm).
        #[arg(long)]
        link: Option<String>,
        /// Print JSON `{"link", "matrix"}` (row-major 4×4, metres).
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics for a 6-D target pose.
    Ik {
        /// URDF file.
        #[arg(long)]
        urdf: PathBuf,
        /// Target `x,y,z,qw,qx,qy,qz` in the root frame (m; unit quaternion).
        #[arg(long, allow_hyphen_values = true)]
        target: String,
        /// Link (default as for `fk`).
        #[arg(long)]
        link: Option<String>,
        /// Initial guess (joints on the path to the link); default: all zeros within limits.
        #[arg(long, allow_hyphen_values = true)]
        seed_joints: Option<String>,
        /// Seed of the random restarts.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print JSON `{"success", "joints", "position_error_m", "rotation_error_rad"}`.
        #[arg(long)]
        json: bool,
    },
    /// Plan a collision-checked, jerk-limited motion in a cell.
    Plan {
        /// Cell description.
        #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
        cell: PathBuf,
        /// Start: arm joints `q1,...` or a viewpoint name (default: home).
        #[arg(long, allow_hyphen_values = true)]
        from: Option<String>,
        /// Goal: arm joints `q1,...` or a viewpoint name.
        #[arg(long, allow_hyphen_values = true)]
        to: String,
        /// Intermediate configurations (chained rest-to-rest segments), in order.
        #[arg(long, allow_hyphen_values = true)]
        via: Vec<String>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: RobotCommand) -> anyhow::Result<i32> {
    match command {
        RobotCommand::Info { urdf, json } => info(&urdf, json),
        RobotCommand::Fk {
            urdf,
            joints,
            link,
            json,
        } => fk(&urdf, &joints, link.as_deref(), json),
        RobotCommand::Ik {
            urdf,
            target,
            link,
            seed_joints,
            seed,
            json,
        } => ik(
            &urdf,
            &target,
            link.as_deref(),
            seed_joints.as_deref(),
            seed,
            json,
        ),
        RobotCommand::Plan {
            cell,
            from,
            to,
            via,
            json,
        } => plan(&cell, from.as_deref(), &to, &via, json),
    }
}

fn load_model(path: &Path) -> anyhow::Result<RobotModel> {
    let urdf = load_urdf(path)?;
    for w in &urdf.warnings {
        tracing::warn!("{}: {w}", path.display());
    }
    Ok(RobotModel::from_urdf(&urdf))
}

fn resolve_link(model: &RobotModel, link: Option<&str>) -> anyhow::Result<LinkId> {
    match link {
        None => Ok(model.default_tip()),
        Some(name) => model.link_id(name).with_context(|| {
            let names: Vec<&str> = model.links.iter().map(|l| l.name.as_str()).collect();
            format!("--link: no link {name:?}; links are: {}", names.join(", "))
        }),
    }
}

/// A full configuration from either all variables or the variables on the path to `link`.
fn configuration(
    model: &RobotModel,
    link: LinkId,
    arg: &str,
    text: &str,
) -> anyhow::Result<Vec<f64>> {
    let values = numbers(arg, text)?;
    let path = model.variables_to(link);
    let mut q = model.neutral_configuration();
    if values.len() == model.dof() {
        q.copy_from_slice(&values);
    } else if values.len() == path.len() {
        for (&v, &x) in path.iter().zip(&values) {
            q[v] = x;
        }
    } else {
        let names: Vec<&str> = path
            .iter()
            .map(|&v| model.variables[v].name.as_str())
            .collect();
        bail!(
            "{arg}: got {} values; expected {} (joints to {:?}: {}) or {} (all movable joints)",
            values.len(),
            path.len(),
            model.link_name(link),
            names.join(", "),
            model.dof()
        );
    }
    Ok(q)
}

fn info(path: &Path, json: bool) -> anyhow::Result<i32> {
    let urdf = load_urdf(path)?;
    let model = RobotModel::from_urdf(&urdf);
    let tip = model.default_tip();
    let joints: Vec<_> = model
        .variables
        .iter()
        .map(|v| json!({"name": v.name, "kind": format!("{:?}", v.kind).to_lowercase(), "lower": finite_or_null(v.lower), "upper": finite_or_null(v.upper), "max_velocity": v.max_velocity}))
        .collect();
    let links: Vec<&str> = model.links.iter().map(|l| l.name.as_str()).collect();
    let warnings: Vec<String> = urdf.warnings.iter().map(|w| w.to_string()).collect();
    // Collision elements the checker uses: primitives, and meshes the loader read.
    let elements: Vec<&urdf_rs::Geometry> = urdf
        .robot
        .links
        .iter()
        .flat_map(|l| l.collision.iter().map(|c| &c.geometry))
        .collect();
    let used = elements
        .iter()
        .filter(|g| match g {
            urdf_rs::Geometry::Mesh { filename, .. } => {
                urdf.collision_meshes.contains_key(filename)
            }
            _ => true,
        })
        .count();
    if json {
        let out = json!({"name": model.name, "root": urdf.root_link, "default_link": model.link_name(tip), "dof": model.dof(), "joints": joints, "links": links,
                         "collision": {"elements": elements.len(), "used": used, "meshes_read": urdf.collision_meshes.len()},
                         "warnings": warnings});
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "robot {:?}: {} links, {} movable joints, root {:?}, default link {:?}",
            model.name,
            links.len(),
            model.dof(),
            urdf.root_link,
            model.link_name(tip)
        );
        println!(
            "  collision: {used} of {} shapes checked ({} meshes read){}",
            elements.len(),
            urdf.collision_meshes.len(),
            if used < elements.len() {
                " — the others are skipped: see the warnings"
            } else {
                ""
            }
        );
        for v in &model.variables {
            println!(
                "  {:<28} {:<10} [{:>9.4}, {:>9.4}]  vmax {:.3}",
                v.name,
                format!("{:?}", v.kind).to_lowercase(),
                v.lower,
                v.upper,
                v.max_velocity
            );
        }
        for w in &warnings {
            println!("  warning: {w}");
        }
    }
    Ok(0)
}

fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        json!(v)
    } else {
        serde_json::Value::Null
    }
}

fn fk(path: &Path, joints: &str, link: Option<&str>, json: bool) -> anyhow::Result<i32> {
    let model = load_model(path)?;
    let link = resolve_link(&model, link)?;
    let q = configuration(&model, link, "--joints", joints)?;
    let pose = model.link_pose(&q, link);
    let m = matrix_row_major(&pose);
    if json {
        println!(
            "{}",
            json!({"link": model.link_name(link), "matrix": m.to_vec()})
        );
    } else {
        let t = pose.translation.vector;
        let [w, x, y, z] = quat_wxyz(&pose);
        println!(
            "{}: xyz = [{:.6}, {:.6}, {:.6}] m, quat wxyz = [{w:.6}, {x:.6}, {y:.6}, {z:.6}]",
            model.link_name(link),
            t.x,
            t.y,
            t.z
        );
        for r in 0..4 {
            println!(
                "  [{:>10.6} {:>10.6} {:>10.6} {:>10.6}]",
                m[r * 4],
                m[r * 4 + 1],
                m[r * 4 + 2],
                m[r * 4 + 3]
            );
        }
    }
    Ok(0)
}

fn ik(
    path: &Path,
    target: &str,
    link: Option<&str>,
    seed_joints: Option<&str>,
    seed: u64,
    json: bool,
) -> anyhow::Result<i32> {
    let model = load_model(path)?;
    let link = resolve_link(&model, link)?;
    let t = numbers_n("--target", target, 7, "x,y,z,qw,qx,qy,qz")?;
    let target = isometry_from_xyz_quat([t[0], t[1], t[2]], [t[3], t[4], t[5], t[6]])
        .context("--target: the quaternion is zero")?;
    let start = match seed_joints {
        Some(s) => configuration(&model, link, "--seed-joints", s)?,
        None => model.neutral_configuration(),
    };
    let solver = IkSolver::new(&model, link);
    let sol = solver.solve(
        &model,
        &target,
        &start,
        &IkOptions::default().with_seed(seed),
        |_| true,
    );
    let joints: Vec<f64> = solver.variables().iter().map(|&v| sol.q[v]).collect();
    // Report the error of what is returned, recomputed independently of the solver.
    let (pe, re) = pose_error(&model.link_pose(&sol.q, link), &target);
    if json {
        println!(
            "{}",
            json!({"success": sol.success, "joints": joints, "position_error_m": pe, "rotation_error_rad": re})
        );
    } else if sol.success {
        println!(
            "solved for {:?}: joints = {joints:?} (error {pe:.2e} m, {re:.2e} rad)",
            model.link_name(link)
        );
    } else {
        println!(
            "no solution for {:?}: best error {pe:.4} m, {re:.4} rad after {} attempts",
            model.link_name(link),
            sol.attempts
        );
    }
    Ok(if sol.success { 0 } else { 1 })
}

fn plan(
    cell_path: &Path,
    from: Option<&str>,
    to: &str,
    via: &[String],
    json: bool,
) -> anyhow::Result<i32> {
    let cell = Cell::load(cell_path)?;
    let resolve = |arg: &str, text: &str| -> anyhow::Result<Vec<f64>> {
        if let Some(view) = cell.view(text) {
            return Ok(view.joints.clone());
        }
        if text.chars().next().is_some_and(|c| c.is_ascii_alphabetic()) {
            let names: Vec<&str> = cell.views.iter().map(|v| v.name.as_str()).collect();
            bail!(
                "{arg}: no viewpoint {text:?}; viewpoints are: {}",
                names.join(", ")
            );
        }
        numbers_n(
            arg,
            text,
            cell.arm_variables.len(),
            "one value per arm joint",
        )
    };
    let mut waypoints = vec![match from {
        Some(f) => resolve("--from", f)?,
        None => cell.home.clone(),
    }];
    for v in via {
        waypoints.push(resolve("--via", v)?);
    }
    waypoints.push(resolve("--to", to)?);
    let mut planner = cell.planner();
    let result = planner.plan(&waypoints);
    match (&result, json) {
        (Ok(t), true) => println!(
            "{}",
            json!({"success": true, "duration_s": t.duration(), "samples": t.len(), "segments": waypoints.len() - 1, "final_joints": t.last_position()})
        ),
        (Ok(t), false) => println!(
            "plan: {} segment(s), {:.3} s, {} samples at {} Hz, collision-free",
            waypoints.len() - 1,
            t.duration(),
            t.len(),
            cell.config.motion.control_rate_hz
        ),
        (Err(e), true) => println!("{}", json!({"success": false, "error": e.to_string()})),
        (Err(e), false) => println!("plan rejected: {e}"),
    }
    Ok(if result.is_ok() { 0 } else { 1 })
}
