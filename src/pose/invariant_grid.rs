//! The bucket grid of Super4PCS' congruent-set search: one base's first-set invariant points,
//! queried with each second-set invariant point for the first-set points within ε.
//!
//! The grid is the inner loop of matching: a base of a 3-object scene asks it ~6000 times.
//! Cells are ε wide, and a query reads only the cell rows that meet its ε-ball, each trimmed
//! to the cells the ball spans in it (a scan of 87 points a query on `pybullet_val`'s first
//! scene instead of the 117 of all 27 cells around it), with each point's pair direction
//! stored beside it in cell order, so that the angle test most points within ε fail reads
//! memory in order.

use nalgebra::{Point3, Vector3};

/// Cells per query radius along an axis. Finer cells scan fewer points but read more cell
/// rows, which cost more: measured on `pybullet_val`'s first two scenes (CPU seconds in the
/// scan, points scanned per query) 1 → 6.5 s / 87, 2 → 8.9 s / 39, 3 → 11.6 s / 29.
const CELLS_PER_RADIUS: f64 = 1.0;

/// Most cells per axis, so that a tiny radius cannot blow the grid up.
const MAX_CELLS_PER_AXIS: usize = 96;

/// Dense grid over a bounding box holding points with a direction each, in cell order.
pub(super) struct InvariantGrid {
    origin: Point3<f64>,
    cell: f64,
    inv_cell: f64,
    dims: [usize; 3],
    /// Cell `c` holds entries `start[c]..start[c + 1]`; cells in x-fastest order.
    start: Vec<u32>,
    /// Per entry: the index of the point it holds, the point and its direction.
    index: Vec<u32>,
    points: Vec<Point3<f64>>,
    directions: Vec<Vector3<f64>>,
    /// Scratch of [`InvariantGrid::fill`]: each input point's cell, and each cell's next
    /// free entry (kept so that a fill per base does not allocate).
    cell_of: Vec<u32>,
    next: Vec<u32>,
}

impl InvariantGrid {
    /// An empty grid over `[lo, hi]` for queries of `radius`. Points may only be added inside
    /// the box (the invariant points are convex combinations of the model's points).
    pub(super) fn new(lo: Point3<f64>, hi: Point3<f64>, radius: f64) -> Self {
        let ext = hi - lo;
        let cell = (radius / CELLS_PER_RADIUS).max(ext.max() / MAX_CELLS_PER_AXIS as f64);
        // A margin of one cell all round, so a point on the box's faces is inside the grid.
        let origin = lo - Vector3::repeat(cell);
        let dims = [0, 1, 2].map(|a| (ext[a] / cell).ceil() as usize + 3);
        Self {
            origin,
            cell,
            inv_cell: 1.0 / cell,
            dims,
            start: vec![0; dims[0] * dims[1] * dims[2] + 1],
            index: Vec::new(),
            points: Vec::new(),
            directions: Vec::new(),
            cell_of: Vec::new(),
            next: Vec::new(),
        }
    }

    /// The cell of coordinate `v` along axis `a`, clamped to the grid.
    fn axis_cell(&self, v: f64, a: usize) -> usize {
        (((v - self.origin[a]) * self.inv_cell).max(0.0) as usize).min(self.dims[a] - 1)
    }

    fn flat(&self, x: usize, y: usize, z: usize) -> usize {
        (z * self.dims[1] + y) * self.dims[0] + x
    }

    /// Replaces the grid's content by `points` with their `directions` (counting sort: a cell
    /// keeps its points in input order).
    pub(super) fn fill(&mut self, points: &[Point3<f64>], directions: &[Vector3<f64>]) {
        debug_assert_eq!(points.len(), directions.len());
        self.start.iter_mut().for_each(|s| *s = 0);
        self.cell_of.clear();
        for p in points {
            let [x, y, z] = [0, 1, 2].map(|a| self.axis_cell(p[a], a));
            let c = self.flat(x, y, z);
            self.cell_of.push(c as u32);
            self.start[c + 1] += 1;
        }
        for k in 1..self.start.len() {
            self.start[k] += self.start[k - 1];
        }
        let n = points.len();
        self.index.resize(n, 0);
        self.points.resize(n, Point3::origin());
        self.directions.resize(n, Vector3::zeros());
        self.next.clear();
        self.next.extend_from_slice(&self.start);
        for (i, &c) in self.cell_of.iter().enumerate() {
            let slot = &mut self.next[c as usize];
            let e = *slot as usize;
            self.index[e] = i as u32;
            self.points[e] = points[i];
            self.directions[e] = directions[i];
            *slot += 1;
        }
    }

