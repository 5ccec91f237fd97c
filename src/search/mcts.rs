//! Monte Carlo tree search over one dependency tree (the paper's Alg. 5 and its modules).
//!
//! A node at depth `d` holds the first `d` objects of the tree's placement order at refined
//! poses; its children are the hypotheses of object `d + 1`, expanded in LCP order (the
//! paper's `next_pose_hypothesis`). Each iteration selects the first node with an unexpanded
//! hypothesis on the UCB path from the root, expands that hypothesis (Alg. 4), completes the
//! scene by a random rollout (a random hypothesis for each remaining object, each expanded),
//! scores the rendering, and backs the reward up to the root. The best complete scene seen is
//! kept (anytime).
//!
//! Parallelism without losing determinism: an iteration selects `batch` expansions one after
//! the other — each selection adds a virtual visit along its path, so the next one is steered
//! elsewhere — runs their expansions and rollouts on rayon's threads, each with its own
//! workspace and a random generator seeded by the seed and the rollout's serial number, and
//! backs the rewards up in selection order. The result depends on the seed and `batch`, not
//! on the number of threads or their timing.

use std::time::Instant;

use nalgebra::Isometry3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::expand::{Placed, SearchContext, Workspace, expand};
use super::score::{TreePixels, render_score};
use super::{SearchError, TreeSearch, mix_seed};

const NONE: u32 = u32::MAX;

struct Node {
    parent: u32,
    /// Objects placed in this state.
    depth: usize,
    /// The pose of the object this node placed (unused at the root).
    pose: Isometry3<f64>,
    first_child: u32,
    next_sibling: u32,
    /// Next hypothesis index of object `depth + 1` to expand.
    next_hypothesis: usize,
    /// Expansions reserved by the current batch and not yet merged.
    pending: usize,
    visits: f64,
    total_reward: f64,
    /// Every scene below has been expanded: never selected again.
    exhausted: bool,
}

impl Node {
    fn new(parent: u32, depth: usize, pose: Isometry3<f64>) -> Self {
        Node {
            parent,
            depth,
            pose,
            first_child: NONE,
            next_sibling: NONE,
            next_hypothesis: 0,
            pending: 0,
            visits: 0.0,
            total_reward: 0.0,
            exhausted: false,
        }
    }
}

/// One selected expansion of a batch: expand hypothesis `hypothesis` of node `parent`.
#[derive(Clone, Copy)]
struct Job {
    parent: u32,
    hypothesis: usize,
    serial: u64,
}

/// What a job brings back.
struct JobResult {
    child_pose: Isometry3<f64>,
    reward: f64,
}

/// A batch slot: a workspace and its buffers.
struct Slot<'a> {
    workspace: Workspace<'a>,
    placed: Vec<Placed>,
    result: Option<Result<JobResult, SearchError>>,
}

struct Tree<'o> {
    nodes: Vec<Node>,
    order: &'o [usize],
    hypotheses: Vec<usize>,
    exploration: f64,
}

impl Tree<'_> {
    fn children(&self, node: u32) -> impl Iterator<Item = u32> + '_ {
        let mut c = self.nodes[node as usize].first_child;
        std::iter::from_fn(move || {
            (c != NONE).then(|| {
                let this = c;
                c = self.nodes[c as usize].next_sibling;
                this
            })
        })
    }

    /// The next expansion on the UCB path, reserved; `None` when the tree is exhausted or
    /// every open branch waits on an expansion of this batch.
    fn select(&mut self, serial: u64) -> Option<Job> {
        let mut s = 0u32;
        loop {
            let node = &self.nodes[s as usize];
            if node.exhausted {
                return None;
            }
            if node.next_hypothesis < self.hypotheses[node.depth] {
                let hypothesis = node.next_hypothesis;
                let node = &mut self.nodes[s as usize];
                node.next_hypothesis += 1;
                node.pending += 1;
                self.add_virtual_visit(s);
                return Some(Job {
                    parent: s,
                    hypothesis,
                    serial,
                });
            }
            match self.best_child(s) {
                Some(c) => s = c,
                None if self.nodes[s as usize].pending > 0 => return None,
                None => {
                    self.mark_exhausted(s);
                    s = 0;
                }
            }
        }
    }

    fn best_child(&self, s: u32) -> Option<u32> {
        let ln_n = self.nodes[s as usize].visits.max(1.0).ln();
        self.children(s)
            .filter(|&c| !self.nodes[c as usize].exhausted)
            .map(|c| {
                let n = &self.nodes[c as usize];
                let ucb =
                    n.total_reward / n.visits + self.exploration * (2.0 * ln_n / n.visits).sqrt();
                (c, ucb)
            })
            .fold(None, |best: Option<(u32, f64)>, (c, u)| match best {
                Some((_, b)) if b >= u => best,
                _ => Some((c, u)),
            })
            .map(|(c, _)| c)
    }

    fn add_virtual_visit(&mut self, mut s: u32) {
        while s != NONE {
            self.nodes[s as usize].visits += 1.0;
            s = self.nodes[s as usize].parent;
        }
    }

    /// Marks `s` exhausted if nothing below it is left to expand, and so on up the path.
    fn mark_exhausted(&mut self, mut s: u32) {
        while s != NONE {
            let n = &self.nodes[s as usize];
            let open = n.depth < self.order.len() && n.next_hypothesis < self.hypotheses[n.depth]
                || n.pending > 0
                || self.children(s).any(|c| !self.nodes[c as usize].exhausted);
            if open {
                return;
            }
            self.nodes[s as usize].exhausted = true;
            s = self.nodes[s as usize].parent;
        }
    }

    /// Adds the expanded child of `job` and backs its reward up (the visit was added at
    /// selection).
    fn merge(&mut self, job: Job, result: &JobResult) {
        let parent = job.parent;
        let depth = self.nodes[parent as usize].depth + 1;
        let id = self.nodes.len() as u32;
        let mut child = Node::new(parent, depth, result.child_pose);
        child.visits = 1.0;
        child.total_reward = result.reward;
        child.next_sibling = self.nodes[parent as usize].first_child;
        self.nodes.push(child);
        self.nodes[parent as usize].first_child = id;
        self.nodes[parent as usize].pending -= 1;
        let mut s = parent;
        while s != NONE {
            self.nodes[s as usize].total_reward += result.reward;
            s = self.nodes[s as usize].parent;
        }
        self.mark_exhausted(id);
    }

    /// The placed objects of node `s`, root first, into `out`.
    fn path(&self, mut s: u32, out: &mut Vec<Placed>) {
        out.clear();
        while s != 0 {
            let n = &self.nodes[s as usize];
            out.push(Placed {
                object: self.order[n.depth - 1],
                pose: n.pose,
            });
            s = n.parent;
        }
        out.reverse();
    }
}

