//! A closest-point grid: exact nearest-neighbour queries within a fixed reach in a few
//! nanoseconds, for the hot loop of ICP.
//!
//! A uniform grid covers the points' bounding box grown by `reach`. Each cell lists the points
//! that can be the nearest point of some query inside the cell (within `reach`), so a query
//! is one cell lookup and a scan of a short list instead of a k-d tree descent (ICP on the
//! 2000-point notched box, 1000 points × 10 iterations: 1.9 ms with the tree, 0.68 ms).
//!
//! A cell's list is built in two conservative passes, so that it never drops a point that is
//! the nearest of some query in the cell:
//! 1. keep the points whose distance to the cell box is at most `min(reach, U)`, where `U` is
//!    the smallest over all points of their farthest distance to the box (no query in the cell
//!    has its nearest point farther than `U`);
//! 2. drop a point `p` when another point `q` is strictly closer than `p` to every point of the
//!    box (`|x − q|² − |x − p|²` is linear in `x`, so it suffices that its maximum over the
//!    box, reached at a corner, is negative).
//!
//! What is left is a superset of the points whose Voronoi cells meet the grid cell: on a
//! surface sampled every few millimetres, a handful per cell.

use nalgebra::{Point3, Vector3};

use super::kdtree::{Neighbour, PointTree};

/// Cell edge (metres) for small objects. Smaller cells mean shorter lists (faster queries) but
/// more cells to build and store. Measured on the notched box (2000-point model; ICP 1000
/// points × 10 iterations, then the grid's build): 2 mm 0.63 ms / 112 ms, 3 mm 0.68 ms /
/// 40 ms, 4 mm 0.70 ms / 30 ms; 3 mm keeps most of the query speed at a third of 2 mm's build.
const BASE_CELL: f64 = 0.003;

/// Cells per block edge at build time: one k-d tree gather serves a block of `BLOCK³` cells,
/// each then filtered from that list. Measured build of the 2000 / 10 000-point notched box:
/// 2 → 40 / 158 ms, 4 → 49 / 222 ms (larger blocks gather longer lists); one gather per
/// cell was 1.6× slower than 2.
const BLOCK: usize = 2;

/// Most cells a grid may have; above it the cells grow instead. 2¹⁸ cells of 4-byte offsets
/// is 1 MiB, so a 30 cm cube (33 cm with the 1.5 cm reach) gets 5.4 mm cells: measured with
/// 9600 surface points, 238 328 cells and 2.4 MB of offsets and lists, built in ~0.1 s. The
/// 12 cm notched box: 45 288 3 mm cells, 0.7 MB (2000 points) or 1.4 MB (10 000 points).
const MAX_CELLS: usize = 1 << 18;

/// The closest-point grid over a fixed set of points (see the module docs).
#[derive(Debug)]
pub struct ClosestPointGrid {
    points: Vec<Point3<f64>>,
    origin: Point3<f64>,
    cell: f64,
    inv_cell: f64,
    dims: [usize; 3],
    reach: f64,
    /// Cell `c` lists `candidates[offsets[c]..offsets[c + 1]]`; cells in x-fastest order.
    offsets: Vec<u32>,
    candidates: Vec<u32>,
}

