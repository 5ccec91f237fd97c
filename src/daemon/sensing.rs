//! What estimate requests and picks share: moving the camera to a named view, and
//! estimating the poses on the next frame (published, recorded, kept for picks).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{Value, json};

use super::perception::Perception;
use super::recent::RecentEstimate;
use super::recording::RecordItem;
use super::{DaemonError, Shared, lock};
use crate::geometry::quat_wxyz;
use crate::ipc::frames::unix_ns;

/// How long an estimate waits for a fresh frame.
const FRAME_TIMEOUT: Duration = Duration::from_secs(5);

/// Moves the camera to view `name` (collision-checked, jerk-limited) and waits for rest.
pub fn move_to_view(shared: &Shared, name: &str) -> Result<Value, DaemonError> {
    let cell = &shared.cell;
    let view = cell.view(name).ok_or_else(|| {
        let known: Vec<&str> = cell.views.iter().map(|v| v.name.as_str()).collect();
        DaemonError::Refused(format!("no view {name:?}; the cell has {known:?}"))
    })?;
    let arm = &shared.backend.arm;
    let here = arm.state().positions().to_vec();
    let mut planner = cell.planner();
    let trajectory = cell
        .plan_move(&mut planner, &here, &view.joints)
        .map_err(|e| DaemonError::Refused(format!("moving to {name:?}: {e}")))?;
    let duration = trajectory.duration();
    let state = arm
        .follow(trajectory)
        .map_err(|e| DaemonError::Backend(format!("arm: {e}")))?;
    let camera = cell.camera_pose(state.positions());
    let t = camera.translation.vector;
    Ok(json!({
        "view": name,
        "duration_s": duration,
        "camera_xyz": [t.x, t.y, t.z],
        "camera_wxyz": quat_wxyz(&camera),
    }))
}

/// Estimates the poses on the first frame captured after now (the camera is where the arm
/// holds it now), publishes, records and keeps them (for picks); the reply, and the
/// estimate as kept.
pub fn estimate_now(
    shared: &Shared,
    perception: &Mutex<Perception>,
) -> Result<(Value, Arc<RecentEstimate>), DaemonError> {
    // Read before the frame: whatever moves from now on makes this estimate stale.
    let generation = shared.scene_generation();
    // The frame after the next: the next one may have started rendering before the call.
    let wanted = shared.latest_frame_id().map_or(0, |id| id + 2);
    let (frame, captured) = shared
        .frame_at_least(wanted, FRAME_TIMEOUT)
        .ok_or_else(|| {
            DaemonError::Backend(format!("no frame from the camera within {FRAME_TIMEOUT:?}"))
        })?;
    let (record, mut reply) = lock(perception).estimate(
        &shared.camera_id,
        &frame,
        shared.backend.truth.as_deref(),
        &shared.library,
        &shared.poses,
    )?;
    // Frame captured → poses published: what a cell waiting to pick waits for.
    let latency = captured.elapsed().as_secs_f64();
    reply["latency_s"] = json!(latency);
    shared.health.estimated(json!({
        "estimate_id": record.estimate_id,
        "frame_id": record.frame_id,
        "seconds": record.seconds,
        "latency_s": latency,
        "stages": record.stages,
        "budget_cuts": record.budget_cuts,
        "objects": record.objects.len(),
    }));
    shared.record(RecordItem::Estimate(unix_ns(), record.clone()));
    let kept = lock(&shared.estimates).push(RecentEstimate {
        record,
        frame,
        captured,
        generation,
    });
    Ok((reply, kept))
}
