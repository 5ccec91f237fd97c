//! The `pick` request, the cell's own job for its clients: find the object asked for (in the
//! latest estimate when it is recent and confident, else by estimating from a view), plan
//! the whole pick-and-place against the other estimated objects and what the camera saw
//! ([`crate::pick::plan`]), run it with its grasp and hold checks ([`crate::pick::execute`];
//! an empty grasp is retried once with the next grasp), and check by estimating again that
//! the object is at the placement.
//!
//! The answer says how it went: success, or the reason it failed (`not found`, `no grasp`,
//! `unreachable`, `placement occupied`, `supporting`, `empty grasp`, `dropped`,
//! `not at placement`, `stopped`, `motion failed`), every phase's time (the estimates apart,
//! with their stages), the grasp, the release pose and the object's pose as re-estimated.
//! The job holds the motion lock; a `stop` request ends it after the motion in progress
//! (the arm stops, the gripper keeps what it holds).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::perception::Perception;
use super::recent::RecentEstimate;
use super::recording::RecordItem;
use super::sensing::{estimate_now, move_to_view};
use super::{DaemonError, Shared, lock};
use crate::ipc::frames::unix_ns;
use crate::objects::ObjectId;
use crate::perception::multiview::SurfaceBounds;
use crate::pick::audit::TruthAudit;
use crate::pick::occupancy::{Occupancy, OccupancyOptions};
use crate::pick::{
    AttemptOutcome, Execution, Hands, KnownObject, MotionAudit, ObjectGeometry, PickOptions,
    PickPlan, PlanInput, PlannedOnly, Spot, Step, execute, plan,
};
use crate::record::{ObjectPoseRecord, PoseRecord};

/// A re-estimated object of the same id this close to where the named estimate had it is
/// the same object, m.
const SAME_OBJECT: f64 = 0.05;

/// A camera this close to a view's pose was at that view, m.
const SAME_VIEW: f64 = 0.02;

/// Where an object was last estimated, and from where.
struct Seen {
    /// Its position, world frame.
    at: Vector3<f64>,
    /// `T_world_camera` of the frame it was estimated on.
    from: Isometry3<f64>,
}

/// Objects of the asked-for name tried, best score first, when the request names no
/// instance (one without a reachable grasp gives way to the next).
const CANDIDATES_TRIED: usize = 3;

/// What a `pick` request says (JSON).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickRequest {
    /// The object's name in the library.
    pub object: Option<String>,
    /// Which of the estimated objects of that name (the estimate's `instance`, from 0).
    pub instance: Option<u32>,
    /// An estimate id: pick its object `index`.
    pub estimate: Option<u64>,
    /// See `estimate`.
    pub index: Option<usize>,
    /// A `[[placements]]` name.
    pub place: Option<String>,
    /// A point on the surface, `[x, y]` or `[x, y, yaw]` (surface frame, m and rad).
    pub at: Option<Vec<f64>>,
    /// The view to estimate from.
    pub view: Option<String>,
}

/// Which object to pick.
enum Target {
    /// An object of the library by name, optionally one instance of it.
    Named {
        name: String,
        object_id: ObjectId,
        instance: Option<u32>,
    },
    /// Object `index` of a kept estimate.
    Listed {
        estimate: Arc<RecentEstimate>,
        index: usize,
    },
}

/// A checked request.
struct Parsed {
    target: Target,
    spot: Spot,
    view: Option<String>,
}

/// What the status shows of the pick in progress.
#[derive(Debug, Clone)]
pub struct PickProgress {
    /// What was asked (the object's name).
    pub object: String,
    /// The step running.
    pub step: &'static str,
    /// When the pick started.
    pub started: Instant,
}

impl PickProgress {
    /// The status document's `pick`.
    pub fn status(&self) -> Value {
        json!({
            "object": self.object,
            "step": self.step,
            "elapsed_s": self.started.elapsed().as_secs_f64(),
        })
    }
}

/// An estimate a pick used.
#[derive(Debug, Clone, Serialize)]
struct EstimateUse {
    /// `pick` (to find the object) or `verify` (to check the placement).
    purpose: &'static str,
    estimate_id: u64,
    /// Taken from an earlier request (no time spent on it here).
    reused: bool,
    /// Its age when used, s.
    age_s: f64,
    /// How long it took, s.
    seconds: f64,
    /// Its stages' seconds.
    stages: std::collections::BTreeMap<String, f64>,
}

