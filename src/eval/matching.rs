//! One-to-one matching of estimates to ground-truth instances of the same object in one
//! image, as the BOP toolkit does it: estimates in order of descending score, each taking the
//! still unmatched instance it is closest to. A confident estimate therefore keeps its
//! instance even if a weaker one would fit it better; instances left over are missed, and
//! estimates left over are false positives.

/// The outcome of [`match_one_to_one`]; indices into the slices it was given.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Matching {
    /// `(estimate, instance)` pairs, in the order they were made (descending score).
    pub pairs: Vec<(usize, usize)>,
    /// Instances no estimate took, ascending.
    pub missed: Vec<usize>,
    /// Estimates left without an instance, ascending.
    pub false_positives: Vec<usize>,
}

/// Matches `scores.len()` estimates to `instances` ground-truth instances, all of one object.
/// `cost(e, g)` is how far estimate `e` is from instance `g` (the ADD-S error, say); ties in
/// score go to the earlier estimate, ties in cost to the lower instance, and a NaN cost never
/// wins, so the result is the same on every run.
pub fn match_one_to_one(
    scores: &[f64],
    instances: usize,
    mut cost: impl FnMut(usize, usize) -> f64,
) -> Matching {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let mut taken = vec![false; instances];
    let mut matching = Matching::default();
    for e in order {
        let mut best: Option<(usize, f64)> = None;
        for g in (0..instances).filter(|&g| !taken[g]) {
            let c = cost(e, g);
            if best.is_none_or(|(_, b)| c < b || (b.is_nan() && !c.is_nan())) {
                best = Some((g, c));
            }
        }
        match best {
            Some((g, _)) => {
                taken[g] = true;
                matching.pairs.push((e, g));
            }
            None => matching.false_positives.push(e),
        }
    }
    matching.false_positives.sort_unstable();
    matching.missed = (0..instances).filter(|&g| !taken[g]).collect();
    matching
}

/// Matches every instance to the estimate closest to it, whatever its score, an estimate
/// serving as many instances as it is closest to: the best any choice among the estimates
/// could score. Given all of a method's candidates (`estimate --hypotheses`), it says whether
/// a good pose was among them at all, that is, whether the candidates or the choice limit
/// the accuracy. Estimates no instance takes are alternatives, not false positives; an
/// instance is missed only when there is no estimate. Ties go to the earlier estimate and a
/// NaN cost never wins, as in [`match_one_to_one`].
pub fn match_closest(
    estimates: usize,
    instances: usize,
    mut cost: impl FnMut(usize, usize) -> f64,
) -> Matching {
    let mut matching = Matching::default();
    for g in 0..instances {
        let mut best: Option<(usize, f64)> = None;
        for e in 0..estimates {
            let c = cost(e, g);
            if best.is_none_or(|(_, b)| c < b || (b.is_nan() && !c.is_nan())) {
                best = Some((e, c));
            }
        }
        match best {
            Some((e, _)) => matching.pairs.push((e, g)),
            None => matching.missed.push(g),
        }
    }
    matching
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_estimate_takes_its_nearest_free_instance_in_score_order() {
        // Instances at x = 0 and x = 1; estimates at 0.9 (score 0.5) and 0.6 (score 0.9).
        let at = [0.9f64, 0.6];
        let inst = [0.0, 1.0];
        let cost = |e: usize, g: usize| (at[e] - inst[g]).abs();
        let m = match_one_to_one(&[0.5, 0.9], 2, cost);
        // The confident one (0.6) takes x = 1 first; the other gets what is left.
        assert_eq!(m.pairs, vec![(1, 1), (0, 0)]);
        assert!(m.missed.is_empty() && m.false_positives.is_empty());
    }

    #[test]
    fn swapped_estimates_find_their_own_instances() {
        let inst = [0.0, 5.0];
        let at = [5.0f64, 0.0];
        let m = match_one_to_one(&[0.9, 0.8], 2, |e, g| (at[e] - inst[g]).abs());
        assert_eq!(m.pairs, vec![(0, 1), (1, 0)]);
    }

    #[test]
    fn leftovers_are_missed_or_false_positives() {
        let m = match_one_to_one(&[0.2, 0.7, 0.4], 1, |e, _| e as f64);
        assert_eq!(m.pairs, vec![(1, 0)]);
        assert_eq!(m.false_positives, vec![0, 2]);
        let m = match_one_to_one(&[], 3, |_, _| 0.0);
        assert_eq!(m.missed, vec![0, 1, 2]);
        assert!(m.pairs.is_empty());
    }

    #[test]
    fn nan_costs_and_scores_do_not_break_the_order() {
        let m = match_one_to_one(&[f64::NAN, 0.5], 2, |e, g| {
            if g == 0 { f64::NAN } else { e as f64 }
        });
        // Every estimate still gets an instance; a real cost beats NaN.
        assert_eq!(m.pairs.len(), 2);
        assert!(m.pairs.iter().any(|&(_, g)| g == 1));
    }

    #[test]
    fn closest_matching_ignores_scores_and_shares_estimates() {
        let at = [0.1f64, 0.9, 3.0];
        let inst = [0.0, 0.2, 1.0];
        let m = match_closest(3, 3, |e, g| (at[e] - inst[g]).abs());
        // 0.1 serves both instances near it; 3.0 is nobody's and is not a false positive.
        assert_eq!(m.pairs, vec![(0, 0), (0, 1), (1, 2)]);
        assert!(m.missed.is_empty() && m.false_positives.is_empty());
        let m = match_closest(0, 2, |_, _| 0.0);
        assert_eq!(m.missed, vec![0, 1]);
    }
}
