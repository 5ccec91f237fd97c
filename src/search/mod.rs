//! Scene-level search (the paper's Alg. 3–5): one pose per detected object such that the
//! scene, rendered, explains the observed depth, every object physically settled on the
//! surface and on the objects placed before it.
//!
//! | stage | entry point |
//! |---|---|
//! | what the search is given | [`problem::Observation`], [`problem::SearchObject`] |
//! | which objects interact, in which order | `dependency::dependency_trees` |
//! | one expansion (Alg. 4) | [`expand::expand`] |
//! | the render score | [`score::render_score`] |
//! | MCTS over one tree (Alg. 5) / the depth-first heuristic | `mcts::search_tree` / `heuristic::search_tree` |
//! | a local polish of each tree's best scene | [`polish::polish_scene`] |
//! | all of it for a scene | [`search_scene`] |
//!
//! Poses are `T_camera_model`; the physics runs in the gravity frame of
//! [`problem::Observation::world_from_camera`].

mod dependency;
pub mod expand;
mod heuristic;
mod mcts;
pub mod polish;
pub mod problem;
pub mod score;

use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use thiserror::Error;

use crate::physics::{PhysicsError, PhysicsOptions};
use crate::pose::icp::{IcpError, IcpOptions};
use crate::render::RenderError;
use dependency::{SegmentFootprint, dependency_trees};
use expand::{Placed, SearchContext, Workspace};
use problem::{Observation, SearchObject};
use score::{TreePixels, object_scores};

/// Which tree search runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchMethod {
    /// UCB Monte Carlo tree search (the paper's PHYSIM-MCTS).
    Mcts,
    /// Depth-first in LCP order (the paper's PHYSIM-Heuristic).
    Heuristic,
}

/// Options of the scene search.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchOptions {
    /// UCB exploration constant α. Rewards are fractions in [0, 1], so α is in units of that
    /// fraction: a child visited once gets a bonus of `α √(2 ln n)`. The paper's α = 5000 on
    /// a pixel count corresponds to `5000 / |P|` here, about 0.3–0.5 for its 10–15 k-pixel
    /// three-object trees. Default 0.4.
    pub exploration: f64,
    /// ε of the render score: depths closer than this agree, m. Default 5 mm (the paper's).
    pub depth_tolerance: f64,
    /// A rendered pixel does not agree where other detections observe it and the detection of
    /// the object rendered there does not (see [`score`]). Off is the paper's
    /// score, which credits an object placed over another object's pixels as much as that
    /// object. Default on.
    pub owned_pixels: bool,
    /// A segment point within this distance of a placed object's surface is explained by it
    /// and left out of the next object's ICP, m. Default 5 mm (the matcher's δ).
    pub explained_distance: f64,
    /// ICP of each expansion. Default: [`IcpOptions`] defaults with 15 iterations (the
    /// hypotheses are clustered candidates, already close). Its `trim_ratio` is an upper
    /// bound: each expansion trims to the hypothesis' overlap with the unexplained points
    /// (at least [`expand::MIN_TRIM_RATIO`]).
    pub icp: IcpOptions,
    /// Physics of the settle; `None` skips the settle (the `--physics off` ablation).
    pub physics: Option<PhysicsOptions>,
    /// The settle is a local correction: when it moves an object farther than this (m) or
    /// turns it more than `max_settle_turn`, the object lacked a support the search does not
    /// model (an undetected object, a bin wall) and fell; it keeps its ICP pose instead.
    /// Default 1.5 cm (ICP's correspondence reach: more is not a correction of the data).
    pub max_settle_shift: f64,
    /// See `max_settle_shift`, radians. Default 15°.
    pub max_settle_turn: f64,
    /// Each tree's best scene is polished ([`polish`]): quarter and half turns of each object,
    /// re-expanded, and shifts along the surface, kept where the render score rises. Its
    /// expansions come on top of `max_expansions`. Default on.
    pub polish: bool,
    /// Expansions per tree; `None` for no cap. Default 250 (the paper's).
    pub max_expansions: Option<usize>,
    /// Wall-clock budget of the whole scene search, every tree and its polish; `None` for
    /// none (default; a time budget makes the result depend on the machine). Each tree gets
    /// an equal share of what is left when it starts, [`TREE_SEARCH_SHARE`] of it for the
    /// search and the rest for its polish; a tree's search stops on time only once it has a
    /// complete scene, so that an anytime estimate always has one.
    pub time_budget: Option<Duration>,
    /// MCTS rollouts run in parallel per iteration (see `mcts`); part of what the result
    /// depends on. Default 2 (the machine's cores).
    pub batch: usize,
    /// Seed of the rollouts.
    pub seed: u64,
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions {
            exploration: 0.4,
            depth_tolerance: 0.005,
            owned_pixels: true,
            explained_distance: 0.005,
            icp: IcpOptions {
                max_iterations: 15,
                ..IcpOptions::default()
            },
            physics: Some(PhysicsOptions::default()),
            max_settle_shift: 0.015,
            max_settle_turn: 15f64.to_radians(),
            polish: true,
            max_expansions: Some(250),
            time_budget: None,
            batch: 2,
            seed: 0,
        }
    }
}