/// The chosen object as estimated.
#[derive(Debug, Clone, Serialize)]
struct Chosen {
    name: String,
    object_id: u32,
    instance: u32,
    score: f64,
    estimate_id: u64,
    pose: PoseRecord,
}

/// The answer of a pick, and what its recording says.
#[derive(Debug, Default, Serialize)]
struct PickReport {
    ok: bool,
    /// Why it failed (`None` on success).
    reason: Option<&'static str>,
    object: Option<Chosen>,
    placement: Option<String>,
    /// Which reachable grasp the last attempt used (0 the first).
    grasp_index: Option<usize>,
    /// Grasps executed (2 after an empty grasp).
    grasps_executed: usize,
    /// Every timed step in order: `move_to_view`, `estimate`, `plan`, gripper actions, the
    /// motions (`to_pregrasp`, `approach`, `lift`, `transfer`, `place`, `retreat`, `home`).
    phases: Vec<Step>,
    estimates: Vec<EstimateUse>,
    /// Seconds spent estimating (the estimates made by this pick).
    estimate_s: f64,
    /// Request to answer, s.
    cycle_s: f64,
    /// Where the object was released, `T_world_object` as planned.
    release_pose: Option<PoseRecord>,
    /// The object as re-estimated at the placement.
    final_pose: Option<PoseRecord>,
    /// Distance in the surface plane from the release pose to the re-estimate, m.
    placement_offset_m: Option<f64>,
    /// On a simulated cell, the same distance to where the object really is, m.
    sim_truth_offset_m: Option<f64>,
    /// What the simulator's audit found the motions hit (always empty on a real cell).
    collisions: Vec<String>,
}

/// Why a pick did not succeed.
struct Failure {
    reason: &'static str,
    message: String,
}

impl Failure {
    fn new(reason: &'static str, message: impl Into<String>) -> Self {
        Failure {
            reason,
            message: message.into(),
        }
    }

    fn of(outcome: &AttemptOutcome, what: &str) -> Failure {
        let (reason, message) = match outcome {
            AttemptOutcome::NoGrasp => ("no grasp", format!("no reachable grasp of {what}")),
            AttemptOutcome::NoPlacement => (
                "unreachable",
                format!("the placement is out of reach with {what} in the gripper"),
            ),
            AttemptOutcome::PlacementOccupied => (
                "placement occupied",
                "something is at the placement".to_owned(),
            ),
            AttemptOutcome::Supporting => (
                "supporting",
                format!("something rests on {what}: lifting it would drag that along"),
            ),
            AttemptOutcome::GraspMissed => (
                "empty grasp",
                format!("the gripper closed on nothing twice picking {what}"),
            ),
            AttemptOutcome::Dropped { phase } => (
                "dropped",
                format!("{what} fell out of the gripper during {}", phase.name()),
            ),
            AttemptOutcome::Stopped { phase } => (
                "stopped",
                format!(
                    "stopped during {} (the gripper keeps what it holds)",
                    phase.name()
                ),
            ),
            AttemptOutcome::MotionFailed { reason } => ("motion failed", reason.clone()),
            AttemptOutcome::Placed { .. } => ("placed", String::new()),
        };
        Failure { reason, message }
    }
}

