//! The per-object model index: the model's points and outward normals in the model frame with
//! a k-d tree over them, built once per object and shared by LCP scoring, Super4PCS and ICP,
//! and a closest-point grid for ICP's correspondence queries.

use nalgebra::{Point3, Vector3};
use thiserror::Error;

use super::cloud::{PointCloud, first_non_finite};
use super::grid::{ClosestPointGrid, RadiusCover};
use super::kdtree::{Neighbour, PointTree, TreeError};

/// How far (metres) the closest-point grid answers exactly: the default ICP correspondence
/// distance (`IcpOptions::max_correspondence_distance`), so default refinements never touch
/// the k-d tree. Larger radii fall back to the tree.
const GRID_REACH: f64 = 0.015;

/// Why a [`ModelIndex`] could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The model cloud is empty.
    #[error("the model cloud is empty")]
    Empty,
    /// The model has no normals; point-to-plane ICP and the matcher's normal tests need them.
    #[error("the model cloud has no normals (sample them from the mesh)")]
    MissingNormals,
    /// Normals and points differ in number.
    #[error("{normals} normals for {points} model points")]
    NormalsLength {
        /// Points.
        points: usize,
        /// Normals.
        normals: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("model point {index} has a non-finite coordinate")]
    NonFinite {
        /// Offending index.
        index: usize,
    },
    /// A normal is not of unit length (within 1e-3) or not finite.
    #[error("model normal {index} is not a finite unit vector")]
    BadNormal {
        /// Offending index.
        index: usize,
    },
    /// The model spans no distance (all points coincide).
    #[error("all model points coincide")]
    Degenerate,
    /// The k-d tree could not be built.
    #[error(transparent)]
    Tree(#[from] TreeError),
}

/// A model prepared for matching and refinement.
#[derive(Debug)]
pub struct ModelIndex {
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    tree: PointTree,
    grid: ClosestPointGrid,
    /// The grid's cover of the LCP distance, once [`ModelIndex::cover_lcp_distance`] made it.
    lcp_cover: Option<RadiusCover>,
    diameter: f64,
}

impl ModelIndex {
    /// Indexes `model` (model frame, unit outward normals). Most of the cost is the
    /// closest-point grid: measured 40 ms for the 2000-point notched box, 5.9 ms without it
    /// (see `ClosestPointGrid` for memory and larger models).
    ///
    /// # Errors
    /// See [`ModelError`].
    pub fn new(model: &PointCloud) -> Result<Self, ModelError> {
        if model.points.is_empty() {
            return Err(ModelError::Empty);
        }
        let normals = model.normals.as_ref().ok_or(ModelError::MissingNormals)?;
        if normals.len() != model.points.len() {
            return Err(ModelError::NormalsLength {
                points: model.points.len(),
                normals: normals.len(),
            });
        }
        if let Some(index) = first_non_finite(&model.points) {
            return Err(ModelError::NonFinite { index });
        }
        if let Some(index) = normals
            .iter()
            .position(|n| !(n.iter().all(|c| c.is_finite()) && (n.norm() - 1.0).abs() < 1e-3))
        {
            return Err(ModelError::BadNormal { index });
        }
        let diameter = diameter(&model.points);
        if diameter <= 0.0 {
            return Err(ModelError::Degenerate);
        }
        let tree = PointTree::new(&model.points)?;
        Ok(Self {
            grid: ClosestPointGrid::new(&model.points, &tree, GRID_REACH),
            tree,
            lcp_cover: None,
            points: model.points.clone(),
            normals: normals.clone(),
            diameter,
        })
    }

    /// Model points (model frame).
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// Unit outward normals, one per point.
    pub fn normals(&self) -> &[Vector3<f64>] {
        &self.normals
    }

    /// The k-d tree over [`ModelIndex::points`].
    pub fn tree(&self) -> &PointTree {
        &self.tree
    }

    /// The closest-point grid over [`ModelIndex::points`] (exact up to its
    /// `ClosestPointGrid::reach`).
    pub fn grid(&self) -> &ClosestPointGrid {
        &self.grid
    }

    /// The nearest model point to `query` (model frame) if one lies within `radius`
    /// (inclusive), else `None`. Exact: the grid answers up to its reach, the k-d tree beyond.
    /// Does not allocate.
    #[inline]
    pub fn nearest_within(&self, query: &Point3<f64>, radius: f64) -> Option<Neighbour> {
        if radius <= self.grid.reach() {
            self.grid.nearest_within(query, radius)
        } else {
            self.tree.nearest_within(query, radius)
        }
    }

    /// Whether a model point lies within `radius` of `query` (model frame, inclusive): exact,
    /// and answered from the cell alone for most queries at the radius
    /// [`ModelIndex::cover_lcp_distance`] prepared.
    #[inline]
    pub fn any_within(&self, query: &Point3<f64>, radius: f64) -> bool {
        if radius <= self.grid.reach() {
            self.grid.any_within(query, radius, self.lcp_cover.as_ref())
        } else {
            self.tree.nearest_within(query, radius).is_some()
        }
    }

    /// Prepares [`ModelIndex::any_within`] at `radius` (the matcher's δ, which LCP scores
    /// every candidate with). A radius beyond the grid's reach is left to the k-d tree.
    pub fn cover_lcp_distance(&mut self, radius: f64) {
        self.lcp_cover =
            (radius > 0.0 && radius <= self.grid.reach()).then(|| self.grid.radius_cover(radius));
    }

    /// Largest distance between two model points: exact for up to 4096 points, otherwise over
    /// an evenly strided subset of about 4096 (a lower bound, close to the true value for a
    /// uniformly sampled model).
    pub fn diameter(&self) -> f64 {
        self.diameter
    }
}

/// Largest pairwise distance (strided subset above 4096 points to bound the O(n²) cost).
fn diameter(points: &[Point3<f64>]) -> f64 {
    const MAX: usize = 4096;
    let stride = points.len().div_ceil(MAX).max(1);
    let sub: Vec<&Point3<f64>> = points.iter().step_by(stride).collect();
    let mut best = 0.0f64;
    for (i, a) in sub.iter().enumerate() {
        for b in &sub[i + 1..] {
            best = best.max((*a - *b).norm_squared());
        }
    }
    best.sqrt()
}