impl ClosestPointGrid {
    /// Builds the grid over the points of `tree` (the same `points` it was built from),
    /// exact for nearest neighbours up to `reach` metres away.
    ///
    /// `reach` must be finite and positive, and `points` non-empty and finite (as `tree`
    /// already guarantees): only [`ModelIndex`](super::model::ModelIndex), which has checked
    /// them, builds grids.
    pub(crate) fn new(points: &[Point3<f64>], tree: &PointTree, reach: f64) -> Self {
        debug_assert!(reach.is_finite() && reach > 0.0 && tree.len() == points.len());
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let lo = lo - Vector3::repeat(reach);
        let extent = (hi - lo) + Vector3::repeat(reach);
        // `floor + 1` cells so that the grid extends strictly past the grown box.
        let dims_for = |h: f64| extent.map(|e| (e / h).floor() as usize + 1);
        let mut cell = BASE_CELL;
        while dims_for(cell).iter().product::<usize>() > MAX_CELLS {
            cell *= 1.05;
        }
        let d = dims_for(cell);
        let dims = [d.x, d.y, d.z];

        let cell_count = dims.iter().product::<usize>();
        let half = cell / 2.0;
        let block_half = half * BLOCK as f64;
        let block_half_diagonal = block_half * 3f64.sqrt();
        // Lists in block order first, `(start, len)` per cell, then copied into cell order.
        let mut ranges = vec![(0u32, 0u32); cell_count];
        let mut unordered: Vec<u32> = Vec::new();
        let mut gathered: Vec<(u32, Point3<f64>)> = Vec::new();
        let mut near: Vec<(u32, Point3<f64>)> = Vec::new();
        let mut scratch = Vec::new();
        let mut kept = Vec::new();
        let blocks = dims.map(|d| d.div_ceil(BLOCK));
        for bk in 0..blocks[2] {
            for bj in 0..blocks[1] {
                for bi in 0..blocks[0] {
                    let first = [bi * BLOCK, bj * BLOCK, bk * BLOCK];
                    let cb = lo
                        + Vector3::from(first.map(|f| f as f64)) * cell
                        + Vector3::repeat(block_half);
                    // Every point is at least `d0 − block_half_diagonal` from the block.
                    let d0 = tree.nearest(&cb).distance_squared.sqrt();
                    if d0 - block_half_diagonal > reach {
                        continue;
                    }
                    // The block's candidates are a superset of each of its cells' (a cell's
                    // distances to points are no smaller, its `U` no larger).
                    let limit = reach.min(d0 + block_half_diagonal);
                    gathered.clear();
                    tree.for_each_within(&cb, limit + block_half_diagonal + 1e-9, |n| {
                        gathered.push((n.index as u32, points[n.index]));
                    });
                    // The block's own test (as a cell's), so each cell scans a shorter list.
                    let u2 = farthest2_min(&gathered, &cb, block_half);
                    let limit2 = (reach * reach).min(u2);
                    near.clear();
                    near.extend(
                        gathered
                            .iter()
                            .filter(|(_, p)| to_box2(&(p - cb), block_half) <= limit2),
                    );
                    for k in first[2]..(first[2] + BLOCK).min(dims[2]) {
                        for j in first[1]..(first[1] + BLOCK).min(dims[1]) {
                            for i in first[0]..(first[0] + BLOCK).min(dims[0]) {
                                let c = lo
                                    + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5)
                                        * cell;
                                let args = (&c, half, reach);
                                cell_candidates(args, &near, &mut scratch, &mut kept);
                                let start = unordered.len() as u32;
                                unordered.extend(kept.iter().map(|k| k.0));
                                ranges[(k * dims[1] + j) * dims[0] + i] =
                                    (start, kept.len() as u32);
                            }
                        }
                    }
                }
            }
        }
        let mut offsets = Vec::with_capacity(cell_count + 1);
        let mut candidates = Vec::with_capacity(unordered.len());
        offsets.push(0);
        for (start, len) in ranges {
            candidates.extend_from_slice(&unordered[start as usize..(start + len) as usize]);
            offsets.push(
                u32::try_from(candidates.len())
                    .expect("candidate lists exceed u32 entries, which no MAX_CELLS grid reaches"),
            );
        }
        Self {
            points: points.to_vec(),
            origin: lo,
            cell,
            inv_cell: 1.0 / cell,
            dims,
            reach,
            offsets,
            candidates,
        }
    }

    /// Distance (metres) up to which [`ClosestPointGrid::nearest_within`] is exact.
    pub fn reach(&self) -> f64 {
        self.reach
    }

    /// Cell edge (metres).
    pub fn cell(&self) -> f64 {
        self.cell
    }

    /// Heap bytes held by the grid's cells and lists (not counting its copy of the points).
    pub fn cell_bytes(&self) -> usize {
        (self.offsets.len() + self.candidates.len()) * std::mem::size_of::<u32>()
    }

    /// Number of cells.
    pub fn cell_count(&self) -> usize {
        self.offsets.len() - 1
    }

    /// The nearest point to `query` if one lies within `radius` (inclusive), else `None`;
    /// exact for `radius ≤ reach` (ties go to the lowest index), and not to be asked beyond
    /// (debug-asserted). Does not allocate.
    #[inline]
    pub fn nearest_within(&self, query: &Point3<f64>, radius: f64) -> Option<Neighbour> {
        debug_assert!(radius <= self.reach);
        let cell = self.cell_of(query)?;
        let range = self.offsets[cell] as usize..self.offsets[cell + 1] as usize;
        let mut best = Neighbour {
            index: usize::MAX,
            distance_squared: radius * radius,
        };
        for &index in &self.candidates[range] {
            let d2 = (self.points[index as usize] - query).norm_squared();
            // Candidates are in increasing index order, so `<` keeps the lowest on ties.
            if d2 < best.distance_squared
                || (d2 == best.distance_squared && best.index == usize::MAX)
            {
                best = Neighbour {
                    index: index as usize,
                    distance_squared: d2,
                };
            }
        }
        (best.index != usize::MAX).then_some(best)
    }

    /// The cell of `query`, `None` outside the grid (or NaN): farther than `reach` from every
    /// point.
    #[inline]
    fn cell_of(&self, query: &Point3<f64>) -> Option<usize> {
        let f = (query - self.origin) * self.inv_cell;
        if !(f.x >= 0.0 && f.y >= 0.0 && f.z >= 0.0) {
            return None;
        }
        let (i, j, k) = (f.x as usize, f.y as usize, f.z as usize);
        (i < self.dims[0] && j < self.dims[1] && k < self.dims[2])
            .then(|| (k * self.dims[1] + j) * self.dims[0] + i)
    }

    /// Whether a point lies within `radius` of `query` (inclusive): the same answer as
    /// `nearest_within(query, radius).is_some()`, for `radius ≤ reach`. With a `cover` made
    /// for this `radius` most queries are answered by their cell alone; without one (or one
    /// for another radius) the cell's list is scanned up to the first point within reach.
    #[inline]
    pub fn any_within(
        &self,
        query: &Point3<f64>,
        radius: f64,
        cover: Option<&RadiusCover>,
    ) -> bool {
        debug_assert!(radius <= self.reach);
        let Some(cell) = self.cell_of(query) else {
            return false;
        };
        match cover.filter(|c| c.radius == radius).map(|c| c.cells[cell]) {
            Some(CellCover::All) => true,
            Some(CellCover::None) => false,
            Some(CellCover::Some) | None => {
                let radius2 = radius * radius;
                let range = self.offsets[cell] as usize..self.offsets[cell + 1] as usize;
                self.candidates[range]
                    .iter()
                    .any(|&i| (self.points[i as usize] - query).norm_squared() <= radius2)
            }
        }
    }

    /// Which cells have a point within `radius` (`≤ reach`) of all their queries, of none, or
    /// of some (see [`RadiusCover`]). Costs a pass over the cells' lists: ~ms for a model.
    pub fn radius_cover(&self, radius: f64) -> RadiusCover {
        debug_assert!(radius <= self.reach);
        let half = self.cell / 2.0;
        // Margins of 1e-9 relative: a query's cell is found by rounding, so a query may sit a
        // rounding error outside the box it is looked up in; cells this close to the radius
        // are scanned instead.
        let all2 = radius * radius * (1.0 - 1e-9);
        let none2 = radius * radius * (1.0 + 1e-9);
        let mut cells = Vec::with_capacity(self.cell_count());
        for k in 0..self.dims[2] {
            for j in 0..self.dims[1] {
                for i in 0..self.dims[0] {
                    let cell = (k * self.dims[1] + j) * self.dims[0] + i;
                    let centre = self.origin
                        + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * self.cell;
                    let list = &self.candidates
                        [self.offsets[cell] as usize..self.offsets[cell + 1] as usize];
                    let offsets = list.iter().map(|&p| self.points[p as usize] - centre);
                    // The list holds the nearest point of every query in the cell (within
                    // reach): one point whose farthest corner is within the radius covers
                    // all of them; if every point is beyond the radius from the box, none.
                    let cover = if offsets
                        .clone()
                        .any(|d| d.map(|v| v.abs() + half).norm_squared() <= all2)
                    {
                        CellCover::All
                    } else if offsets.clone().all(|d| to_box2(&d, half) > none2) {
                        CellCover::None
                    } else {
                        CellCover::Some
                    };
                    cells.push(cover);
                }
            }
        }
        RadiusCover { radius, cells }
    }
}

