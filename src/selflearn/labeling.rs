//! Multi-view self-labeling (Alg. 6, steps 2–5): the objects' world poses from every view
//! ([`crate::perception::multiview`]: detections fused per object and registered), kept where
//! their depth agrees with the views and no other object explains them better, and projected
//! back into every view as boxes and masks, including the views where the detector missed the
//! object.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::Isometry3;

use crate::camera::RgbdFrame;
use crate::dataset::labels::{ImageLabels, LabelInstance, Listed, UNLABELED_CLASS, label_image};
use crate::geometry::Mesh;
use crate::objects::ObjectId;
use crate::perception::multiview::{
    Fit, FusedObject, MultiViewOptions, WorldPose, register_candidates,
};
use crate::pose::hypotheses::PoseModel;
use crate::render::SUPPORT_INSTANCE;
use crate::render::{Instance, RenderError, Renderer};

/// A confident world pose becomes a self-label.
pub type SelfLabel = WorldPose;

/// Options of the labeling.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelingOptions {
    /// The multi-view estimate the labels come from.
    pub multiview: MultiViewOptions,
    /// …and when, over every view, this fraction of its rendered visible pixels with a depth
    /// return agree with the observed depth within `agreement_distance`. Default 0.6: a
    /// wrong model fitted to a misdetected blob sticks out of the real object's depth.
    pub min_depth_agreement: f64,
    /// See `min_depth_agreement`, m. Default 1 cm.
    pub agreement_distance: f64,
    /// A label is kept only when no other object's model, registered to the same fused
    /// cloud, explains the views better (see [`best_explained`]). Default on: it is what
    /// catches a look-alike the detector names in several views.
    pub class_check: bool,
    /// Poses of each model the class check scores: its best this many Super4PCS hypotheses
    /// (clustered), each refined by ICP. Default 5: a flat or partly seen object fits its
    /// cloud equally well in several places, and only the depth of the views tells them
    /// apart.
    pub class_check_fits: usize,
    /// A pixel whose observed depth is this much nearer than every rendered label and support
    /// shows an unlabeled object (see [`project_labels`]), m. Default 1.5 cm: clear of the
    /// sensor's noise at working distance.
    pub unexplained_margin: f64,
}

impl Default for LabelingOptions {
    fn default() -> Self {
        LabelingOptions {
            multiview: MultiViewOptions::default(),
            min_depth_agreement: 0.6,
            agreement_distance: 0.01,
            class_check: true,
            class_check_fits: 5,
            unexplained_margin: 0.015,
        }
    }
}

/// Renders the depth and instance ids of `labels` (instance `i + 1` for `labels[i]`; those
/// without a mesh left out) and of `supports` from `frame`'s camera; returns the labels'
/// instances in that camera.
fn render_labels<'m>(
    renderer: &mut Renderer,
    frame: &RgbdFrame,
    labels: &[SelfLabel],
    mesh: impl Fn(ObjectId) -> Option<&'m Mesh>,
    supports: &[(std::sync::Arc<Mesh>, Isometry3<f64>)],
) -> Result<Vec<LabelInstance<'m>>, RenderError> {
    let to_cam = frame.camera_pose.inverse();
    let instances: Vec<LabelInstance<'m>> = labels
        .iter()
        .enumerate()
        .filter_map(|(i, l)| {
            Some(LabelInstance {
                mesh: mesh(l.object_id)?,
                pose: to_cam * l.pose,
                instance: i as u16 + 1,
                obj_id: l.object_id.0,
            })
        })
        .collect();
    let mut scene: Vec<Instance<'_>> = instances
        .iter()
        .map(|l| Instance::new(l.mesh, l.pose, l.instance))
        .collect();
    scene.extend(
        supports
            .iter()
            .map(|(m, pose)| Instance::new(m, to_cam * pose, SUPPORT_INSTANCE)),
    );
    renderer.render_depth(&frame.intrinsics, &scene, None)?;
    Ok(instances)
}

/// Renders `labels` (and `supports`) into `frame`'s view and counts, per label, its visible
/// pixels with a depth return and those whose observed depth agrees with the rendered one
/// within `distance`: `(agreeing, compared)` per label, in order.
///
/// # Errors
/// A pose the renderer refuses.
pub fn depth_agreement<'m>(
    renderer: &mut Renderer,
    frame: &RgbdFrame,
    labels: &[SelfLabel],
    mesh: impl Fn(ObjectId) -> Option<&'m Mesh>,
    supports: &[(std::sync::Arc<Mesh>, Isometry3<f64>)],
    distance: f64,
) -> Result<Vec<(u64, u64)>, RenderError> {
    render_labels(renderer, frame, labels, mesh, supports)?;
    let mut counts = vec![(0u64, 0u64); labels.len()];
    let to_m = frame.intrinsics.depth_scale / 1000.0;
    for ((&id, &rendered), &observed) in renderer
        .ids()
        .iter()
        .zip(renderer.depth())
        .zip(&frame.depth)
    {
        let Some(c) = (id as usize).checked_sub(1).and_then(|i| counts.get_mut(i)) else {
            continue;
        };
        if observed == 0 {
            continue;
        }
        c.1 += 1;
        if (f64::from(observed) * to_m - f64::from(rendered)).abs() <= distance {
            c.0 += 1;
        }
    }
    Ok(counts)
}

