//! Several views of a still scene → the world poses of the objects in it (the paper's Alg. 6,
//! steps 3–4): per object, the confident detections of every view, as segments in the world
//! frame, fused into one cloud, cleaned, and registered to the object's model. Self-learning
//! labels its images from these poses.
//!
//! One instance per object is assumed (the paper's setting): in each view only the most
//! confident detection of an object is used.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3};

use crate::camera::RgbdFrame;
use crate::detect::DetectedInstance;
use crate::objects::ObjectId;
use crate::pose::cloud::PointCloud;
use crate::pose::cluster::ClusterOptions;
use crate::pose::hypotheses::{HypothesesError, PoseModel, object_hypotheses, single_object_pose};
use crate::pose::icp::{IcpOptions, IcpWorkspace, trimmed_icp};
use crate::pose::lcp::lcp;
use crate::pose::segment::{SegmentOptions, extract_segment};
use crate::pose::surface::surface_plane;

/// One view: its frame and what the detector found in it.
pub struct ViewDetections<'a> {
    /// The frame (`camera_pose` from FK · hand-eye).
    pub frame: &'a RgbdFrame,
    /// The detector's instances.
    pub detections: &'a [DetectedInstance],
}

/// The resting surface: where objects can be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceBounds {
    /// `T_world_surface` (top centre, z up).
    pub pose: Isometry3<f64>,
    /// Usable extent along the surface's x and y, m.
    pub extent: [f64; 2],
}

/// Options of the multi-view estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct MultiViewOptions {
    /// Detections below this score are not used. Default 0.5.
    pub min_detection_score: f64,
    /// An object is registered only when this many views detected it: a detector's
    /// misclassification rarely repeats from another side. Default 2.
    pub min_views: usize,
    /// Segment extraction per view (its `surface` is set from the calibration per view).
    pub segment: SegmentOptions,
    /// Voxel of the fused cloud, m. Default 3 mm.
    pub voxel_size: f64,
    /// k and σ-ratio of the fused cloud's statistical outlier removal. Default 16, 1.5.
    pub outlier_neighbours: usize,
    /// See `outlier_neighbours`.
    pub outlier_std_ratio: f64,
    /// Points farther than this outside the surface's extent, or below it, are removed, m.
    /// Default 1 cm.
    pub surface_margin: f64,
    /// A registration is kept when its confidence (the fraction of fused points the refined
    /// pose explains, see `confidence_distance`) reaches this. Default 0.6.
    pub min_confidence: f64,
    /// A fused point is explained when it lies within this distance of the posed model, or
    /// within the matcher's δ where that is larger, m. Default 5 mm (the paper's δ): the
    /// fused cloud's noise (ICP inlier RMS 2.4–5.3 mm measured, 3 mm voxels) is the same
    /// for every object, while the matcher's δ shrinks with the object (2.3 mm for the
    /// baseball).
    pub confidence_distance: f64,
    /// ICP of the registration.
    pub icp: IcpOptions,
}

impl Default for MultiViewOptions {
    fn default() -> Self {
        MultiViewOptions {
            min_detection_score: 0.5,
            min_views: 2,
            segment: SegmentOptions::default(),
            voxel_size: 0.003,
            outlier_neighbours: 16,
            outlier_std_ratio: 1.5,
            surface_margin: 0.01,
            min_confidence: 0.6,
            confidence_distance: 0.005,
            icp: IcpOptions::default(),
        }
    }
}

/// One object's fused observation.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedObject {
    /// World-frame points, with outward normals.
    pub cloud: PointCloud,
    /// Views that contributed.
    pub views: Vec<usize>,
}

/// A confident pose found on a fused cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldPose {
    /// Which object.
    pub object_id: ObjectId,
    /// `T_world_object`.
    pub pose: Isometry3<f64>,
    /// Confidence of the registration on the fused cloud, [0, 1] (see
    /// [`MultiViewOptions::confidence_distance`]).
    pub confidence: f64,
    /// Views whose detections were fused.
    pub views_fused: usize,
}

