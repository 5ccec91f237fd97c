//! Alg. 2 of the paper end to end for one object: its model prepared once (surface samples of
//! the library mesh, index, pair table), then per segment every congruent-set candidate, the
//! two-level clustering with the object's own symmetries, and the single-object baseline
//! (best LCP + trimmed ICP, the paper's "Super4PCS + ICP" row).

use nalgebra::{Isometry3, UnitQuaternion};
use thiserror::Error;

use super::cloud::{CloudError, PointCloud};
use super::cluster::{ClusterError, ClusterOptions, Hypothesis, cluster_candidates};
use super::icp::{IcpError, IcpOptions, IcpResult, IcpWorkspace, trimmed_icp};
use super::model::{ModelError, ModelIndex};
use super::super4pcs::{
    Candidate, MatchError, MatchStats, PairTable, Super4pcsOptions, best_candidate, match_segment,
};
use crate::geometry::mesh_ops::MeshOps;
use crate::objects::{ObjectId, ObjectModel, Symmetries};

/// Surface samples of a model. Default 2000: the model size the matcher's targets and the
/// paper's code use.
pub const MODEL_SAMPLES: usize = 2000;

/// An object ready for matching: model-frame samples with normals, their index and pair
/// table (built once, reused for every segment), its symmetries and matcher options.
pub struct PoseModel {
    /// Which object.
    pub object_id: ObjectId,
    /// Indexed surface samples (model frame).
    pub index: ModelIndex,
    /// Pair table at the options' model spacing.
    pub table: PairTable,
    /// Symmetries: clustering and errors treat equivalent poses as one.
    pub symmetries: Symmetries,
    /// Matcher options, δ scaled to the object's diameter.
    pub matcher: Super4pcsOptions,
}

/// Why an object could not be prepared or matched.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum HypothesesError {
    /// The mesh could not be sampled.
    #[error("object {object}: cannot sample its mesh: {reason}")]
    Mesh {
        /// Which object.
        object: ObjectId,
        /// Why.
        reason: String,
    },
    /// A point cloud was refused.
    #[error(transparent)]
    Cloud(#[from] CloudError),
    /// The model index was refused.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Matching could not run.
    #[error(transparent)]
    Match(#[from] MatchError),
    /// Clustering could not run.
    #[error(transparent)]
    Cluster(#[from] ClusterError),
    /// ICP could not run.
    #[error(transparent)]
    Icp(#[from] IcpError),
}

impl PoseModel {
    /// Samples `object`'s mesh ([`MODEL_SAMPLES`] points, seeded by the object id) and builds
    /// its index and pair table for `matcher` (δ is rescaled to the object's diameter when
    /// `matcher` is `None`).
    ///
    /// # Errors
    /// [`HypothesesError::Mesh`] for a mesh without area, the index and table errors.
    pub fn from_object(
        object: &ObjectModel,
        matcher: Option<Super4pcsOptions>,
    ) -> Result<Self, HypothesesError> {
        let samples = object
            .mesh
            .sample_surface(MODEL_SAMPLES, u64::from(object.id.0))
            .map_err(|e| HypothesesError::Mesh {
                object: object.id,
                reason: e.to_string(),
            })?;
        let cloud = PointCloud::with_normals(
            samples.iter().map(|s| s.position).collect(),
            samples.iter().map(|s| s.normal).collect(),
        )?;
        let mut index = ModelIndex::new(&cloud)?;
        let matcher =
            matcher.unwrap_or_else(|| Super4pcsOptions::for_object_diameter(object.diameter));
        index.cover_lcp_distance(matcher.delta);
        let table = PairTable::new(&index, matcher.model_spacing())?;
        Ok(PoseModel {
            object_id: object.id,
            index,
            table,
            symmetries: object.symmetries.clone(),
            matcher,
        })
    }

    /// Symmetry-aware rotation distance of two model poses, radians.
    pub fn rotation_distance(&self, a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
        self.symmetries.rotation_distance(a, b)
    }
}

/// Every candidate of one segment and the hypotheses clustered from them.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectHypotheses {
    /// Every verified candidate, in the order found.
    pub candidates: Vec<Candidate>,
    /// About 25 clustered hypotheses, best LCP first.
    pub hypotheses: Vec<Hypothesis>,
    /// Matcher counters.
    pub stats: MatchStats,
}

impl ObjectHypotheses {
    /// The candidate with the largest LCP (plain Super4PCS' answer).
    pub fn best(&self) -> Option<&Candidate> {
        best_candidate(&self.candidates)
    }
}

/// Alg. 2: candidates for `segment` (camera frame, normals facing the camera), clustered with
/// the object's symmetry-aware rotation distance. A segment that yields no candidate gives no
/// hypotheses (not an error).
///
/// # Errors
/// Matching and clustering errors (bad segment or options).
pub fn object_hypotheses(
    model: &PoseModel,
    segment: &PointCloud,
    clustering: &ClusterOptions,
) -> Result<ObjectHypotheses, HypothesesError> {
    object_hypotheses_with(model, &model.matcher, segment, clustering)
}

/// [`object_hypotheses`] with other matcher options than the model's (δ and the model
/// spacing must stay the model's: its pair table is built for them).
///
/// # Errors
/// As [`object_hypotheses`].
pub fn object_hypotheses_with(
    model: &PoseModel,
    matcher: &Super4pcsOptions,
    segment: &PointCloud,
    clustering: &ClusterOptions,
) -> Result<ObjectHypotheses, HypothesesError> {
    let matched = match_segment(&model.index, &model.table, segment, matcher)?;
    let hypotheses = if matched.candidates.is_empty() {
        Vec::new()
    } else {
        cluster_candidates(&matched.candidates, clustering, |a, b| {
            model.rotation_distance(a, b)
        })?
        .hypotheses
    };
    Ok(ObjectHypotheses {
        candidates: matched.candidates,
        hypotheses,
        stats: matched.stats,
    })
}

/// The single-object baseline's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SinglePose {
    /// Refined `T_camera_model`.
    pub pose: Isometry3<f64>,
    /// LCP of the matcher's best candidate.
    pub lcp: f64,
    /// The refinement.
    pub icp: IcpResult,
}

/// The paper's single-object baseline: Super4PCS' best-LCP candidate refined by trimmed ICP
/// against the segment. `None` when the matcher keeps no candidate.
///
/// # Errors
/// Matching and ICP errors.
pub fn single_object_pose(
    model: &PoseModel,
    segment: &PointCloud,
    icp: &IcpOptions,
    workspace: &mut IcpWorkspace,
) -> Result<Option<SinglePose>, HypothesesError> {
    Ok(single_object_pose_with(model, &model.matcher, segment, icp, workspace)?.0)
}

/// [`single_object_pose`] with other matcher options than the model's (see
/// [`object_hypotheses_with`]), and the matcher's counters.
///
/// # Errors
/// As [`single_object_pose`].
pub fn single_object_pose_with(
    model: &PoseModel,
    matcher: &Super4pcsOptions,
    segment: &PointCloud,
    icp: &IcpOptions,
    workspace: &mut IcpWorkspace,
) -> Result<(Option<SinglePose>, MatchStats), HypothesesError> {
    let matched = match_segment(&model.index, &model.table, segment, matcher)?;
    let Some(best) = matched.best() else {
        return Ok((None, matched.stats));
    };
    let refined = trimmed_icp(&model.index, &segment.points, &best.pose, icp, workspace)?;
    let single = SinglePose {
        pose: refined.transform,
        lcp: best.lcp,
        icp: refined,
    };
    Ok((Some(single), matched.stats))
}