/// [`depth_agreement`] summed over `frames`: `(agreeing, compared)` per label, in order.
///
/// # Errors
/// A pose the renderer refuses.
pub fn depth_agreement_over<'m>(
    renderer: &mut Renderer,
    frames: &[&RgbdFrame],
    labels: &[SelfLabel],
    mesh: impl Fn(ObjectId) -> Option<&'m Mesh> + Copy,
    supports: &[(std::sync::Arc<Mesh>, Isometry3<f64>)],
    distance: f64,
) -> Result<Vec<(u64, u64)>, RenderError> {
    let mut totals = vec![(0u64, 0u64); labels.len()];
    for frame in frames {
        let counts = depth_agreement(renderer, frame, labels, mesh, supports, distance)?;
        for (t, c) in totals.iter_mut().zip(counts) {
            t.0 += c.0;
            t.1 += c.1;
        }
    }
    Ok(totals)
}

/// What [`best_explained`] compares a label's object with.
pub struct Rivals<'a, 'm, M: Fn(ObjectId) -> Option<&'m Mesh> + Copy> {
    /// Every object that could be there, by id (registered to the label's fused cloud).
    pub models: &'a BTreeMap<ObjectId, PoseModel>,
    /// Render meshes by id.
    pub mesh: M,
    /// Static geometry that hides objects, `T_world_mesh`.
    pub supports: &'a [(std::sync::Arc<Mesh>, Isometry3<f64>)],
}

/// The labels whose object explains the views best. A pose is scored by its confidence on
/// the fused cloud times its depth agreement over `frames` (the fraction of its rendered
/// pixels the observed depth confirms, the other labels rendered beside it). Each label's
/// object and every other object's model are fitted to the label's cloud in several poses
/// ([`LabelingOptions::class_check_fits`]); the label is dropped when another object's best
/// pose scores higher than its own object's best, and otherwise kept at that best pose.
///
/// Why both factors: the LCP alone favours a model larger than the object (it covers every
/// observed point and more), the depth agreement alone one that is smaller (all of it lies
/// on the observed surface). A look-alike that the detector names in several views passes
/// either check on its own, but seldom fits as well as the object that is really there.
/// Why several poses: a flat object seen in part (a book lying down) explains every point
/// of its cloud wherever it slides in the plane, and the matcher's best LCP picks one of
/// those poses at random; only the views' depth tells where it really lies.
///
/// The check registers every rival and takes most of a round; `stop` set (by a session's
/// stop request) ends it before the next registration, and it returns `None`.
///
/// # Errors
/// A pose the renderer refuses.
pub fn best_explained<'m, M: Fn(ObjectId) -> Option<&'m Mesh> + Copy + Sync>(
    renderer: &mut Renderer,
    frames: &[&RgbdFrame],
    fused: &BTreeMap<ObjectId, FusedObject>,
    labels: Vec<SelfLabel>,
    rivals: &Rivals<'_, 'm, M>,
    options: &LabelingOptions,
    stop: &AtomicBool,
) -> Result<Option<Vec<SelfLabel>>, RenderError> {
    use rayon::prelude::*;
    let mut scene = labels.clone();
    let mut kept = Vec::with_capacity(labels.len());
    for (i, label) in labels.iter().enumerate() {
        let Some(object) = fused.get(&label.object_id) else {
            continue;
        };
        // Every model's poses on this cloud, the label's own object's first.
        let fits: Vec<(ObjectId, Vec<Fit>)> = rivals
            .models
            .par_iter()
            .filter(|_| !stop.load(Ordering::Relaxed))
            .filter_map(|(id, model)| {
                let fits = register_candidates(
                    model,
                    &object.cloud,
                    options.class_check_fits,
                    &options.multiview,
                )
                .ok()?;
                Some((*id, fits))
            })
            .collect();
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let mut best_of = |id: ObjectId,
                           poses: &[Fit],
                           floor: f64|
         -> Result<Option<(SelfLabel, f64)>, RenderError> {
            let mut best: Option<(SelfLabel, f64)> = None;
            for &(pose, confidence) in poses {
                // The depth agreement is at most 1: a pose whose confidence does not beat
                // the floor cannot win and is not rendered.
                if confidence <= floor.max(best.map_or(0.0, |b| b.1)) {
                    continue;
                }
                scene[i] = SelfLabel {
                    object_id: id,
                    pose,
                    confidence,
                    views_fused: label.views_fused,
                };
                let score = explained_score(renderer, frames, &scene, i, rivals, options)?;
                if score > floor && best.is_none_or(|b| score > b.1) {
                    best = Some((scene[i], score));
                }
            }
            Ok(best)
        };
        let mut own_poses = vec![(label.pose, label.confidence)];
        if let Some((_, poses)) = fits.iter().find(|(id, _)| *id == label.object_id) {
            own_poses.extend(poses.iter().copied());
        }
        let (own, own_score) = best_of(label.object_id, &own_poses, 0.0)?.unwrap_or((*label, 0.0));
        tracing::debug!(
            "object {}: scores {own_score:.3} at its best of {} poses (confidence {:.3})",
            label.object_id.0,
            own_poses.len(),
            own.confidence
        );
        let mut beaten = false;
        for (id, poses) in fits.iter().filter(|(id, _)| *id != label.object_id) {
            let Some((_, rival_score)) = best_of(*id, poses, own_score)? else {
                continue;
            };
            tracing::debug!(
                "object {}: dropped, object {} explains its views better ({rival_score:.3})",
                label.object_id.0,
                id.0
            );
            beaten = true;
            break;
        }
        // Later labels are scored beside this one's best pose; a dropped one too, since
        // something is there and hides what lies behind it.
        scene[i] = own;
        if !beaten {
            kept.push(own);
        }
    }
    Ok(Some(kept))
}

