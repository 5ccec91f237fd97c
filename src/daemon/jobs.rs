//! What each control request does. The tokio control plane spawns one task per request;
//! anything slow (motion, estimates, starting and finishing recordings) runs on the
//! blocking pool, and jobs that move the arm take the motion lock so they run one at a time.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use super::perception::Perception;
use super::recording::{RecordRequest, start_recording, stop_recording};
use super::sensing::{estimate_now, move_to_view};
use super::server::Job;
use super::{DaemonError, Shared, calibration, lock, picking, selflearning, status};
use crate::backend::Slip;
use crate::ipc::control::{Command, Reply};

/// How long gripper motions may take.
const GRIPPER_TIMEOUT: Duration = Duration::from_secs(5);

/// Runs jobs.
#[derive(Clone)]
pub struct Runner {
    shared: Arc<Shared>,
    perception: Arc<Mutex<Perception>>,
    motion: Arc<tokio::sync::Mutex<()>>,
}

impl Runner {
    /// A runner over the daemon's state.
    pub fn new(shared: Arc<Shared>, perception: Arc<Mutex<Perception>>) -> Self {
        Runner {
            shared,
            perception,
            motion: Arc::new(tokio::sync::Mutex::new(())),
        }
    }

    /// Runs `job` in its own task and answers it; a failure is logged, counted and answered
    /// with its message.
    pub fn spawn(&self, job: Job) {
        let runner = self.clone();
        tokio::spawn(async move {
            let what = format!("{:?}", job.command);
            let started = Instant::now();
            let reply = match runner.run(job.command).await {
                Ok(body) => {
                    runner
                        .shared
                        .health
                        .jobs_done
                        .fetch_add(1, Ordering::Relaxed);
                    Reply::ok(body)
                }
                Err(e) => {
                    runner
                        .shared
                        .health
                        .jobs_failed
                        .fetch_add(1, Ordering::Relaxed);
                    tracing::warn!("request {what} failed: {e}");
                    match e {
                        DaemonError::Failed {
                            message,
                            mut details,
                        } => {
                            details["error"] = json!(message);
                            Reply {
                                ok: false,
                                body: details,
                            }
                        }
                        e => Reply::error(e),
                    }
                }
            };
            tracing::debug!("request {what}: {:.3} s", started.elapsed().as_secs_f64());
            let _ = job.reply.send(reply);
        });
    }

    async fn run(&self, command: Command) -> Result<Value, DaemonError> {
        let shared = self.shared.clone();
        let moves = match &command {
            Command::MoveToView { .. } => Some("move"),
            Command::Estimate { view: Some(_) } => Some("estimate from a view"),
            Command::OpenGripper | Command::CloseGripper => Some("gripper"),
            Command::StartSelfLearning { .. } => Some("start self-learning"),
            Command::Pick { .. } => Some("pick"),
            Command::Calibrate { .. } => Some("calib"),
            _ => None,
        };
        if let Some(what) = moves {
            selflearning::refuse_while_running(&shared, what)?;
        }
        match command {
            Command::Status => Ok(status::status(&shared)),
            Command::MoveToView { view } => {
                let _motion = self.motion.lock().await;
                blocking(move || move_to_view(&shared, &view)).await
            }
            Command::Estimate { view } => {
                let _motion = self.motion.lock().await;
                let perception = self.perception.clone();
                blocking(move || {
                    let moved = view.map(|v| move_to_view(&shared, &v)).transpose()?;
                    let (mut reply, _) = estimate_now(&shared, &perception)?;
                    if let Some(m) = moved {
                        reply["moved"] = m;
                    }
                    Ok(reply)
                })
                .await
            }
            Command::OpenGripper => blocking(move || gripper(&shared, true)).await,
            Command::CloseGripper => blocking(move || gripper(&shared, false)).await,
            Command::Pick { request } => {
                let _motion = self.motion.lock().await;
                let perception = self.perception.clone();
                blocking(move || picking::pick(&shared, &perception, &request)).await
            }
            Command::Calibrate { request } => {
                let _motion = self.motion.lock().await;
                blocking(move || calibration::calibrate(&shared, &request)).await
            }
            Command::Stop => Ok(stop(&shared)),
            Command::SimSlip { when } => sim_slip(&shared, &when),
            Command::StartRecording { request } => {
                blocking(move || {
                    start_recording(&shared, RecordRequest::parse(request.as_deref())?)
                })
                .await
            }
            Command::StopRecording => blocking(move || stop_recording(&shared)).await,
            Command::StartSelfLearning { settings } => {
                // The session holds the motion lock until it ends.
                let motion = self.motion.clone().lock_owned().await;
                let perception = self.perception.clone();
                blocking(move || {
                    selflearning::start(&shared, &perception, settings.as_deref(), motion)
                })
                .await
            }
            Command::StopSelfLearning => blocking(move || selflearning::stop(&shared)).await,
        }
    }
}

/// Runs `f` on the blocking pool.
async fn blocking(
    f: impl FnOnce() -> Result<Value, DaemonError> + Send + 'static,
) -> Result<Value, DaemonError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| DaemonError::Backend(format!("the job panicked: {e}")))?
}

/// Ends what moves the arm: the pick or calibration in progress stops at the motion in
/// progress, a self-learning session at its next step, and the arm stops now. The gripper is not
/// touched: it keeps holding what it holds.
fn stop(shared: &Shared) -> Value {
    shared.stops.fetch_add(1, Ordering::AcqRel);
    shared.backend.arm.stop();
    let pick = lock(&shared.pick).as_ref().map(|p| p.status());
    let self_learning = selflearning::request_stop(shared);
    json!({"pick": pick, "self_learning": self_learning})
}

/// Makes a simulated gripper slip (`next-grasp` or `now`).
fn sim_slip(shared: &Shared, when: &str) -> Result<Value, DaemonError> {
    let slip = Slip::parse(when).ok_or_else(|| {
        DaemonError::Refused(format!("sim slip {when:?}: give next-grasp or now"))
    })?;
    let truth = shared
        .backend
        .truth
        .as_ref()
        .ok_or_else(|| DaemonError::Refused("sim slip: this cell is not simulated".into()))?;
    truth
        .slip(slip)
        .map_err(|e| DaemonError::Refused(format!("sim slip {when}: {e}")))?;
    shared.scene_changed();
    Ok(json!({"slip": slip.name()}))
}

fn gripper(shared: &Shared, open: bool) -> Result<Value, DaemonError> {
    let g = &shared.backend.gripper;
    // Opening may drop what it holds; closing may push what it meets.
    shared.scene_changed();
    let result = if open { g.open() } else { g.close() };
    result.map_err(|e| DaemonError::Refused(format!("gripper: {e}")))?;
    let started = Instant::now();
    while g.status().moving {
        if started.elapsed() > GRIPPER_TIMEOUT {
            g.stop();
            return Err(DaemonError::Backend(format!(
                "the gripper did not finish within {GRIPPER_TIMEOUT:?}"
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let s = g.status();
    Ok(json!({"width_m": s.width, "holding": s.holding}))
}
