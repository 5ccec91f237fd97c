//! `physcell demo`: the main job on a cell. For now: move the simulated arm through the
//! cell's camera views and report where the camera is at each.

use std::path::Path;
use std::time::Duration;

use serde_json::json;

use physcell::cell::Cell;
use physcell::geometry::{pose_error, quat_wxyz};
use physcell::robot::{Arm, Gripper, PlanError};

pub fn run(cell_path: &Path, json_out: bool) -> anyhow::Result<i32> {
    let cell = Cell::load(cell_path)?;
    for w in &cell.urdf.warnings {
        tracing::warn!("{w}");
    }
    let arm = cell.spawn_sim_arm()?;
    let gripper = cell.sim_gripper();
    gripper.open()?;
    let mut planner = cell.planner();
    let mut views = Vec::new();
    if !json_out {
        println!(
            "cell {:?}: {} viewpoints, robot {:?}",
            cell.config.name,
            cell.views.len(),
            cell.robot.name
        );
    }
    for view in cell.views.iter().chain(std::iter::once(&home_view(&cell))) {
        let here = arm.state().positions().to_vec();
        // Direct if collision-free, else through home.
        let trajectory = match planner.plan(&[here.clone(), view.joints.clone()]) {
            Ok(t) => t,
            Err(PlanError::Collision { .. }) => {
                planner.plan(&[here, cell.home.clone(), view.joints.clone()])?
            }
            Err(e) => return Err(e.into()),
        };
        let duration = trajectory.duration();
        arm.execute(trajectory)?;
        let state = arm.wait_until_at_rest(Duration::from_secs_f64(duration * 2.0 + 2.0))?;
        let camera = cell.camera_pose(state.positions());
        let (dp, dr) = pose_error(&camera, &view.camera_pose);
        let t = camera.translation.vector;
        if !json_out {
            println!(
                "  {:<6} {:.2} s  camera xyz = [{:.4}, {:.4}, {:.4}] m  quat wxyz = {:.4?}  (off target {:.1e} m, {:.1e} rad)",
                view.name,
                duration,
                t.x,
                t.y,
                t.z,
                quat_wxyz(&camera),
                dp,
                dr
            );
        }
        views.push(json!({"view": view.name, "duration_s": duration, "camera_xyz": [t.x, t.y, t.z], "camera_wxyz": quat_wxyz(&camera), "position_error_m": dp, "rotation_error_rad": dr, "joints": state.positions()}));
    }
    let stats = arm.loop_stats();
    if json_out {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"cell": cell.config.name, "views": views, "control_loop": stats})
            )?
        );
    } else {
        println!(
            "control loop: {} ticks at {:.0} Hz, period jitter p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
            stats.ticks,
            cell.config.motion.control_rate_hz,
            stats.jitter_p50_us,
            stats.jitter_p99_us,
            stats.jitter_max_us
        );
    }
    Ok(0)
}

fn home_view(cell: &Cell) -> physcell::cell::SolvedView {
    physcell::cell::SolvedView {
        name: "home".into(),
        camera_pose: cell.camera_pose(&cell.home),
        joints: cell.home.clone(),
    }
}
