//! Running the bases: the per-run context every base reads ([`RunContext`]), one base from its
//! draw to its verified candidates (LCP of each distinct fit, one per pose cell), and the
//! merge of the outcomes in base order that makes a run independent of the thread count.

use std::collections::HashSet;
use std::sync::Mutex;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::bases::{Sample, draw_base};
use super::{Candidate, PairTable, StopReason, Super4pcsOptions};
use crate::pose::invariant_grid::InvariantGrid;
use crate::pose::lcp::lcp_count;
use crate::pose::model::ModelIndex;

/// Bases matched at once, in parallel. Their outcomes are merged in base order and each base
/// draws from its own random stream, so a run's candidates do not depend on the thread count;
/// a batch is the most a converged or capped run computes in vain.
pub(super) const BASE_BATCH: usize = 8;

/// The candidates and counters of the bases merged so far, in base order.
#[derive(Default)]
pub(super) struct Merged {
    pub(super) candidates: Vec<Candidate>,
    pub(super) bases_tried: usize,
    pub(super) bases_rejected: usize,
    pub(super) sets: usize,
    pub(super) duplicates: usize,
    pub(super) verified: usize,
    best_lcp: f64,
    /// The base (1-based) after which the best LCP last rose by `EarlyStop::min_gain`.
    progress_at: usize,
}

impl Merged {
    /// Matches bases `0..bases` in batches until a cap, the budget or convergence stops it.
    pub(super) fn run(&mut self, context: &RunContext<'_>, bases: usize) -> StopReason {
        let pool = Mutex::new(Vec::new());
        let mut next = 0;
        while next < bases {
            if context.deadline.is_some_and(|d| Instant::now() >= d) {
                return StopReason::TimeBudget;
            }
            let batch = next..(next + BASE_BATCH).min(bases);
            next = batch.end;
            let outcomes: Vec<BaseOutcome> = batch
                .into_par_iter()
                .map(|b| {
                    let mut scratch = pool
                        .lock()
                        .ok()
                        .and_then(|mut p| p.pop())
                        .unwrap_or_else(|| Scratch::new(context));
                    let outcome = context.try_base(b, &mut scratch);
                    if let Ok(mut p) = pool.lock() {
                        p.push(scratch);
                    }
                    outcome
                })
                .collect();
            for outcome in outcomes {
                if let Some(stop) = self.merge(outcome, context.options) {
                    return stop;
                }
            }
        }
        if self.candidates.len() >= context.options.max_candidates {
            StopReason::MaxCandidates
        } else {
            StopReason::MaxBases
        }
    }

    /// Adds one base's outcome; `Some` when the run must stop after it.
    fn merge(&mut self, outcome: BaseOutcome, options: &Super4pcsOptions) -> Option<StopReason> {
        self.bases_tried += 1;
        self.bases_rejected += usize::from(outcome.rejected);
        self.sets += outcome.sets;
        self.duplicates += outcome.duplicates;
        self.verified += outcome.verified;
        let room = options.max_candidates - self.candidates.len();
        let capped = outcome.candidates.len() >= room;
        for c in outcome.candidates.into_iter().take(room) {
            if c.lcp >= self.best_lcp + options.early_stop.map_or(0.0, |e| e.min_gain) {
                self.progress_at = self.bases_tried;
            }
            self.best_lcp = self.best_lcp.max(c.lcp);
            self.candidates.push(c);
        }
        if outcome.timed_out {
            return Some(StopReason::TimeBudget);
        }
        if capped {
            return Some(StopReason::MaxCandidates);
        }
        options
            .early_stop
            .filter(|e| e.converged(self.bases_tried, self.progress_at))
            .map(|_| StopReason::Converged)
    }
}

/// Quaternion-component cell of [`pose_key`]: 0.04, about 4.6° of rotation.
const ROTATION_CELL: f64 = 0.04;

/// Cell of a pose in a grid of `cell` metres in translation and [`ROTATION_CELL`] per
/// quaternion component. One base's congruent sets in the same cell are near-duplicates — the
/// base points matched to neighbouring model samples, all within the ε tolerance — and only
/// the best-fitting one is verified (a good base otherwise yields ~2000 such poses, measured).
fn pose_key(pose: &Isometry3<f64>, cell: f64) -> [i64; 7] {
    let t = pose.translation.vector / cell;
    let q = pose.rotation.coords;
    let q = if q.w < 0.0 { -q } else { q };
    let r = q / ROTATION_CELL;
    [t.x, t.y, t.z, r.x, r.y, r.z, r.w].map(|v| v.round() as i64)
}