impl SearchOptions {
    fn validate(&self) -> Result<(), SearchError> {
        let bad = |what: &'static str, value: f64| Err(SearchError::Options { what, value });
        if !(self.exploration.is_finite() && self.exploration >= 0.0) {
            return bad("exploration", self.exploration);
        }
        if !(self.depth_tolerance.is_finite() && self.depth_tolerance > 0.0) {
            return bad("depth_tolerance", self.depth_tolerance);
        }
        if !(self.max_settle_shift.is_finite() && self.max_settle_shift >= 0.0) {
            return bad("max_settle_shift", self.max_settle_shift);
        }
        if !(self.max_settle_turn.is_finite() && self.max_settle_turn >= 0.0) {
            return bad("max_settle_turn", self.max_settle_turn);
        }
        if !(self.explained_distance.is_finite() && self.explained_distance >= 0.0) {
            return bad("explained_distance", self.explained_distance);
        }
        if self.batch == 0 {
            return bad("batch", 0.0);
        }
        if self.max_expansions.is_none() && self.time_budget.is_none() {
            return bad("budget (neither expansions nor time)", f64::INFINITY);
        }
        Ok(())
    }
}

/// Why a search could not run.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SearchError {
    /// An option is out of range.
    #[error("search option {what} = {value} is out of range")]
    Options {
        /// Which option.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// ICP refused its input.
    #[error(transparent)]
    Icp(#[from] IcpError),
    /// The settle refused its input.
    #[error(transparent)]
    Physics(#[from] PhysicsError),
    /// The renderer refused its input.
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// The outcome of one tree's search.
#[derive(Debug, Clone, PartialEq)]
pub struct TreeSearch {
    /// The tree's objects in placement order.
    pub order: Vec<usize>,
    /// The best complete scene (empty if none was completed).
    pub placed: Vec<Placed>,
    /// Its render score.
    pub reward: f64,
    /// Expansions performed.
    pub expansions: usize,
    /// Complete scenes scored by the search (not counting the polish's).
    pub iterations: usize,
    /// Moves the polish kept (0 without it).
    pub polish_moves: usize,
    /// Expansions of the polish, included in `expansions`.
    pub polish_expansions: usize,
    /// Wall-clock seconds of the polish, included in `seconds`.
    pub polish_seconds: f64,
    /// Best reward after each batch: `(expansions so far, best reward)`.
    pub anytime: Vec<(usize, f64)>,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// The time budget stopped the search or its polish before its expansion cap or its end.
    pub out_of_time: bool,
}

impl TreeSearch {
    fn empty(order: &[usize]) -> Self {
        TreeSearch {
            order: order.to_vec(),
            placed: Vec::new(),
            reward: 0.0,
            expansions: 0,
            iterations: 0,
            polish_moves: 0,
            polish_expansions: 0,
            polish_seconds: 0.0,
            anytime: Vec::new(),
            seconds: 0.0,
            out_of_time: false,
        }
    }

    fn budget_spent(&mut self, options: &SearchOptions, started: Instant) -> bool {
        if options.max_expansions.is_some_and(|m| self.expansions >= m) {
            return true;
        }
        let out_of_time = options
            .time_budget
            .is_some_and(|t| !self.placed.is_empty() && started.elapsed() >= t);
        self.out_of_time |= out_of_time;
        out_of_time
    }
}

/// One object's estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectEstimate {
    /// Index into the search's objects.
    pub object: usize,
    /// `T_camera_model`.
    pub pose: Isometry3<f64>,
    /// Agreement of the rendered and observed depth over the object's own pixels, [0, 1].
    pub score: f64,
}

/// The search's answer for a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneEstimate {
    /// One estimate per object that had hypotheses, in object order.
    pub estimates: Vec<ObjectEstimate>,
    /// Each dependency tree's search.
    pub trees: Vec<TreeSearch>,
}

impl SceneEstimate {
    /// Expansions over all trees.
    pub fn expansions(&self) -> usize {
        self.trees.iter().map(|t| t.expansions).sum()
    }
}

/// Alg. 5: splits the objects with hypotheses into dependency trees and searches each.
///
/// # Errors
/// Bad options, and expansion or scoring errors.
pub fn search_scene(
    observation: &Observation,
    objects: &[SearchObject<'_>],
    method: SearchMethod,
    options: &SearchOptions,
) -> Result<SceneEstimate, SearchError> {
    options.validate()?;
    let context = SearchContext {
        observation,
        objects,
        options,
    };
    let searchable: Vec<usize> = (0..objects.len())
        .filter(|&i| !objects[i].hypotheses.is_empty() && !objects[i].segment.is_empty())
        .collect();
    let footprints: Vec<SegmentFootprint> = searchable
        .iter()
        .map(|&i| {
            let o = &objects[i];
            let n = o.segment.len() as f64;
            SegmentFootprint {
                world_points: o
                    .segment
                    .iter()
                    .map(|p| observation.world_from_camera * p)
                    .collect(),
                camera_depth: o.segment.iter().map(|p| p.z).sum::<f64>() / n,
                roi: o.roi,
            }
        })
        .collect();
    let mut trees = Vec::new();
    let mut estimates = Vec::new();
    // The polish scores its trials on one workspace per rollout slot of the search.
    let mut workspaces: Vec<Workspace> = (0..options.batch)
        .map(|_| Workspace::new(&context))
        .collect();
    let started = Instant::now();
    let dependency = dependency_trees(&footprints);
    for (t, local) in dependency.trees.iter().enumerate() {
        let order: Vec<usize> = local.iter().map(|&k| searchable[k]).collect();
        let tree_started = Instant::now();
        let share = options.time_budget.map(|budget| {
            budget.saturating_sub(started.elapsed()) / (dependency.trees.len() - t) as u32
        });
        let tree_options = SearchOptions {
            time_budget: share.map(|s| s.mul_f64(TREE_SEARCH_SHARE)),
            ..options.clone()
        };
        let tree_context = SearchContext {
            options: &tree_options,
            ..context
        };
        let mut search = match method {
            SearchMethod::Mcts => mcts::search_tree(&tree_context, &order, t)?,
            SearchMethod::Heuristic => heuristic::search_tree(&tree_context, &order)?,
        };
        if !search.placed.is_empty() {
            let pixels = TreePixels::new(&context, &order);
            if options.polish {
                let deadline = share.map(|s| tree_started + s);
                polish_best_scene(&context, &mut workspaces, &pixels, &mut search, deadline)?;
            }
            let scores = object_scores(&context, &mut workspaces[0], &pixels, &search.placed)?;
            estimates.extend(
                search
                    .placed
                    .iter()
                    .zip(scores)
                    .map(|(p, score)| ObjectEstimate {
                        object: p.object,
                        pose: p.pose,
                        score,
                    }),
            );
        }
        trees.push(search);
    }
    estimates.sort_by_key(|e| e.object);
    Ok(SceneEstimate { estimates, trees })
}

/// Replaces `search`'s best scene by its polish, counting the polish's expansions and time.
fn polish_best_scene<'a>(
    context: &SearchContext<'a>,
    workspaces: &mut [Workspace<'a>],
    pixels: &TreePixels,
    search: &mut TreeSearch,
    deadline: Option<Instant>,
) -> Result<(), SearchError> {
    let started = Instant::now();
    let expansions = |w: &[Workspace<'a>]| w.iter().map(|w| w.expansions).sum::<usize>();
    let before = expansions(workspaces);
    let polished = polish::polish_scene(
        context,
        workspaces,
        pixels,
        &search.placed,
        search.reward,
        deadline,
    )?;
    search.out_of_time |= polished.out_of_time;
    search.placed = polished.placed;
    search.reward = polished.reward;
    search.polish_moves = polished.moves;
    search.polish_expansions = expansions(workspaces) - before;
    search.expansions += search.polish_expansions;
    search.polish_seconds = started.elapsed().as_secs_f64();
    search.seconds += search.polish_seconds;
    Ok(())
}

/// Share of a tree's time budget for its search; its polish may use the rest. The search
/// explores, the polish only refines its best scene, so the search comes first.
pub const TREE_SEARCH_SHARE: f64 = 0.6;

/// A seed for stream `stream` of `seed` (SplitMix64 finaliser): nearby inputs give unrelated
/// outputs, so per-tree and per-rollout generators do not overlap.
pub(crate) fn mix_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
