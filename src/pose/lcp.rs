//! LCP (Largest Common Pointset) scoring: the fraction of segment points that a posed model
//! explains within δ. Super4PCS verifies every candidate with it, and the scene search reuses
//! it to score hypotheses.
//!
//! The model's index (its closest-point grid, exact within δ) is in the model frame and is built
//! once per object; each segment point is moved into the model frame by the inverse pose
//! instead of moving the model, so scoring a pose never rebuilds anything and does not
//! allocate. The grid answers in a cell lookup and a scan of a handful of points, where the
//! k-d tree it replaced here descended a tree: the k-d tree queries were 47 % of a whole
//! `estimate --method mcts` on `pybullet_val` (perf, 2026-12-24).

use nalgebra::{Isometry3, Point3};

use super::model::ModelIndex;

/// Fraction in `[0, 1]` of `segment_points` (camera frame) that have a model point within
/// `delta` once the model is placed at `pose` (`T_camera_model`). An empty segment scores 0;
/// a non-finite or negative `delta` scores 0 (no point can be within it).
pub fn lcp(
    model: &ModelIndex,
    segment_points: &[Point3<f64>],
    pose: &Isometry3<f64>,
    delta: f64,
) -> f64 {
    if segment_points.is_empty() {
        return 0.0;
    }
    lcp_count(model, segment_points, pose, delta, 0)
        .map_or(0.0, |c| c as f64 / segment_points.len() as f64)
}

/// Number of `segment_points` within `delta` of the posed model, or `None` as soon as fewer
/// than `min_count` can still be reached. The early exit is exact: a `Some` count is the full
/// count, and `None` proves the count is below `min_count`.
pub(crate) fn lcp_count(
    model: &ModelIndex,
    segment_points: &[Point3<f64>],
    pose: &Isometry3<f64>,
    delta: f64,
    min_count: usize,
) -> Option<usize> {
    if !(delta.is_finite() && delta >= 0.0) {
        return (min_count == 0).then_some(0);
    }
    let inverse = pose.inverse();
    let n = segment_points.len();
    // Misses allowed before `min_count` becomes unreachable.
    let max_misses = n.saturating_sub(min_count);
    let mut hits = 0;
    let mut misses = 0;
    for p in segment_points {
        let q = inverse * p;
        if model.any_within(&q, delta) {
            hits += 1;
        } else {
            misses += 1;
            if misses > max_misses {
                return None;
            }
        }
    }
    Some(hits)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn lcp_counts_points_within_delta() {
        let points: Vec<Point3<f64>> = (0..100)
            .map(|i| Point3::new(i as f64 * 0.001, 0.0, 0.0))
            .collect();
        let normals = vec![Vector3::z(); points.len()];
        let cloud = crate::pose::cloud::PointCloud::with_normals(points.clone(), normals).unwrap();
        let model = ModelIndex::new(&cloud).unwrap();
        let pose = Isometry3::new(Vector3::new(0.0, 0.0, 0.6), Vector3::new(0.0, 0.3, 0.0));
        let mut seg: Vec<Point3<f64>> = points.iter().take(30).map(|p| pose * p).collect();
        seg.extend((0..10).map(|i| Point3::new(1.0, i as f64, 0.0)));
        assert!((lcp(&model, &seg, &pose, 0.002) - 0.75).abs() < 1e-12);
        assert_eq!(lcp_count(&model, &seg, &pose, 0.002, 31), None);
        assert_eq!(lcp_count(&model, &seg, &pose, 0.002, 30), Some(30));
        assert_eq!(lcp(&model, &[], &pose, 0.002), 0.0);
        assert_eq!(lcp(&model, &seg, &pose, f64::NAN), 0.0);
    }
}