/// Per cell of a [`ClosestPointGrid`], whether the queries in it have a point within a fixed
/// radius: LCP asks that of every segment point of every candidate pose (20 % of a whole
/// `estimate --method mcts` on `pybullet_val` went to scanning cell lists for it, perf), and
/// most cells answer it for all their queries at once.
#[derive(Debug, Clone)]
pub struct RadiusCover {
    radius: f64,
    cells: Vec<CellCover>,
}

/// What one cell's queries have within a [`RadiusCover`]'s radius.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CellCover {
    /// A point, for every query in the cell.
    All,
    /// No point, for any query in the cell.
    None,
    /// It depends on the query: scan the cell's list.
    Some,
}

/// Squared distance from `p` (relative to a box's centre) to the box of half-edge `half`.
#[inline]
fn to_box2(p: &Vector3<f64>, half: f64) -> f64 {
    p.map(|v| (v.abs() - half).max(0.0)).norm_squared()
}

/// `U²` of the box of half-edge `half` centred at `c`: the smallest over `near` of the squared
/// farthest distance to the box (no query in the box has its nearest point farther than `U`).
fn farthest2_min(near: &[(u32, Point3<f64>)], c: &Point3<f64>, half: f64) -> f64 {
    near.iter()
        .map(|(_, p)| (p - c).map(|v| v.abs() + half).norm_squared())
        .fold(f64::INFINITY, f64::min)
}