/// Runs MCTS over the objects `order` (a dependency tree in placement order).
///
/// # Errors
/// Expansion and scoring errors.
pub fn search_tree<'a>(
    context: &SearchContext<'a>,
    order: &[usize],
    tree_index: usize,
) -> Result<TreeSearch, SearchError> {
    let options = context.options;
    let started = Instant::now();
    let pixels = TreePixels::new(context, order);
    let mut tree = Tree {
        nodes: vec![Node::new(NONE, 0, Isometry3::identity())],
        order,
        hypotheses: order
            .iter()
            .map(|&i| context.objects[i].hypotheses.len())
            .collect(),
        exploration: options.exploration,
    };
    let mut slots: Vec<Slot<'a>> = (0..options.batch)
        .map(|_| Slot {
            workspace: Workspace::new(context),
            placed: Vec::with_capacity(order.len()),
            result: None,
        })
        .collect();
    let mut outcome = TreeSearch::empty(order);
    let mut serial = 0u64;
    let mut jobs: Vec<Job> = Vec::with_capacity(options.batch);
    while !outcome.budget_spent(options, started) {
        jobs.clear();
        while jobs.len() < options.batch {
            let Some(job) = tree.select(serial) else {
                break;
            };
            serial += 1;
            jobs.push(job);
        }
        if jobs.is_empty() {
            break;
        }
        for (slot, job) in slots.iter_mut().zip(&jobs) {
            tree.path(job.parent, &mut slot.placed);
        }
        let seed = mix_seed(options.seed, tree_index as u64);
        slots[..jobs.len()]
            .par_iter_mut()
            .zip(jobs.par_iter())
            .for_each(|(slot, job)| {
                slot.result = Some(rollout(context, &tree, &pixels, slot, *job, seed));
            });
        for (slot, job) in slots.iter_mut().zip(&jobs) {
            let result = slot.result.take().expect("every job ran")?;
            tree.merge(*job, &result);
            outcome.iterations += 1;
            if result.reward > outcome.reward {
                outcome.reward = result.reward;
                outcome.placed.clone_from(&slot.placed);
            }
        }
        outcome.expansions = slots.iter().map(|s| s.workspace.expansions).sum();
        outcome.anytime.push((outcome.expansions, outcome.reward));
    }
    outcome.seconds = started.elapsed().as_secs_f64();
    Ok(outcome)
}

/// Expands `job` and completes the scene with random hypotheses; leaves the complete scene in
/// `slot.placed`.
fn rollout<'a>(
    context: &SearchContext<'a>,
    tree: &Tree<'_>,
    pixels: &TreePixels,
    slot: &mut Slot<'a>,
    job: Job,
    seed: u64,
) -> Result<JobResult, SearchError> {
    let order = tree.order;
    let depth = slot.placed.len();
    let object = order[depth];
    let hypothesis = context.objects[object].hypotheses[job.hypothesis].0;
    let pose = expand(
        context,
        &mut slot.workspace,
        &slot.placed,
        object,
        &hypothesis,
    )?;
    slot.placed.push(Placed { object, pose });
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(seed, job.serial));
    for &next in &order[depth + 1..] {
        let hypotheses = &context.objects[next].hypotheses;
        let h = hypotheses[rng.random_range(0..hypotheses.len())].0;
        let p = expand(context, &mut slot.workspace, &slot.placed, next, &h)?;
        slot.placed.push(Placed {
            object: next,
            pose: p,
        });
    }
    let reward = render_score(context, &mut slot.workspace, pixels, &slot.placed)?;
    Ok(JobResult {
        child_pose: pose,
        reward,
    })
}
