//! One labeling round on a cell (Alg. 6, steps 1–5): move the camera through the cell's
//! views with collision-checked jerk-limited motions, capture and detect in each, fuse,
//! register, and project the confident poses back into every view as labeled images.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};

use super::labeling::{
    LabelingOptions, Rivals, SelfLabel, best_explained, depth_agreement_over, project_labels,
};
use crate::camera::{Camera, RgbdFrame};
use crate::cell::Cell;
use crate::dataset::labels::ImageLabels;
use crate::dataset::render_scene::LabeledImage;
use crate::detect::{DetectedInstance, Detector, DetectorInput};
use crate::geometry::Mesh;
use crate::objects::ObjectId;
use crate::perception::multiview::{SurfaceBounds, ViewDetections, fuse_views, register_fused};
use crate::pose::hypotheses::PoseModel;
use crate::render::Renderer;
use crate::robot::Arm;

/// What failed in a round.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RoundError {
    /// A view could not be reached.
    #[error("moving to view {view:?}: {reason}")]
    Motion {
        /// The view.
        view: String,
        /// Why.
        reason: String,
    },
    /// A capture failed.
    #[error("capturing view {view:?}: {reason}")]
    Capture {
        /// The view.
        view: String,
        /// Why.
        reason: String,
    },
    /// The detector failed.
    #[error("detecting in view {view:?}: {reason}")]
    Detect {
        /// The view.
        view: String,
        /// Why.
        reason: String,
    },
    /// Projecting the labels failed.
    #[error("projecting labels: {0}")]
    Render(#[from] crate::render::RenderError),
    /// A stop request ended the round before it finished; it labeled nothing.
    #[error("stopped before the round finished")]
    Stopped,
}

/// What a round gives.
pub struct Round {
    /// Per view in cell order: its name, frame and detections.
    pub views: Vec<(String, RgbdFrame, Vec<DetectedInstance>)>,
    /// Objects whose fused cloud survived cleaning.
    pub fused: usize,
    /// Of those, registered with enough confidence (before the depth check).
    pub registered: usize,
    /// Of those, agreeing with the observed depth (before the class check).
    pub agreeing: usize,
    /// The confident registrations.
    pub labels: Vec<SelfLabel>,
    /// The labeled images, one per view (instance ids in `labels` order from 1).
    pub images: Vec<LabeledImage>,
}

/// The meshes, models and supports a round needs.
pub struct RoundAssets<'a> {
    /// Render meshes by object id.
    pub meshes: &'a BTreeMap<u32, std::sync::Arc<Mesh>>,
    /// Matching models by object id (deterministic matcher budgets).
    pub models: &'a BTreeMap<ObjectId, PoseModel>,
    /// Static geometry that hides objects (table, walls), `T_world_mesh`.
    pub supports: &'a [(std::sync::Arc<Mesh>, nalgebra::Isometry3<f64>)],
}

/// Matching models of every object of `library` for registering fused clouds (see
/// [`labeling_model`]), built in parallel.
///
/// # Errors
/// An object whose model cannot be prepared.
pub fn labeling_models(
    library: &crate::objects::ObjectLibrary,
) -> Result<BTreeMap<ObjectId, PoseModel>, crate::pose::hypotheses::HypothesesError> {
    use rayon::prelude::*;
    library
        .objects()
        .par_iter()
        .map(|o| Ok((o.id, labeling_model(o)?)))
        .collect()
}

/// The matching model of `object` for registering fused clouds: δ scaled to its size and a
/// fixed matcher budget, so that labeling is deterministic.
///
/// # Errors
/// A model that cannot be prepared.
pub fn labeling_model(
    object: &crate::objects::ObjectModel,
) -> Result<PoseModel, crate::pose::hypotheses::HypothesesError> {
    let matcher = crate::pose::super4pcs::Super4pcsOptions {
        time_budget: None,
        max_bases: Some(200),
        ..crate::pose::super4pcs::Super4pcsOptions::for_object_diameter(object.diameter)
    };
    PoseModel::from_object(object, Some(matcher))
}

