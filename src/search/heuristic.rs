//! The paper's comparison search, "PHYSIM-Heuristic (depth + LCP)": depth-first over the same
//! tree as the MCTS, each object's hypotheses tried in LCP order, every expansion the same
//! Alg. 4 step, every complete scene scored, the best one kept, until the expansion budget is
//! spent. It commits to the first object's best-LCP hypothesis for as long as the deeper
//! levels take to enumerate, which is why it falls behind on three-object dependencies.

use std::time::Instant;

use super::expand::{Placed, SearchContext, Workspace, expand};
use super::score::{TreePixels, render_score};
use super::{SearchError, TreeSearch};

/// Runs the depth-first search over the objects `order` (placement order).
///
/// # Errors
/// Expansion and scoring errors.
pub fn search_tree(
    context: &SearchContext<'_>,
    order: &[usize],
) -> Result<TreeSearch, SearchError> {
    let options = context.options;
    let started = Instant::now();
    let pixels = TreePixels::new(context, order);
    let mut workspace = Workspace::new(context);
    let mut outcome = TreeSearch::empty(order);
    let mut next_hypothesis = vec![0usize; order.len()];
    let mut placed: Vec<Placed> = Vec::with_capacity(order.len());
    loop {
        let depth = placed.len();
        if depth == order.len() {
            let reward = render_score(context, &mut workspace, &pixels, &placed)?;
            outcome.iterations += 1;
            if reward > outcome.reward {
                outcome.reward = reward;
                outcome.placed.clone_from(&placed);
            }
            outcome.expansions = workspace.expansions;
            outcome.anytime.push((outcome.expansions, outcome.reward));
            placed.pop();
            continue;
        }
        if outcome.budget_spent(options, started) {
            break;
        }
        let object = order[depth];
        let hypotheses = &context.objects[object].hypotheses;
        if next_hypothesis[depth] == hypotheses.len() {
            if depth == 0 {
                break;
            }
            next_hypothesis[depth] = 0;
            placed.pop();
            continue;
        }
        let hypothesis = hypotheses[next_hypothesis[depth]].0;
        next_hypothesis[depth] += 1;
        let pose = expand(context, &mut workspace, &placed, object, &hypothesis)?;
        outcome.expansions = workspace.expansions;
        placed.push(Placed { object, pose });
    }
    outcome.seconds = started.elapsed().as_secs_f64();
    Ok(outcome)
}