/// Runs the pick `text` asks for (the request JSON).
///
/// # Errors
/// A malformed request ([`DaemonError::Refused`]); a pick that ran and failed
/// ([`DaemonError::Failed`], with the report).
pub fn pick(
    shared: &Shared,
    perception: &std::sync::Mutex<Perception>,
    text: &str,
) -> Result<Value, DaemonError> {
    let started = Instant::now();
    let parsed = parse(shared, text)?;
    let stops = shared.stops.load(Ordering::Acquire);
    let stopped = || shared.stops.load(Ordering::Acquire) != stops;
    let what = match &parsed.target {
        Target::Named { name, .. } => name.clone(),
        Target::Listed { estimate, index } => estimate.record.objects[*index].name.clone(),
    };
    *lock(&shared.pick) = Some(PickProgress {
        object: what.clone(),
        step: "estimate",
        started,
    });
    let mut report = PickReport::default();
    let result = Picker {
        shared,
        perception,
        stopped: &stopped,
        report: &mut report,
        what: &what,
    }
    .run(&parsed);
    *lock(&shared.pick) = None;
    report.cycle_s = started.elapsed().as_secs_f64();
    report.ok = result.is_ok();
    if let Err(f) = &result {
        report.reason = Some(f.reason);
    }
    let body = serde_json::to_value(&report).map_err(|e| DaemonError::Backend(e.to_string()))?;
    shared.record(RecordItem::Pick(unix_ns(), body.clone()));
    tracing::info!(
        "pick of {what}: {} in {:.1} s",
        report.reason.unwrap_or("placed"),
        report.cycle_s
    );
    match result {
        Ok(()) => Ok(body),
        Err(f) => Err(DaemonError::Failed {
            message: f.message,
            details: body,
        }),
    }
}

/// Checks a request against the cell and the kept estimates.
fn parse(shared: &Shared, text: &str) -> Result<Parsed, DaemonError> {
    let bad = |m: String| DaemonError::Refused(format!("pick: {m}"));
    let r: PickRequest = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    let config = &shared.cell.config;
    let target = match (&r.object, r.estimate) {
        (Some(name), None) => {
            if r.index.is_some() {
                return Err(bad("index goes with estimate, not object".into()));
            }
            let object_id = shared
                .library
                .by_name(name)
                .map(|o| o.id)
                .ok_or_else(|| bad(format!("the cell's library has no object {name:?}")))?;
            Target::Named {
                name: name.clone(),
                object_id,
                instance: r.instance,
            }
        }
        (None, Some(id)) => {
            if r.instance.is_some() {
                return Err(bad("instance goes with object, not estimate".into()));
            }
            let index = r.index.ok_or_else(|| bad("estimate needs index".into()))?;
            let estimate = lock(&shared.estimates).find(id).ok_or_else(|| {
                bad(format!(
                    "estimate {id} is not among the last {} the daemon keeps",
                    super::recent::KEPT
                ))
            })?;
            let n = estimate.record.objects.len();
            if index >= n {
                return Err(bad(format!(
                    "estimate {id} has {n} objects; no index {index}"
                )));
            }
            Target::Listed { estimate, index }
        }
        _ => {
            return Err(bad(
                "give either object (and instance) or estimate and index".into(),
            ));
        }
    };
    let spot = match (&r.place, &r.at) {
        (Some(name), None) => {
            let p = config
                .placements
                .iter()
                .find(|p| &p.name == name)
                .ok_or_else(|| {
                    let known: Vec<&str> =
                        config.placements.iter().map(|p| p.name.as_str()).collect();
                    bad(format!("no placement {name:?}; the cell has {known:?}"))
                })?;
            Spot {
                name: p.name.clone(),
                position: p.position,
                yaw: None,
            }
        }
        (None, Some(at)) => point_spot(at, config.surface.extent).map_err(bad)?,
        _ => return Err(bad("give either place or at".into())),
    };
    if let Some(view) = &r.view
        && shared.cell.view(view).is_none()
    {
        let known: Vec<&str> = shared.cell.views.iter().map(|v| v.name.as_str()).collect();
        return Err(bad(format!("no view {view:?}; the cell has {known:?}")));
    }
    Ok(Parsed {
        target,
        spot,
        view: r.view,
    })
}

/// The spot of `at = [x, y]` or `[x, y, yaw]`, inside a surface of `extent`.
fn point_spot(at: &[f64], extent: [f64; 2]) -> Result<Spot, String> {
    if !(2..=3).contains(&at.len()) || at.iter().any(|v| !v.is_finite()) {
        return Err(format!(
            "at {at:?}: give [x, y] or [x, y, yaw], finite numbers"
        ));
    }
    let (x, y) = (at[0], at[1]);
    if x.abs() > extent[0] / 2.0 || y.abs() > extent[1] / 2.0 {
        return Err(format!(
            "at [{x}, {y}] is off the surface (x within ±{}, y within ±{} m of its centre)",
            extent[0] / 2.0,
            extent[1] / 2.0
        ));
    }
    Ok(Spot {
        name: format!("{x},{y}"),
        position: [x, y],
        yaw: at.get(2).copied(),
    })
}