    /// Calls `f(index, direction)` for every point within `radius` of `p` (inclusive), the
    /// radius the grid was made for or less, in cell order (z, then y, then x) and within a
    /// cell in input order.
    pub(super) fn for_each_within(
        &self,
        p: &Point3<f64>,
        radius: f64,
        mut f: impl FnMut(usize, &Vector3<f64>),
    ) {
        let radius2 = radius * radius;
        // Cell bounds are rounded; a hair of slack keeps a point on the sphere covered.
        let cover = radius * (1.0 + 1e-9) + 1e-12;
        let cover2 = cover * cover;
        let span = |a: usize, r: f64| (self.axis_cell(p[a] - r, a), self.axis_cell(p[a] + r, a));
        // Distance along axis `a` from `p` to cell `c`'s slab (0 inside it).
        let gap = |a: usize, c: usize| {
            let lo = self.origin[a] + c as f64 * self.cell;
            (lo - p[a]).max(p[a] - (lo + self.cell)).max(0.0)
        };
        let (z0, z1) = span(2, cover);
        let (y0, y1) = span(1, cover);
        for z in z0..=z1 {
            let dz = gap(2, z);
            for y in y0..=y1 {
                let dy = gap(1, y);
                let left2 = cover2 - dz * dz - dy * dy;
                if left2 < 0.0 {
                    continue;
                }
                let (x0, x1) = span(0, left2.sqrt());
                let first = self.start[self.flat(x0, y, z)] as usize;
                let last = self.start[self.flat(x1, y, z) + 1] as usize;
                for e in first..last {
                    if (self.points[e] - p).norm_squared() <= radius2 {
                        f(self.index[e] as usize, &self.directions[e]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every query finds exactly the points a brute-force scan finds, with their directions,
    /// including points on the box's faces and corners and at the radius itself.
    #[test]
    fn finds_exactly_the_points_within_the_radius() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (lo, hi) = (Point3::new(-0.05, 0.0, 0.02), Point3::new(0.07, 0.03, 0.1));
        let mut points: Vec<Point3<f64>> = (0..4000)
            .map(|_| {
                Point3::new(
                    rng.random_range(lo.x..=hi.x),
                    rng.random_range(lo.y..=hi.y),
                    rng.random_range(lo.z..=hi.z),
                )
            })
            .collect();
        points.extend([lo, hi, Point3::new(lo.x, hi.y, lo.z)]);
        let directions: Vec<Vector3<f64>> = (0..points.len())
            .map(|i| Vector3::new(i as f64, 1.0, 0.0).normalize())
            .collect();
        let radius = 0.005;
        let mut grid = InvariantGrid::new(lo, hi, radius);
        grid.fill(&points, &directions);
        for q in points.iter().take(300) {
            let mut found = Vec::new();
            grid.for_each_within(q, radius, |i, d| {
                assert_eq!(*d, directions[i]);
                found.push(i);
            });
            found.sort_unstable();
            let expected: Vec<usize> = (0..points.len())
                .filter(|&i| (points[i] - q).norm_squared() <= radius * radius)
                .collect();
            assert_eq!(found, expected);
        }
        // A point exactly at the radius along an axis is found.
        let on_sphere = [Point3::new(0.0, 0.01, 0.05), Point3::new(0.005, 0.01, 0.05)];
        let mut grid = InvariantGrid::new(lo, hi, radius);
        grid.fill(&on_sphere, &directions[..2]);
        let mut found = Vec::new();
        grid.for_each_within(&on_sphere[0], radius, |i, _| found.push(i));
        found.sort_unstable();
        assert_eq!(found, [0, 1]);
    }
}
