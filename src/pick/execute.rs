//! Running a planned pick-and-place with the checks a cell needs: every motion is audited
//! just before it runs, the gripper's measured opening confirms the grasp and — after the
//! lift, the transfer and the descent — that the object is still held, and a stop request
//! ends the pick after the motion in progress (the arm stops; the gripper is not touched, so
//! it keeps holding what it holds). Each step is timed.

use std::time::{Duration, Instant};

use super::plan::PickPlan;
use super::{AttemptOutcome, Hands, KnownObject, MotionAudit, Phase, PickOptions};
use crate::robot::{Arm, JointTrajectory};

/// One timed step of a pick: a motion (its [`Phase::name`]) or a gripper action (`open`,
/// `grasp`, `release`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Step {
    /// What it was.
    pub name: &'static str,
    /// How long it took, s.
    pub seconds: f64,
}

/// What running a plan needs besides the plan.
pub struct Execution<'a> {
    /// The arm and gripper.
    pub hands: &'a Hands<'a>,
    /// How to pick.
    pub options: &'a PickOptions,
    /// Checks each motion against what is really there.
    pub audit: &'a mut dyn MotionAudit,
    /// True once a stop was asked for.
    pub stopped: &'a dyn Fn() -> bool,
    /// Told each step's name as it starts (the status shows it).
    pub on_step: &'a mut dyn FnMut(&'static str),
    /// Whether the arm goes home after the retreat; a caller that moves on at once (to a
    /// view, to check the placement) saves the detour.
    pub home: bool,
}

/// How a plan ran.
#[derive(Debug, Clone, PartialEq)]
pub struct Executed {
    /// How it ended.
    pub outcome: AttemptOutcome,
    /// The steps run, in order.
    pub steps: Vec<Step>,
    /// Collisions the audit found in the motions run (phase and what).
    pub collisions: Vec<(Phase, String)>,
}

/// Runs `plan`, the pick-and-place of `target`.
pub fn execute(run: &mut Execution<'_>, target: &KnownObject, plan: &PickPlan) -> Executed {
    let mut steps = Vec::new();
    let mut collisions = Vec::new();
    let m = &plan.motions;
    let mut runner = Runner {
        run,
        target,
        steps: &mut steps,
        collisions: &mut collisions,
    };
    let result = (|| {
        runner.gripper("open", true)?;
        runner.motion(Phase::ToPregrasp, &m.to_pregrasp)?;
        runner.motion(Phase::Approach, &m.approach)?;
        if !runner.gripper("grasp", false)? {
            runner.gripper("open", true)?;
            runner.motion(Phase::Retreat, &m.abort.0)?;
            runner.motion(Phase::Home, &m.abort.1)?;
            return Err(AttemptOutcome::GraspMissed);
        }
        for (phase, motion) in [
            (Phase::Lift, &m.lift),
            (Phase::Transfer, &m.transfer),
            (Phase::Place, &m.place),
        ] {
            runner.motion(phase, motion)?;
            runner.still_holding(phase)?;
        }
        runner.gripper("release", true)?;
        runner.motion(Phase::Retreat, &m.retreat)?;
        if runner.run.home {
            runner.motion(Phase::Home, &m.home)?;
        }
        Ok(())
    })();
    let outcome = match result {
        Ok(()) => AttemptOutcome::Placed {
            placement: plan.placement.clone(),
            release_pose: plan.release_pose,
        },
        Err(outcome) => outcome,
    };
    Executed {
        outcome,
        steps,
        collisions,
    }
}

/// Runs the steps of one plan and keeps their record.
struct Runner<'r, 'a> {
    run: &'r mut Execution<'a>,
    target: &'r KnownObject,
    steps: &'r mut Vec<Step>,
    collisions: &'r mut Vec<(Phase, String)>,
}

impl Runner<'_, '_> {
    /// Runs one motion: refused once a stop was asked for; a stop during it ends the pick
    /// after it.
    fn motion(&mut self, phase: Phase, t: &JointTrajectory) -> Result<(), AttemptOutcome> {
        if (self.run.stopped)() {
            return Err(AttemptOutcome::Stopped { phase });
        }
        (self.run.on_step)(phase.name());
        if let Some(hit) = self.run.audit.check(phase, self.target.object_id, t) {
            self.collisions.push((phase, hit));
        }
        let started = Instant::now();
        let moved = move_along(self.run.hands.arm, t);
        self.steps.push(Step {
            name: phase.name(),
            seconds: started.elapsed().as_secs_f64(),
        });
        if (self.run.stopped)() {
            return Err(AttemptOutcome::Stopped { phase });
        }
        moved.map_err(|reason| AttemptOutcome::MotionFailed {
            reason: format!("{}: {reason}", phase.name()),
        })
    }

    /// Opens the gripper fully or closes it; whether it holds something when it stops.
    fn gripper(&mut self, name: &'static str, open: bool) -> Result<bool, AttemptOutcome> {
        let gripper = self.run.hands.gripper;
        (self.run.on_step)(name);
        let started = Instant::now();
        let width = if open { gripper.max_width() } else { 0.0 };
        gripper
            .move_to(width)
            .map_err(|e| AttemptOutcome::MotionFailed {
                reason: format!("gripper: {e}"),
            })?;
        let deadline = started + self.run.options.gripper_timeout;
        let holding = loop {
            let status = gripper.status();
            if !status.moving {
                break status.holding;
            }
            if Instant::now() > deadline {
                return Err(AttemptOutcome::MotionFailed {
                    reason: "gripper did not finish in time".into(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        self.steps.push(Step {
            name,
            seconds: started.elapsed().as_secs_f64(),
        });
        Ok(holding)
    }

    /// Whether the gripper still holds the object after `phase`: closed past it, it has
    /// dropped it.
    fn still_holding(&self, phase: Phase) -> Result<(), AttemptOutcome> {
        let gripper = self.run.hands.gripper;
        let deadline = Instant::now() + self.run.options.gripper_timeout;
        // Fingers closing after a slip are still moving: wait for them to stop.
        loop {
            let status = gripper.status();
            if status.holding {
                return Ok(());
            }
            if !status.moving || Instant::now() > deadline {
                return Err(AttemptOutcome::Dropped { phase });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// Follows `trajectory` to rest ([`Arm::follow`]).
fn move_along(arm: &dyn Arm, trajectory: &JointTrajectory) -> Result<(), String> {
    arm.follow(trajectory.clone()).map_err(|e| e.to_string())?;
    Ok(())
}