/// Runs one round: every view of `cell`, in order, with `arm` and `camera`. `stop` set
/// ends it at its next step (after a view, a registration, or a rival's in the class
/// check) with [`RoundError::Stopped`].
///
/// # Errors
/// A view that cannot be reached, a failed capture, detection or projection; a stop.
pub fn label_round(
    cell: &Cell,
    arm: &dyn Arm,
    camera: &mut dyn Camera,
    detector: &dyn Detector,
    assets: &RoundAssets<'_>,
    options: &LabelingOptions,
    stop: &AtomicBool,
) -> Result<Round, RoundError> {
    let stopped = || stop.load(Ordering::Relaxed);
    let mut planner = cell.planner();
    let mut views = Vec::new();
    for view in &cell.views {
        if stopped() {
            return Err(RoundError::Stopped);
        }
        let fail = |reason: String| RoundError::Motion {
            view: view.name.clone(),
            reason,
        };
        let here = arm.state().positions().to_vec();
        let trajectory = cell
            .plan_move(&mut planner, &here, &view.joints)
            .map_err(|e| fail(e.to_string()))?;
        arm.follow(trajectory).map_err(|e| fail(e.to_string()))?;
        let frame = camera.capture().map_err(|e| RoundError::Capture {
            view: view.name.clone(),
            reason: e.to_string(),
        })?;
        let detections = detector
            .detect(&DetectorInput {
                frame: &frame,
                ground_truth: None,
            })
            .map_err(|e| RoundError::Detect {
                view: view.name.clone(),
                reason: e.to_string(),
            })?;
        views.push((view.name.clone(), frame, detections));
    }
    let surface = SurfaceBounds {
        pose: cell.config.surface_pose,
        extent: cell.config.surface.extent,
    };
    let observed: Vec<ViewDetections<'_>> = views
        .iter()
        .map(|(_, frame, detections)| ViewDetections { frame, detections })
        .collect();
    let fused = fuse_views(&observed, &surface, &options.multiview);
    let registered: Vec<SelfLabel> = fused
        .iter()
        .take_while(|_| !stopped())
        .filter_map(|(id, object)| {
            register_fused(assets.models.get(id)?, object, &options.multiview)
        })
        .collect();
    if stopped() {
        return Err(RoundError::Stopped);
    }
    let registered_count = registered.len();
    let mut renderer = Renderer::new();
    let frames: Vec<&RgbdFrame> = views.iter().map(|(_, frame, _)| frame).collect();
    let labels = agreeing_with_depth(&mut renderer, &frames, registered, assets, options)?;
    let agreeing = labels.len();
    let labels = if options.class_check {
        let rivals = Rivals {
            models: assets.models,
            mesh: |id: ObjectId| assets.meshes.get(&id.0).map(|m| m.as_ref()),
            supports: assets.supports,
        };
        best_explained(
            &mut renderer,
            &frames,
            &fused,
            labels,
            &rivals,
            options,
            stop,
        )?
        .ok_or(RoundError::Stopped)?
    } else {
        labels
    };
    let images = views
        .iter()
        .map(|(_, frame, _)| {
            let projected = project(
                &mut renderer,
                frame,
                &labels,
                assets,
                options.unexplained_margin,
            )?;
            Ok(LabeledImage {
                camera_pose: frame.camera_pose,
                rgb: frame.rgb.clone(),
                depth: frame.depth.clone(),
                labels: projected,
            })
        })
        .collect::<Result<_, RoundError>>()?;
    Ok(Round {
        fused: fused.len(),
        registered: registered_count,
        agreeing,
        views,
        labels,
        images,
    })
}

/// The labels whose rendering agrees with the observed depth of all views together (see
/// [`LabelingOptions::min_depth_agreement`]).
fn agreeing_with_depth(
    renderer: &mut Renderer,
    frames: &[&RgbdFrame],
    labels: Vec<SelfLabel>,
    assets: &RoundAssets<'_>,
    options: &LabelingOptions,
) -> Result<Vec<SelfLabel>, RoundError> {
    let totals = depth_agreement_over(
        renderer,
        frames,
        &labels,
        |id| assets.meshes.get(&id.0).map(|m| m.as_ref()),
        assets.supports,
        options.agreement_distance,
    )?;
    Ok(labels
        .into_iter()
        .zip(totals)
        .filter(|(label, (agree, compared))| {
            let kept =
                *compared > 0 && *agree as f64 >= options.min_depth_agreement * *compared as f64;
            tracing::debug!(
                "object {}: depth agrees on {agree} of {compared} rendered pixels{}",
                label.object_id.0,
                if kept { "" } else { ", dropped" }
            );
            kept
        })
        .map(|(l, _)| l)
        .collect())
}

/// `labels` projected into `frame` (see [`project_labels`]).
///
/// # Errors
/// A pose the renderer refuses.
pub fn project(
    renderer: &mut Renderer,
    frame: &RgbdFrame,
    labels: &[SelfLabel],
    assets: &RoundAssets<'_>,
    unexplained_margin: f64,
) -> Result<ImageLabels, RoundError> {
    Ok(project_labels(
        renderer,
        frame,
        labels,
        |id| assets.meshes.get(&id.0).map(|m| m.as_ref()),
        assets.supports,
        unexplained_margin,
    )?)
}