/// One pick's run: its state and its report.
struct Picker<'a> {
    shared: &'a Shared,
    perception: &'a std::sync::Mutex<Perception>,
    stopped: &'a dyn Fn() -> bool,
    report: &'a mut PickReport,
    what: &'a str,
}

impl Picker<'_> {
    fn run(&mut self, parsed: &Parsed) -> Result<(), Failure> {
        let (estimate, candidates) = self.find(parsed)?;
        if (self.stopped)() {
            return Err(Failure::new("stopped", "stopped before the arm moved"));
        }
        let shared = self.shared;
        let known: Vec<KnownObject> = estimate
            .record
            .objects
            .iter()
            .map(|o| KnownObject {
                object_id: ObjectId(o.object_id),
                pose: o.world.to_isometry(),
            })
            .collect();
        let surface = SurfaceBounds {
            pose: shared.cell.config.surface_pose,
            extent: shared.cell.config.surface.extent,
        };
        let occupancy = Occupancy::observed(
            &[estimate.frame.as_ref()],
            &surface,
            &OccupancyOptions::default(),
        );
        let options = PickOptions::for_opening(shared.backend.gripper.max_width());
        let spots = [parsed.spot.clone()];
        let mut skip_grasps = 0;
        let mut chosen = candidates;
        // The best candidate until a plan says which one is picked.
        self.choose(&estimate, chosen[0]);
        let (index, release) = loop {
            let (index, planned) =
                self.plan_first(&known, &chosen, &occupancy, &options, &spots, skip_grasps)?;
            chosen = vec![index];
            self.choose(&estimate, index);
            match self.execute(&known[index], &planned, &options) {
                AttemptOutcome::Placed { release_pose, .. } => break (index, release_pose),
                AttemptOutcome::GraspMissed if skip_grasps == 0 => {
                    skip_grasps = planned.grasp_index + 1;
                }
                other => return Err(Failure::of(&other, self.what)),
            }
        };
        self.verify(
            parsed,
            known[index].object_id,
            &release,
            &estimate.frame.camera_pose,
        )
    }

    /// The estimate to pick from and the candidate objects in it (indices, best first).
    fn find(&mut self, parsed: &Parsed) -> Result<(Arc<RecentEstimate>, Vec<usize>), Failure> {
        let shared = self.shared;
        let config = &shared.cell.config.pick;
        let max_age = Duration::from_secs_f64(config.max_estimate_age_s);
        let generation = shared.scene_generation();
        let current = |e: &RecentEstimate| e.is_current(max_age, generation);
        match &parsed.target {
            Target::Listed { estimate, index } => {
                let o = &estimate.record.objects[*index];
                if current(estimate) && pickable(o, config.min_score) {
                    self.used("pick", estimate, true);
                    return Ok((estimate.clone(), vec![*index]));
                }
                let was = o.world.to_isometry().translation.vector;
                let view = self.view_for(parsed, Some(&was));
                let fresh = self.estimate("pick", &view)?;
                let same = nearest(&fresh, o.object_id, &was).filter(|&(i, d)| {
                    d <= SAME_OBJECT && pickable(&fresh.record.objects[i], config.min_score)
                });
                match same {
                    Some((i, _)) => Ok((fresh, vec![i])),
                    None => Err(Failure::new(
                        "not found",
                        format!(
                            "{} (estimate {} index {index}) is no longer within {SAME_OBJECT} m of where it was",
                            o.name, estimate.record.estimate_id
                        ),
                    )),
                }
            }
            Target::Named {
                name,
                object_id,
                instance,
            } => {
                let latest = lock(&shared.estimates).latest();
                if let Some(latest) = latest.filter(|e| current(e)) {
                    let found = candidates(&latest, *object_id, *instance, config.min_score);
                    if !found.is_empty() {
                        self.used("pick", &latest, true);
                        return Ok((latest, found));
                    }
                }
                let seen = self.last_seen(*object_id);
                let mut tried = Vec::new();
                for view in self.views_to_find(parsed, seen.as_ref()) {
                    let fresh = self.estimate("pick", &view)?;
                    let found = candidates(&fresh, *object_id, *instance, config.min_score);
                    if !found.is_empty() {
                        return Ok((fresh, found));
                    }
                    tried.push(format!(
                        "estimate {} from view {view:?}",
                        fresh.record.estimate_id
                    ));
                }
                let which = instance.map_or(String::new(), |k| format!(" instance {k}"));
                Err(Failure::new(
                    "not found",
                    format!(
                        "no {name}{which} with a score of at least {} in {}",
                        config.min_score,
                        tried.join(" or ")
                    ),
                ))
            }
        }
    }

    /// Where an object of `object_id` was last estimated (the newest kept estimate that has
    /// one, its best-scored), and where the camera was then.
    fn last_seen(&self, object_id: ObjectId) -> Option<Seen> {
        let estimates = lock(&self.shared.estimates);
        estimates.newest_first().find_map(|e| {
            e.record
                .objects
                .iter()
                .filter(|o| o.object_id == object_id.0)
                .max_by(|a, b| a.score.total_cmp(&b.score))
                .map(|o| Seen {
                    at: o.world.to_isometry().translation.vector,
                    from: e.frame.camera_pose,
                })
        })
    }

    /// The views to look for an object in, in order: the request's or the cell's
    /// `[pick] view` alone; else the view it was last seen from, then the view that looks
    /// most directly at where it was (or the first view), two at most.
    fn views_to_find(&self, parsed: &Parsed, seen: Option<&Seen>) -> Vec<String> {
        if let Some(v) = self.asked_view(parsed) {
            return vec![v];
        }
        let seen_from = seen.and_then(|s| self.view_at(&s.from));
        let direct = self.view_for(parsed, seen.map(|s| &s.at));
        both(seen_from, Some(direct))
    }

    /// The request's view, else the cell's `[pick] view`.
    fn asked_view(&self, parsed: &Parsed) -> Option<String> {
        parsed
            .view
            .clone()
            .or_else(|| self.shared.cell.config.pick.view.clone())
    }

    /// The view whose camera pose `camera` is (an estimate's frame taken there).
    fn view_at(&self, camera: &Isometry3<f64>) -> Option<String> {
        self.shared
            .cell
            .views
            .iter()
            .find(|v| {
                (v.camera_pose.translation.vector - camera.translation.vector).norm() < SAME_VIEW
            })
            .map(|v| v.name.clone())
    }

    /// The view to estimate from: the request's, the cell's `[pick] view`, else the view
    /// whose optical axis passes nearest `near` (the first view without it).
    fn view_for(&self, parsed: &Parsed, near: Option<&Vector3<f64>>) -> String {
        let cell = &self.shared.cell;
        if let Some(v) = self.asked_view(parsed) {
            return v;
        }
        let distance = |v: &crate::cell::SolvedView| {
            near.map_or(0.0, |p| {
                let c = v.camera_pose.translation.vector;
                let axis = v.camera_pose.rotation * Vector3::z();
                let d = p - c;
                (d - axis * d.dot(&axis)).norm()
            })
        };
        cell.views
            .iter()
            .min_by(|a, b| distance(a).total_cmp(&distance(b)))
            .map(|v| v.name.clone())
            .unwrap_or_default()
    }

    /// Moves to `view` and estimates, timing both.
    fn estimate(
        &mut self,
        purpose: &'static str,
        view: &str,
    ) -> Result<Arc<RecentEstimate>, Failure> {
        let shared = self.shared;
        self.step("move_to_view");
        let started = Instant::now();
        move_to_view(shared, view)
            .map_err(|e| Failure::new("motion failed", format!("moving to view {view:?}: {e}")))?;
        self.timed("move_to_view", started);
        self.step("estimate");
        let started = Instant::now();
        let (_, estimate) = estimate_now(shared, self.perception)
            .map_err(|e| Failure::new("estimate failed", e.to_string()))?;
        self.timed("estimate", started);
        self.report.estimate_s += started.elapsed().as_secs_f64();
        self.used(purpose, &estimate, false);
        Ok(estimate)
    }

    fn used(&mut self, purpose: &'static str, e: &RecentEstimate, reused: bool) {
        self.report.estimates.push(EstimateUse {
            purpose,
            estimate_id: e.record.estimate_id,
            reused,
            age_s: e.captured.elapsed().as_secs_f64(),
            seconds: e.record.seconds,
            stages: e.record.stages.clone(),
        });
    }

    fn choose(&mut self, estimate: &RecentEstimate, index: usize) {
        let o = &estimate.record.objects[index];
        self.report.object = Some(Chosen {
            name: o.name.clone(),
            object_id: o.object_id,
            instance: o.instance,
            score: o.score,
            estimate_id: estimate.record.estimate_id,
            pose: o.world,
        });
    }

    /// Plans the pick of the first of `candidates` that has a plan; the first one's failure
    /// when none has.
    fn plan_first(
        &mut self,
        known: &[KnownObject],
        candidates: &[usize],
        occupancy: &Occupancy,
        options: &PickOptions,
        spots: &[Spot],
        skip_grasps: usize,
    ) -> Result<(usize, PickPlan), Failure> {
        let shared = self.shared;
        let geometry = ObjectGeometry {
            meshes: &shared.meshes,
            bodies: &shared.bodies,
        };
        self.step("plan");
        let started = Instant::now();
        let start = shared.backend.arm.state().positions().to_vec();
        let mut first_failure = None;
        let mut planned = None;
        for &i in candidates.iter().take(CANDIDATES_TRIED) {
            let others = KnownObject::others(known, i);
            match plan(&PlanInput {
                cell: &shared.cell,
                start: &start,
                target: &known[i],
                others: &others,
                occupancy: Some(occupancy),
                geometry: &geometry,
                options,
                spots,
                skip_grasps,
            }) {
                Ok(p) => {
                    planned = Some((i, p));
                    break;
                }
                Err(outcome) => {
                    first_failure.get_or_insert(outcome);
                }
            }
        }
        self.timed("plan", started);
        match (planned, first_failure) {
            (Some(p), _) => Ok(p),
            (None, Some(outcome)) => Err(Failure::of(&outcome, self.what)),
            (None, None) => Err(Failure::new("not found", "no candidate to plan for")),
        }
    }

    /// Runs `plan`, counting the objects as possibly moved from the first motion on.
    fn execute(
        &mut self,
        target: &KnownObject,
        plan: &PickPlan,
        options: &PickOptions,
    ) -> AttemptOutcome {
        let shared = self.shared;
        self.report.grasp_index = Some(plan.grasp_index);
        self.report.placement = Some(plan.placement.clone());
        self.report.release_pose = Some(PoseRecord::from(&plan.release_pose));
        let hands = Hands {
            arm: shared.backend.arm.as_ref(),
            gripper: shared.backend.gripper.as_ref(),
        };
        let mut audit: Box<dyn MotionAudit> = match &shared.backend.truth {
            Some(truth) => Box::new(TruthAudit::new(
                &shared.cell,
                truth.as_ref(),
                &shared.bodies,
            )),
            None => Box::new(PlannedOnly),
        };
        shared.scene_changed();
        let executed = execute(
            &mut Execution {
                hands: &hands,
                options,
                audit: audit.as_mut(),
                stopped: self.stopped,
                on_step: &mut |name| note_step(shared, name),
                // The placement is checked from a view next: the arm goes there instead.
                home: false,
            },
            target,
            plan,
        );
        shared.scene_changed();
        self.report.grasps_executed += executed.steps.iter().filter(|s| s.name == "grasp").count();
        self.report.phases.extend(executed.steps);
        self.report.collisions.extend(
            executed
                .collisions
                .iter()
                .map(|(phase, what)| format!("{}: {what}", phase.name())),
        );
        executed.outcome
    }

    /// Estimates again and checks that an object of `object_id` is at `release`: from the
    /// view looking most directly at it, then (not seen there within tolerance) from the view
    /// the pick's estimate was made from (`picked_from`, its camera pose), unless the request
    /// or the cell names the view.
    fn verify(
        &mut self,
        parsed: &Parsed,
        object_id: ObjectId,
        release: &Isometry3<f64>,
        picked_from: &Isometry3<f64>,
    ) -> Result<(), Failure> {
        let at = release.translation.vector;
        if let Some(truth) = &self.shared.backend.truth {
            self.report.sim_truth_offset_m = truth
                .scene()
                .objects
                .iter()
                .filter(|o| o.object_id == object_id)
                .map(|o| planar(&o.pose.translation.vector, &at))
                .min_by(f64::total_cmp);
        }
        let tolerance = self.shared.cell.config.pick.placement_tolerance_m;
        let views = match self.asked_view(parsed) {
            Some(v) => vec![v],
            None => both(
                Some(self.view_for(parsed, Some(&at))),
                self.view_at(picked_from),
            ),
        };
        for view in &views {
            let estimate = self.estimate("verify", view)?;
            let Some((i, offset)) = nearest(&estimate, object_id.0, &at) else {
                continue;
            };
            // The nearest sighting so far is what the answer reports.
            if self.report.placement_offset_m.is_none_or(|d| offset < d) {
                self.report.final_pose = Some(estimate.record.objects[i].world);
                self.report.placement_offset_m = Some(offset);
            }
            if offset <= tolerance {
                return Ok(());
            }
        }
        Err(Failure::new(
            "not at placement",
            match self.report.placement_offset_m {
                Some(offset) => format!(
                    "{} is {offset:.3} m from where it was released (tolerance {tolerance} m)",
                    self.what
                ),
                None => format!("no {} seen after placing it (views {views:?})", self.what),
            },
        ))
    }

    fn step(&self, name: &'static str) {
        note_step(self.shared, name);
    }

    fn timed(&mut self, name: &'static str, started: Instant) {
        self.report.phases.push(Step {
            name,
            seconds: started.elapsed().as_secs_f64(),
        });
    }
}

