//! Reconfiguring the scene between labeling rounds (Alg. 6, step 6): pick one of the objects
//! the round labeled and put it down on a free placement of the cell, so that the next round
//! sees a new configuration.
//!
//! Everything is planned before the arm moves: the grasp (pre-grasp and grasp by IK), the
//! placement (pre-place and place, with the object in the gripper), and every motion between
//! them — collision-checked against the cell and the other labeled objects at their
//! estimated poses, with the held object checked as part of the arm while it is carried.
//! Only a complete plan is executed: approach, grasp, lift, transfer, place, release,
//! retreat, home. A grasp the gripper does not confirm (the fingers closed on nothing) backs
//! off and goes home; the next object is tried. Nothing waits without a timeout.

use std::time::Instant;

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::cell::Cell;
use crate::pick::{
    AttemptOutcome, Execution, Hands, KnownObject, KnownScene, MotionAudit, ObjectGeometry, Phase,
    PickOptions, PlanInput, Spot, execute, plan,
};

/// One object tried.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Attempt {
    /// The object.
    pub object_id: u32,
    /// What happened.
    #[serde(flatten)]
    pub outcome: AttemptOutcome,
    /// Collisions the audit found in the executed motions (phase and what).
    pub collisions: Vec<(Phase, String)>,
    /// Time planning (IK, grasps, placements, every motion), s.
    pub planning_seconds: f64,
    /// Time planning and moving, s.
    pub seconds: f64,
}

/// One reconfiguration: the attempts, in order, the last one placed when any was.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Reconfiguration {
    /// Every object tried.
    pub attempts: Vec<Attempt>,
    /// Wall time, s.
    pub seconds: f64,
}

impl Reconfiguration {
    /// The attempt that placed an object.
    pub fn placed(&self) -> Option<&Attempt> {
        self.attempts
            .iter()
            .find(|a| matches!(a.outcome, AttemptOutcome::Placed { .. }))
    }
}

/// Picks one of the scene's labeled objects (in an order drawn from `rng`) and places it on
/// a free placement of the cell; tries up to `options.max_attempts` objects.
pub fn reconfigure(
    cell: &Cell,
    hands: &Hands<'_>,
    scene: &KnownScene<'_>,
    geometry: &ObjectGeometry<'_>,
    options: &PickOptions,
    rng: &mut ChaCha8Rng,
    audit: &mut dyn MotionAudit,
) -> Reconfiguration {
    let started = Instant::now();
    let objects = scene.objects;
    let mut order: Vec<usize> = (0..objects.len()).collect();
    order.shuffle(rng);
    let mut attempts = Vec::new();
    for &i in order.iter().take(options.max_attempts) {
        let attempt_started = Instant::now();
        let target = objects[i];
        let others = KnownObject::others(objects, i);
        // The placements in an order of their own per object.
        let mut spots: Vec<Spot> = cell
            .config
            .placements
            .iter()
            .map(|p| Spot {
                name: p.name.clone(),
                position: p.position,
                yaw: None,
            })
            .collect();
        spots.shuffle(rng);
        let start = hands.arm.state().positions().to_vec();
        let planned = plan(&PlanInput {
            cell,
            start: &start,
            target: &target,
            others: &others,
            occupancy: scene.occupancy,
            geometry,
            options,
            spots: &spots,
            skip_grasps: 0,
        });
        let planning_seconds = attempt_started.elapsed().as_secs_f64();
        let (outcome, collisions) = match planned {
            Err(outcome) => (outcome, Vec::new()),
            Ok(plan) => {
                let mut run = Execution {
                    hands,
                    options,
                    audit: &mut *audit,
                    stopped: &|| false,
                    on_step: &mut |_| {},
                    home: true,
                };
                let executed = execute(&mut run, &target, &plan);
                (executed.outcome, executed.collisions)
            }
        };
        let placed = matches!(outcome, AttemptOutcome::Placed { .. });
        tracing::info!(
            "pick-and-place of object {}: {outcome:?} in {:.1} s",
            target.object_id.0,
            attempt_started.elapsed().as_secs_f64()
        );
        attempts.push(Attempt {
            object_id: target.object_id.0,
            outcome,
            collisions,
            planning_seconds,
            seconds: attempt_started.elapsed().as_secs_f64(),
        });
        if placed {
            break;
        }
    }
    Reconfiguration {
        attempts,
        seconds: started.elapsed().as_secs_f64(),
    }
}