/// The score of `scene[i]`: its confidence times its depth agreement over `frames`, the
/// rest of `scene` rendered beside it.
fn explained_score<'m, M: Fn(ObjectId) -> Option<&'m Mesh> + Copy>(
    renderer: &mut Renderer,
    frames: &[&RgbdFrame],
    scene: &[SelfLabel],
    i: usize,
    rivals: &Rivals<'_, 'm, M>,
    options: &LabelingOptions,
) -> Result<f64, RenderError> {
    let (agree, compared) = depth_agreement_over(
        renderer,
        frames,
        scene,
        rivals.mesh,
        rivals.supports,
        options.agreement_distance,
    )?[i];
    Ok(scene[i].confidence * agree as f64 / compared.max(1) as f64)
}

/// Step 5: the labels of `labels` in a frame seen from `camera_pose`: each object rendered
/// at its self-labeled pose (`mesh` by object id), visible where it is the nearest of them
/// (and of `supports`), instance ids in `labels` order from 1. Pixels whose observed depth
/// is more than `unexplained_margin` in front of everything rendered show an object nobody
/// labeled: their class is [`UNLABELED_CLASS`], so that training neither learns them as
/// background nor as any object.
///
/// # Errors
/// A pose the renderer refuses.
pub fn project_labels<'m>(
    renderer: &mut Renderer,
    frame: &RgbdFrame,
    labels: &[SelfLabel],
    mesh: impl Fn(ObjectId) -> Option<&'m Mesh>,
    supports: &[(std::sync::Arc<Mesh>, Isometry3<f64>)],
    unexplained_margin: f64,
) -> Result<ImageLabels, RenderError> {
    let instances = render_labels(renderer, frame, labels, mesh, supports)?;
    let visible = renderer.ids().to_vec();
    let unexplained = unexplained_foreground(renderer.depth(), frame, unexplained_margin);
    let mut image = label_image(
        renderer,
        &frame.intrinsics,
        &instances,
        &visible,
        &frame.depth,
        Listed::Seen,
    )?;
    for (class, _) in image
        .class
        .iter_mut()
        .zip(&unexplained)
        .filter(|(_, u)| **u)
    {
        *class = UNLABELED_CLASS;
    }
    Ok(image)
}

/// Pixels whose observed depth is nearer than the rendered labels and supports (`rendered`,
/// m, 0 where nothing was drawn) by more than `margin`: a surface in front of everything the
/// labels explain — an object that was not labeled, or one that hides a label.
fn unexplained_foreground(rendered: &[f32], frame: &RgbdFrame, margin: f64) -> Vec<bool> {
    let to_m = frame.intrinsics.depth_scale / 1000.0;
    rendered
        .iter()
        .zip(&frame.depth)
        .map(|(&r, &observed)| {
            observed > 0 && (r <= 0.0 || f64::from(observed) * to_m < f64::from(r) - margin)
        })
        .collect()
}