/// Fills `kept` (increasing index order) with the candidates of the cell centred at `c` with
/// half-edge `half` (see the module docs), drawn from `near`, a superset of them.
fn cell_candidates(
    (c, half, reach): (&Point3<f64>, f64, f64),
    near: &[(u32, Point3<f64>)],
    scratch: &mut Vec<(u32, Vector3<f64>, f64)>,
    kept: &mut Vec<(u32, Vector3<f64>)>,
) {
    let u2 = farthest2_min(near, c, half);
    let limit2 = (reach * reach).min(u2);
    scratch.clear();
    scratch.extend(near.iter().filter_map(|&(i, p)| {
        let p = p - c;
        (to_box2(&p, half) <= limit2).then(|| (i, p, p.norm_squared()))
    }));
    // Nearest to the centre first: only a point closer to the centre can dominate another,
    // and a dominated point's dominator dominates whatever it would (so checking against the
    // survivors so far is enough).
    scratch.sort_unstable_by(|a, b| a.2.total_cmp(&b.2).then(a.0.cmp(&b.0)));
    kept.clear();
    for &(i, p, pd2) in scratch.iter() {
        let dominated = kept.iter().any(|(_, q)| {
            let delta = p - q;
            // max over |u|∞ ≤ half of |u − q|² − |u − p|² = 2u·δ + |q|² − |p|².
            2.0 * half * delta.abs().sum() + q.norm_squared() - pd2 < 0.0
        });
        if !dominated {
            kept.push((i, p));
        }
    }
    kept.sort_unstable_by_key(|k| k.0);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// 3000 points on the surface of a 10 × 6 × 4 cm box plus a 2 cm rod sticking out: flat
    /// faces, edges, corners and a thin feature.
    fn model(rng: &mut ChaCha8Rng) -> Vec<Point3<f64>> {
        let half = [0.05, 0.03, 0.02];
        let mut v: Vec<Point3<f64>> = (0..3000)
            .map(|_| {
                let mut p = [0.0; 3];
                for a in 0..3 {
                    p[a] = rng.random_range(-half[a]..half[a]);
                }
                let a = rng.random_range(0..3usize);
                p[a] = if rng.random_bool(0.5) {
                    half[a]
                } else {
                    -half[a]
                };
                Point3::from(p)
            })
            .collect();
        v.extend((0..40).map(|k| Point3::new(0.05 + k as f64 * 0.0005, 0.0, 0.0)));
        v
    }

    #[test]
    fn matches_the_tree_within_reach_and_finds_nothing_beyond() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let pts = model(&mut rng);
        let tree = PointTree::new(&pts).unwrap();
        let reach = 0.015;
        let grid = ClosestPointGrid::new(&pts, &tree, reach);
        for _ in 0..20_000 {
            let q = Point3::new(
                rng.random_range(-0.08..0.09),
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.04..0.04),
            );
            let radius = rng.random_range(0.001..reach);
            let truth = tree.nearest(&q);
            match grid.nearest_within(&q, radius) {
                Some(n) => {
                    assert!(
                        (n.distance_squared.sqrt() - truth.distance_squared.sqrt()).abs() < 1e-9
                    );
                    assert!(((pts[n.index] - q).norm_squared() - n.distance_squared).abs() < 1e-15);
                }
                None => assert!(truth.distance_squared > radius * radius, "{q:?}: {truth:?}"),
            }
        }
        for q in [Point3::new(0.3, 0.0, 0.0), Point3::new(0.0, -0.5, 2.0)] {
            assert_eq!(grid.nearest_within(&q, reach), None);
            assert!(!grid.any_within(&q, reach, None));
        }
        assert_eq!(
            grid.nearest_within(&Point3::new(f64::NAN, 0.0, 0.0), reach),
            None
        );
    }

    /// `any_within` answers as `nearest_within` does, with and without a cover, including
    /// queries at exactly the radius from a point; a cover for another radius is not used.
    #[test]
    fn any_within_agrees_with_the_nearest_point_with_and_without_a_cover() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let pts = model(&mut rng);
        let tree = PointTree::new(&pts).unwrap();
        let grid = ClosestPointGrid::new(&pts, &tree, 0.015);
        let radius = 0.005;
        let cover = grid.radius_cover(radius);
        let other = grid.radius_cover(0.002);
        let mut queries: Vec<Point3<f64>> = (0..20_000)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.08..0.09),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.04..0.04),
                )
            })
            .collect();
        queries.extend(
            pts.iter()
                .take(200)
                .map(|p| p + Vector3::new(radius, 0.0, 0.0)),
        );
        let (mut hits, mut misses) = (0, 0);
        for q in &queries {
            let truth = grid.nearest_within(q, radius).is_some();
            assert_eq!(grid.any_within(q, radius, Some(&cover)), truth, "{q:?}");
            assert_eq!(grid.any_within(q, radius, Some(&other)), truth, "{q:?}");
            assert_eq!(grid.any_within(q, radius, None), truth, "{q:?}");
            if truth { hits += 1 } else { misses += 1 }
        }
        assert!(hits > 1000 && misses > 1000, "{hits} hits, {misses} misses");
        // Most cells are decided without a scan.
        let decided = cover
            .cells
            .iter()
            .filter(|c| **c != CellCover::Some)
            .count();
        assert!(
            decided * 2 > cover.cells.len(),
            "{decided} of {}",
            cover.cells.len()
        );
    }
}
