//! The joint-state thread: publishes the arm at the control rate, and feeds the recording
//! and the live view at the (lower) joint rate with the URDF's tree of links for `/tf`.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

use super::recording::RecordItem;
use super::{DaemonError, Pacer, Shared};
use crate::ipc::frames::unix_ns;
use crate::ipc::layout::{JointStatesV1, MAX_JOINTS};
use crate::ipc::services::SamplePublisher;
use crate::record::JointStatesRecord;
use crate::record::writer::WORLD_FRAME;
use crate::robot::ArmStatus;

fn status_code(s: ArmStatus) -> u32 {
    match s {
        ArmStatus::Idle => 0,
        ArmStatus::Executing => 1,
        ArmStatus::Servoing => 2,
        ArmStatus::Stopping(_) => 3,
        ArmStatus::Stopped(_) => 4,
    }
}

/// Starts the thread.
///
/// # Errors
/// The arm has more joints than a sample holds, or the thread cannot be spawned.
pub fn spawn(
    shared: Arc<Shared>,
    publisher: SamplePublisher<JointStatesV1>,
    record_rate_hz: f64,
) -> Result<JoinHandle<()>, DaemonError> {
    let dof = shared.backend.arm.dof();
    if dof > MAX_JOINTS {
        return Err(DaemonError::Backend(format!(
            "the arm has {dof} joints; joint-state samples hold {MAX_JOINTS}"
        )));
    }
    let rate = shared.cell.config.motion.control_rate_hz;
    let period = Duration::from_secs_f64(1.0 / rate);
    let record_every = (rate / record_rate_hz).round().max(1.0) as u64;
    std::thread::Builder::new()
        .name("joint-states".into())
        .spawn(move || {
            let cell = &shared.cell;
            let names: Vec<String> = cell
                .arm_variables
                .iter()
                .map(|&v| cell.robot.variables[v].name.clone())
                .collect();
            let mut sequence = 0u64;
            let mut pacer = Pacer::new(period);
            let mut failures = 0u64;
            while !shared.stop.load(Ordering::Acquire) {
                let state = shared.backend.arm.state();
                let gripper = shared.backend.gripper.status();
                let mut sample = JointStatesV1 {
                    sequence,
                    unix_ns: unix_ns(),
                    count: dof as u32,
                    status: status_code(state.status),
                    gripper_width: gripper.width,
                    ..JointStatesV1::default()
                };
                sample.positions[..dof].copy_from_slice(state.positions());
                sample.velocities[..dof].copy_from_slice(state.velocities());
                match publisher.send_copy(sample) {
                    Ok(_) => {
                        shared.health.joint_samples.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        failures += 1;
                        if failures == 1 {
                            tracing::error!("joint states: {e:?}");
                        }
                    }
                }
                if sequence.is_multiple_of(record_every) && shared.is_observed() {
                    let q = cell.full_configuration(state.positions());
                    let links = link_tree(&cell.robot, &q);
                    let record = JointStatesRecord {
                        names: names.clone(),
                        positions: state.positions().to_vec(),
                        velocities: state.velocities().to_vec(),
                        gripper_width: gripper.width,
                    };
                    shared.record(RecordItem::Joints(sample.unix_ns, record, links));
                }
                sequence += 1;
                pacer.wait();
            }
        })
        .map_err(|e| DaemonError::Backend(format!("joint-state thread: {e}")))
}

/// The URDF's tree at joint positions `q`: `(parent, child, T_parent_child)` for every link,
/// the root's parent the world frame (which the robot's base is placed in), as `/tf` has it.
pub fn link_tree(
    robot: &crate::robot::RobotModel,
    q: &[f64],
) -> Vec<(String, String, nalgebra::Isometry3<f64>)> {
    let poses = robot.link_poses(q);
    robot
        .links
        .iter()
        .zip(&poses)
        .map(|(link, pose)| match &link.joint {
            None => (WORLD_FRAME.to_owned(), link.name.clone(), *pose),
            Some(joint) => {
                let parent = joint.parent.0 as usize;
                (
                    robot.links[parent].name.clone(),
                    link.name.clone(),
                    poses[parent].inverse() * pose,
                )
            }
        })
        .collect()
}