/// Shows `name` as the running pick's step in the status.
fn note_step(shared: &Shared, name: &'static str) {
    if let Some(p) = lock(&shared.pick).as_mut() {
        p.step = name;
    }
}

/// The views given, in order, each once.
fn both(first: Option<String>, then: Option<String>) -> Vec<String> {
    let mut views: Vec<String> = first.into_iter().collect();
    if let Some(then) = then.filter(|v| !views.contains(v)) {
        views.push(then);
    }
    views
}

/// Whether a pick may act on `o`: published as confident (a calibrated detector trusted its
/// detection) and placed with a render agreement of at least `min_score`.
fn pickable(o: &ObjectPoseRecord, min_score: f64) -> bool {
    o.confident && o.score >= min_score
}

/// The objects of `object_id` in `estimate` (only `instance` when given) that are
/// [`pickable`], best first.
fn candidates(
    estimate: &RecentEstimate,
    object_id: ObjectId,
    instance: Option<u32>,
    min_score: f64,
) -> Vec<usize> {
    let objects = &estimate.record.objects;
    let mut found: Vec<usize> = (0..objects.len())
        .filter(|&i| {
            let o = &objects[i];
            o.object_id == object_id.0
                && instance.is_none_or(|k| o.instance == k)
                && pickable(o, min_score)
        })
        .collect();
    found.sort_by(|&a, &b| objects[b].score.total_cmp(&objects[a].score));
    found
}