/// Alg. 6 step 3: per object, the most confident detection of each view above the score threshold,
/// as segments in the world frame, merged, voxel-downsampled, cleaned of outliers and cropped
/// to the surface's bounds. Objects with fewer than 30 points left are dropped.
pub fn fuse_views(
    views: &[ViewDetections<'_>],
    surface: &SurfaceBounds,
    options: &MultiViewOptions,
) -> BTreeMap<ObjectId, FusedObject> {
    let mut points: BTreeMap<ObjectId, (Vec<Point3<f64>>, Vec<usize>)> = BTreeMap::new();
    for (v, view) in views.iter().enumerate() {
        let mut best: BTreeMap<ObjectId, &DetectedInstance> = BTreeMap::new();
        for d in view
            .detections
            .iter()
            .filter(|d| d.score >= options.min_detection_score)
        {
            let slot = best.entry(d.object_id).or_insert(d);
            if d.score > slot.score {
                *slot = d;
            }
        }
        let segment_options = SegmentOptions {
            surface: Some(surface_plane(&view.frame.camera_pose, &surface.pose)),
            ..options.segment.clone()
        };
        for (id, d) in best {
            let Ok(segment) = extract_segment(view.frame, &d.detection, &segment_options) else {
                continue;
            };
            let entry = points.entry(id).or_default();
            entry.0.extend(
                segment
                    .cloud
                    .points
                    .iter()
                    .map(|p| view.frame.camera_pose * p),
            );
            entry.1.push(v);
        }
    }
    points
        .into_iter()
        .filter_map(|(id, (pts, views))| {
            Some((id, clean(pts, surface, options)?))
                .map(|(id, cloud)| (id, FusedObject { cloud, views }))
        })
        .collect()
}

/// Voxel grid, statistical outliers, surface bounds, outward normals.
fn clean(
    points: Vec<Point3<f64>>,
    surface: &SurfaceBounds,
    options: &MultiViewOptions,
) -> Option<PointCloud> {
    let to_surface = surface.pose.inverse();
    let [ex, ey] = surface.extent;
    let m = options.surface_margin;
    let inside: Vec<Point3<f64>> = points
        .into_iter()
        .filter(|p| {
            let s = to_surface * p;
            s.x.abs() <= ex / 2.0 + m && s.y.abs() <= ey / 2.0 + m && s.z >= -m
        })
        .collect();
    let cloud = PointCloud::new(inside)
        .voxel_downsample(options.voxel_size)
        .ok()?;
    let mut cloud = cloud
        .remove_statistical_outliers(options.outlier_neighbours, options.outlier_std_ratio)
        .ok()?
        .cloud;
    if cloud.len() < 30 {
        return None;
    }
    // Seen from several sides there is no single viewpoint: orient the normals towards the
    // centroid, then flip them outwards (the model's convention).
    let centroid = cloud.centroid()?;
    cloud.estimate_normals(20, &centroid).ok()?;
    if let Some(normals) = cloud.normals.as_mut() {
        for n in normals.iter_mut() {
            *n = -*n;
        }
    }
    Some(cloud)
}

/// Alg. 6 step 4: registers `model` to the fused cloud (Super4PCS' best candidate, trimmed ICP);
/// `None` when fewer than `options.min_views` views saw the object, nothing matches, or the
/// confidence is below `options.min_confidence`.
pub fn register_fused(
    model: &PoseModel,
    fused: &FusedObject,
    options: &MultiViewOptions,
) -> Option<WorldPose> {
    let id = model.object_id.0;
    if fused.views.len() < options.min_views {
        tracing::debug!(
            "object {id}: detected in {} views, fewer than {}",
            fused.views.len(),
            options.min_views
        );
        return None;
    }
    let (pose, confidence) = match confident_fit(model, &fused.cloud, options) {
        Ok(Some(fit)) => fit,
        outcome => {
            tracing::debug!("object {id}: no registration on the fused cloud ({outcome:?})");
            return None;
        }
    };
    tracing::debug!(
        "object {id}: registered on {} fused points from {} views, confidence {confidence:.3}",
        fused.cloud.len(),
        fused.views.len(),
    );
    (confidence >= options.min_confidence).then_some(WorldPose {
        object_id: model.object_id,
        pose,
        confidence,
        views_fused: fused.views.len(),
    })
}

/// `model` registered to a fused `cloud` (Super4PCS' best candidate, trimmed ICP) and the
/// registration's confidence: the fraction of the whole cloud that the refined pose explains
/// within the larger of the matcher's δ and [`MultiViewOptions::confidence_distance`].
///
/// Why not the matcher's own LCP: it is measured on a 300-point sample before ICP, with a δ
/// scaled to the object's size, and the fused cloud's noise does not shrink with the object.
/// Measured on the baseball (δ 2.3 mm): ICP's inlier RMS 2.7–2.9 mm on a correct fit, LCP
/// 0.52–0.59, so it was never labeled; its δ-scaled LCP fell further after ICP.
fn confident_fit(
    model: &PoseModel,
    cloud: &PointCloud,
    options: &MultiViewOptions,
) -> Result<Option<(Isometry3<f64>, f64)>, HypothesesError> {
    let mut workspace = IcpWorkspace::default();
    let Some(single) = single_object_pose(model, cloud, &options.icp, &mut workspace)? else {
        return Ok(None);
    };
    let delta = model.matcher.delta.max(options.confidence_distance);
    let confidence = lcp(&model.index, &cloud.points, &single.pose, delta);
    Ok(Some((single.pose, confidence)))
}

/// A pose of a model on a fused cloud, `T_world_object`, and its confidence.
pub type Fit = (Isometry3<f64>, f64);

/// The poses of `model` on a fused `cloud` with their confidences (as [`register_fused`]'s):
/// its best `count` clustered Super4PCS hypotheses, each refined by trimmed ICP. A flat or
/// partly seen object fits its cloud equally well in several places; only the views' depth
/// tells them apart, which is the caller's to judge.
///
/// # Errors
/// The matcher fails on the cloud.
pub fn register_candidates(
    model: &PoseModel,
    cloud: &PointCloud,
    count: usize,
    options: &MultiViewOptions,
) -> Result<Vec<Fit>, HypothesesError> {
    let found = object_hypotheses(model, cloud, &ClusterOptions::default())?;
    let mut workspace = IcpWorkspace::default();
    let delta = model.matcher.delta.max(options.confidence_distance);
    found
        .hypotheses
        .iter()
        .take(count)
        .map(|h| {
            let refined = trimmed_icp(
                &model.index,
                &cloud.points,
                &h.pose,
                &options.icp,
                &mut workspace,
            )?;
            let confidence = lcp(&model.index, &cloud.points, &refined.transform, delta);
            Ok((refined.transform, confidence))
        })
        .collect()
}
