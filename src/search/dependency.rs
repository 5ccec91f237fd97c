//! The dependency graph of the detected objects, from their segments alone (the paper's
//! `get_dependency`, Sec. "Search"): which object must be placed before which, and which
//! groups do not interact at all and can be searched as separate trees.
//!
//! The paper's two rules, an edge `i → j` meaning "place `i` before `j`":
//! 1. the x-y projections of the segments in the world frame overlap and `j`'s centroid is
//!    higher (`j` may rest on `i`);
//! 2. the detection boxes overlap and `j`'s centroid is farther from the camera (`j` may be
//!    occluded by `i`, whose points must be explained first).
//!
//! Seen from above, a stack satisfies both rules in opposite directions (the upper object is
//! nearer the camera), so rule 2 is applied only to pairs that rule 1 leaves unordered: support
//! decides where there is support, occlusion elsewhere. The placement order is a topological
//! order; should the edges still form a cycle, the lowest remaining object goes next.

use std::collections::HashSet;

use nalgebra::Point3;

use crate::render::Roi;

/// Side of the x-y cells the world-frame projections are compared on, m. 1 cm: a segment's
/// points are a few millimetres apart, so a cell is covered wherever the object is.
pub const OVERLAP_CELL: f64 = 0.01;

/// Cells two projections must share to overlap: two, so that a single stray point (a depth
/// edge, a speck of another object inside a box) does not make objects depend on each other.
pub const MIN_SHARED_CELLS: usize = 2;

/// What the graph is built from, per detected object.
#[derive(Debug, Clone)]
pub struct SegmentFootprint {
    /// Segment points in the world (gravity) frame.
    pub world_points: Vec<Point3<f64>>,
    /// Segment centroid's distance along the camera's optical axis, m.
    pub camera_depth: f64,
    /// Detection box.
    pub roi: Roi,
}

/// Edges and the independent trees they split the objects into.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DependencyTrees {
    /// `(i, j)`: place `i` before `j`.
    pub edges: Vec<(usize, usize)>,
    /// Connected groups, each in placement order; groups ordered by their first object.
    pub trees: Vec<Vec<usize>>,
}

/// Builds the graph and its trees. Objects without points get no support edges.
pub fn dependency_trees(objects: &[SegmentFootprint]) -> DependencyTrees {
    let cells: Vec<HashSet<(i64, i64)>> = objects
        .iter()
        .map(|o| {
            o.world_points
                .iter()
                .map(|p| {
                    (
                        (p.x / OVERLAP_CELL).floor() as i64,
                        (p.y / OVERLAP_CELL).floor() as i64,
                    )
                })
                .collect()
        })
        .collect();
    let height: Vec<f64> = objects
        .iter()
        .map(|o| {
            let n = o.world_points.len().max(1) as f64;
            o.world_points.iter().map(|p| p.z).sum::<f64>() / n
        })
        .collect();
    let mut edges = Vec::new();
    for i in 0..objects.len() {
        for j in (i + 1)..objects.len() {
            let shared = cells[i].intersection(&cells[j]).count();
            let edge = if shared >= MIN_SHARED_CELLS {
                Some(if height[i] <= height[j] {
                    (i, j)
                } else {
                    (j, i)
                })
            } else if boxes_overlap(&objects[i].roi, &objects[j].roi) {
                let (di, dj) = (objects[i].camera_depth, objects[j].camera_depth);
                Some(if di <= dj { (i, j) } else { (j, i) })
            } else {
                None
            };
            edges.extend(edge);
        }
    }
    let trees = components(objects.len(), &edges)
        .into_iter()
        .map(|members| placement_order(&members, &edges, &height))
        .collect();
    DependencyTrees { edges, trees }
}

fn boxes_overlap(a: &Roi, b: &Roi) -> bool {
    a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1
}