/// The object of `object_id` in `estimate` nearest `at` in the surface plane, and how far.
fn nearest(estimate: &RecentEstimate, object_id: u32, at: &Vector3<f64>) -> Option<(usize, f64)> {
    estimate
        .record
        .objects
        .iter()
        .enumerate()
        .filter(|(_, o)| o.object_id == object_id)
        .map(|(i, o)| (i, planar(&Vector3::from(o.world.translation), at)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Distance between `a` and `b` in the world's horizontal plane, m.
fn planar(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a - b).xy().norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_on_the_surface_are_spots_and_others_are_refused() {
        let spot = point_spot(&[0.1, -0.2, 1.0], [0.5, 0.6]).unwrap();
        assert_eq!(spot.position, [0.1, -0.2]);
        assert_eq!(spot.yaw, Some(1.0));
        assert_eq!(point_spot(&[0.1, 0.2], [0.5, 0.6]).unwrap().yaw, None);
        let off = point_spot(&[0.3, 0.0], [0.5, 0.6]).unwrap_err();
        assert!(off.contains("off the surface"), "{off}");
        assert!(point_spot(&[0.1], [0.5, 0.6]).is_err());
        assert!(point_spot(&[0.1, f64::NAN], [0.5, 0.6]).is_err());
    }
}