/// What every base of one matching run reads.
pub(super) struct RunContext<'a> {
    model: &'a ModelIndex,
    pub(super) table: &'a PairTable,
    pub(super) sample: &'a Sample,
    pub(super) options: &'a Super4pcsOptions,
    pub(super) eps: f64,
    max_base_diameter: f64,
    min_count: usize,
    deadline: Option<Instant>,
}

/// One worker's buffers, reused from base to base.
pub(super) struct Scratch {
    pub(super) grid: InvariantGrid,
    first: Vec<(u32, u32)>,
    second: Vec<(u32, u32)>,
    pub(super) e1: Vec<Point3<f64>>,
    pub(super) dir1: Vec<Vector3<f64>>,
    pub(super) hits: Vec<usize>,
    pub(super) fits: Vec<(f64, Isometry3<f64>)>,
    seen: HashSet<[i64; 7]>,
}

impl Scratch {
    fn new(context: &RunContext<'_>) -> Self {
        Scratch {
            grid: InvariantGrid::new(context.table.lo, context.table.hi, context.eps),
            first: Vec::new(),
            second: Vec::new(),
            e1: Vec::new(),
            dir1: Vec::new(),
            hits: Vec::new(),
            fits: Vec::new(),
            seen: HashSet::new(),
        }
    }
}

/// What one base gave.
#[derive(Default)]
pub(super) struct BaseOutcome {
    /// No valid base was drawn.
    rejected: bool,
    pub(super) sets: usize,
    duplicates: usize,
    verified: usize,
    /// Verified candidates, best-fitting first.
    candidates: Vec<Candidate>,
    /// The budget ran out in the middle of the base.
    pub(super) timed_out: bool,
}

impl<'a> RunContext<'a> {
    pub(super) fn new(
        model: &'a ModelIndex,
        table: &'a PairTable,
        sample: &'a Sample,
        options: &'a Super4pcsOptions,
        deadline: Option<Instant>,
    ) -> Self {
        RunContext {
            model,
            table,
            sample,
            options,
            eps: options.epsilon(),
            max_base_diameter: options.base_diameter_fraction * model.diameter(),
            min_count: (options.min_lcp * sample.points.len() as f64).ceil() as usize,
            deadline,
        }
    }

    pub(super) fn timed_out(&self) -> bool {
        self.deadline.is_some_and(|t| Instant::now() >= t)
    }

    /// Draws base number `b` from its own random stream and matches it.
    fn try_base(&self, b: usize, scratch: &mut Scratch) -> BaseOutcome {
        let mut rng = ChaCha8Rng::seed_from_u64(self.options.seed);
        rng.set_stream(b as u64);
        let Some(base) = draw_base(
            self.sample,
            self.max_base_diameter,
            self.eps,
            self.options,
            &mut rng,
        ) else {
            return BaseOutcome {
                rejected: true,
                ..BaseOutcome::default()
            };
        };
        let mut outcome = BaseOutcome::default();
        let [i0, i1, i2, i3] = base.idx;
        let mut first = std::mem::take(&mut scratch.first);
        let mut second = std::mem::take(&mut scratch.second);
        self.collect_pairs(i0, i1, &mut first);
        self.collect_pairs(i2, i3, &mut second);
        // The table is in length order, which is nearly spatial order; shuffled, a fit queue
        // cut short by FIT_QUEUE_FACTOR samples the base's sets evenly.
        for k in (1..second.len()).rev() {
            second.swap(k, rng.random_range(0..=k));
        }
        if !first.is_empty() && !second.is_empty() {
            self.match_sets(&base, &first, &second, scratch, &mut outcome);
            if !outcome.timed_out {
                self.verify_fits(scratch, &mut outcome);
            }
        }
        scratch.first = first;
        scratch.second = second;
        outcome
    }

    /// Verifies the base's queued fits, best fit first, one per pose cell (see [`pose_key`]).
    fn verify_fits(&self, scratch: &mut Scratch, outcome: &mut BaseOutcome) {
        let Scratch { fits, seen, .. } = scratch;
        // Stable: equal residuals keep discovery order, so runs are reproducible.
        fits.sort_by(|a, b| a.0.total_cmp(&b.0));
        seen.clear();
        for (n, (_, pose)) in fits.iter().enumerate() {
            if outcome.verified >= self.options.max_verified_per_base {
                break;
            }
            if n % 16 == 15 && self.timed_out() {
                outcome.timed_out = true;
                break;
            }
            if !seen.insert(pose_key(pose, self.eps)) {
                outcome.duplicates += 1;
                continue;
            }
            outcome.verified += 1;
            if let Some(count) = lcp_count(
                self.model,
                &self.sample.points,
                pose,
                self.options.delta,
                self.min_count,
            ) {
                outcome.candidates.push(Candidate {
                    pose: *pose,
                    lcp: count as f64 / self.sample.points.len() as f64,
                });
            }
        }
    }
}