/// Connected components of the undirected graph, each sorted, ordered by smallest member.
fn components(n: usize, edges: &[(usize, usize)]) -> Vec<Vec<usize>> {
    let mut label: Vec<usize> = (0..n).collect();
    fn root(label: &mut [usize], mut i: usize) -> usize {
        while label[i] != i {
            label[i] = label[label[i]];
            i = label[i];
        }
        i
    }
    for &(a, b) in edges {
        let (ra, rb) = (root(&mut label, a), root(&mut label, b));
        label[ra.max(rb)] = ra.min(rb);
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut group_of_root = vec![usize::MAX; n];
    for i in 0..n {
        let r = root(&mut label, i);
        if group_of_root[r] == usize::MAX {
            group_of_root[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[group_of_root[r]].push(i);
    }
    groups
}

/// Kahn's topological order of `members`; among the objects free to go next the lowest goes
/// first, and a cycle is broken by taking the lowest remaining object.
fn placement_order(members: &[usize], edges: &[(usize, usize)], height: &[f64]) -> Vec<usize> {
    let mut remaining: Vec<usize> = members.to_vec();
    let mut order = Vec::with_capacity(members.len());
    while !remaining.is_empty() {
        let blocked = |j: usize| {
            edges
                .iter()
                .any(|&(a, b)| b == j && a != j && remaining.contains(&a))
        };
        let lowest = |candidates: &mut dyn Iterator<Item = usize>| {
            candidates.min_by(|&a, &b| height[a].total_cmp(&height[b]).then(a.cmp(&b)))
        };
        let next = lowest(&mut remaining.iter().copied().filter(|&j| !blocked(j)))
            .or_else(|| lowest(&mut remaining.iter().copied()))
            .expect("remaining is not empty");
        remaining.retain(|&j| j != next);
        order.push(next);
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat square of points centred at (x, y) at height z, `half` wide.
    fn patch(x: f64, y: f64, z: f64, half: f64) -> Vec<Point3<f64>> {
        let n = 10;
        let mut v = Vec::new();
        for a in 0..=n {
            for b in 0..=n {
                let (u, w) = (
                    a as f64 / n as f64 * 2.0 - 1.0,
                    b as f64 / n as f64 * 2.0 - 1.0,
                );
                v.push(Point3::new(x + u * half, y + w * half, z));
            }
        }
        v
    }

    fn footprint(points: Vec<Point3<f64>>, camera_depth: f64, roi: [u32; 4]) -> SegmentFootprint {
        let [x0, y0, x1, y1] = roi;
        SegmentFootprint {
            world_points: points,
            camera_depth,
            roi: Roi { x0, y0, x1, y1 },
        }
    }

    #[test]
    fn a_stack_is_one_tree_bottom_first_and_a_loner_is_its_own() {
        // Object 0 sits on object 2; object 1 stands apart. Seen from above, the upper
        // object is nearer the camera and the boxes overlap: support must still win.
        let objects = [
            footprint(patch(0.0, 0.0, 0.08, 0.03), 0.52, [100, 100, 160, 160]),
            footprint(patch(0.3, 0.0, 0.04, 0.03), 0.56, [400, 100, 460, 160]),
            footprint(patch(0.0, 0.01, 0.04, 0.05), 0.56, [90, 90, 170, 170]),
        ];
        let graph = dependency_trees(&objects);
        assert_eq!(graph.edges, vec![(2, 0)]);
        assert_eq!(graph.trees, vec![vec![2, 0], vec![1]]);
    }

    #[test]
    fn occlusion_orders_objects_that_do_not_touch_nearer_first() {
        // Side by side on the table, boxes overlapping in the image (an oblique view).
        let objects = [
            footprint(patch(0.0, 0.2, 0.04, 0.03), 0.70, [100, 100, 200, 200]),
            footprint(patch(0.0, 0.0, 0.04, 0.03), 0.50, [150, 120, 260, 220]),
        ];
        let graph = dependency_trees(&objects);
        assert_eq!(graph.edges, vec![(1, 0)]);
        assert_eq!(graph.trees, vec![vec![1, 0]]);
    }

    #[test]
    fn a_single_shared_cell_is_not_support() {
        let mut a = patch(0.0, 0.0, 0.04, 0.03);
        let b = patch(0.2, 0.0, 0.10, 0.03);
        a.push(Point3::new(0.2, 0.0, 0.04)); // one stray point under b
        let objects = [
            footprint(a, 0.5, [0, 0, 10, 10]),
            footprint(b, 0.5, [50, 50, 60, 60]),
        ];
        assert_eq!(dependency_trees(&objects).trees, vec![vec![0], vec![1]]);
    }

    #[test]
    fn a_chain_of_three_is_ordered_bottom_up() {
        let objects = [
            footprint(patch(0.0, 0.0, 0.15, 0.03), 0.45, [0, 0, 10, 10]),
            footprint(patch(0.0, 0.0, 0.02, 0.05), 0.58, [0, 0, 10, 10]),
            footprint(patch(0.01, 0.0, 0.08, 0.04), 0.52, [0, 0, 10, 10]),
        ];
        assert_eq!(dependency_trees(&objects).trees, vec![vec![1, 2, 0]]);
    }
}
