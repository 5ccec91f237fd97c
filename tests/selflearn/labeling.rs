//! Multi-view self-labeling on the built-in cell: detections of several views fused per
//! object, registered, and projected back into every view give boxes that match the
//! simulator's truth — also in a view whose detections were all withheld; a look-alike named
//! in place of the real object is dropped by the class check.

use physcell::physics::CellPhysics;
use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};

use crate::common::builtin_world as fixture;
use physcell::camera::RgbdFrame;
use physcell::dataset::labels::UNLABELED_CLASS;
use physcell::dataset::render_scene::LabeledImage;
use physcell::detect::{DetectedInstance, Detector, DetectorInput};
use physcell::eval::average_precision::iou;
use physcell::objects::ObjectId;
use physcell::perception::multiview::{
    FusedObject, MultiViewOptions, SurfaceBounds, ViewDetections, fuse_views, register_fused,
};
use physcell::physics::PhysicsWorld;
use physcell::pose::hypotheses::PoseModel;
use physcell::render::Renderer;
use physcell::selflearn::labeling::{
    LabelingOptions, Rivals, SelfLabel, best_explained, depth_agreement_over, project_labels,
};
use physcell::selflearn::round::{labeling_model, labeling_models};
use physcell::sim::drop::{DropSpec, random_drop, sim_scene};
use physcell::sim::mask_detector::SimMaskDetector;
use physcell::sim::scene::SimScene;
use physcell::sim::scene::WorldLighting;
use std::sync::atomic::AtomicBool;

fn mask_iou(a: &[u8], b: &[u8]) -> f64 {
    let (mut inter, mut union) = (0u64, 0u64);
    for (&x, &y) in a.iter().zip(b) {
        inter += u64::from(x > 0 && y > 0);
        union += u64::from(x > 0 || y > 0);
    }
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

/// A world seen from each view of the built-in cell, with the simulator's visible masks as
/// the detections of every view.
struct Observed {
    world: SimScene,
    images: Vec<LabeledImage>,
    frames: Vec<RgbdFrame>,
    detections: Vec<Vec<DetectedInstance>>,
}

/// A drop of 4 objects (seed 5), observed (see [`observe`]).
fn observed_drop() -> Observed {
    let f = fixture();
    let supports = f.cell.supports();
    let mut physics = PhysicsWorld::new(&supports, f.cell.physics_options());
    let spec = DropSpec {
        surface_pose: f.cell.config.surface_pose,
        extent: f.cell.config.surface.extent,
        drop_height: 0.15,
    };
    let placements =
        random_drop(&f.set, &mut physics, &spec, 4, &mut crate::common::rng(5)).unwrap();
    observe(sim_scene(
        &f.set,
        &placements,
        &supports,
        WorldLighting::constant(&spec.surface_pose),
    ))
}

/// `world` seen from each view of the built-in cell with sensor noise, the simulator's
/// visible masks as the detections of every view.
fn observe(world: SimScene) -> Observed {
    let f = fixture();
    let detector = SimMaskDetector::new(Arc::new(RwLock::new(world.clone())), 500);
    let images = crate::common::render_views(&f.cell, &world, &world.lighting);
    let frames: Vec<RgbdFrame> = images
        .iter()
        .enumerate()
        .map(|(i, im)| im.to_frame(&f.cell.config.camera, i as u64))
        .collect();
    let detections = frames
        .iter()
        .map(|frame| {
            detector
                .detect(&DetectorInput {
                    frame,
                    ground_truth: None,
                })
                .unwrap()
        })
        .collect();
    Observed {
        world,
        images,
        frames,
        detections,
    }
}

/// One object resting alone at `pose` on the built-in cell's table, observed (see
/// [`observe`]).
fn observe_alone(object_id: ObjectId, pose: nalgebra::Isometry3<f64>) -> Observed {
    let f = fixture();
    let placements = [physcell::sim::drop::Placement {
        object_id,
        pose,
        resting: true,
    }];
    let lighting = WorldLighting::constant(&f.cell.config.surface_pose);
    observe(sim_scene(&f.set, &placements, &f.cell.supports(), lighting))
}

/// Step 3 on the built-in cell: the detections of each frame fused per object.
fn fuse(
    frames: &[RgbdFrame],
    detections: &[Vec<DetectedInstance>],
    options: &MultiViewOptions,
) -> BTreeMap<ObjectId, FusedObject> {
    let f = fixture();
    let views: Vec<ViewDetections<'_>> = frames
        .iter()
        .zip(detections)
        .map(|(frame, detections)| ViewDetections { frame, detections })
        .collect();
    let surface = SurfaceBounds {
        pose: f.cell.config.surface_pose,
        extent: f.cell.config.surface.extent,
    };
    fuse_views(&views, &surface, options)
}

#[test]
fn fused_views_give_labels_that_match_the_truth_in_every_view() {
    let f = fixture();
    let Observed {
        world,
        images,
        frames,
        mut detections,
    } = observed_drop();
    // The detector "fails" in the first view: none of its detections are given.
    detections[0].clear();
    let options = LabelingOptions::default();
    let fused = fuse(&frames, &detections, &options.multiview);
    assert!(!fused.is_empty());
    let labels: Vec<_> = fused
        .iter()
        .filter_map(|(id, object)| {
            let model = labeling_model(f.library.get(*id).unwrap()).unwrap();
            register_fused(&model, object, &options.multiview)
        })
        .collect();
    assert!(
        labels.len() * 2 >= fused.len(),
        "{} of {} fused objects registered confidently",
        labels.len(),
        fused.len()
    );

    let mut render = Renderer::new();
    let (mut kept, mut good, mut first_view) = (0usize, 0usize, 0usize);
    let mut mask_ious = Vec::new();
    for (v, frame) in frames.iter().enumerate() {
        let projected = project_labels(
            &mut render,
            frame,
            &labels,
            |id| f.set.meshes.get(&id).map(|m| m.as_ref()),
            &world.supports,
            options.unexplained_margin,
        )
        .unwrap();
        for label in projected
            .instances
            .iter()
            .filter(|l| l.info.px_count_visib >= 500)
        {
            let Some(truth) = images[v]
                .labels
                .instances
                .iter()
                .find(|t| t.obj_id == label.obj_id)
            else {
                continue;
            };
            kept += 1;
            first_view += usize::from(v == 0);
            let box_iou = iou(
                label.info.bbox_visib.map(i64::from),
                truth.info.bbox_visib.map(i64::from),
            );
            good += usize::from(box_iou >= 0.5);
            mask_ious.push(mask_iou(&label.mask_visib, &truth.mask_visib));
        }
    }
    assert!(first_view > 0, "labels reach the view without detections");
    let fraction = good as f64 / kept as f64;
    let mean_mask = mask_ious.iter().sum::<f64>() / mask_ious.len() as f64;
    eprintln!(
        "{good} of {kept} labels with box IoU ≥ 0.5 ({fraction:.3}); mean mask IoU {mean_mask:.3}"
    );
    assert!(
        fraction >= 0.95,
        "{good} of {kept} labels with box IoU ≥ 0.5"
    );
    assert!(mean_mask >= 0.7, "mean mask IoU {mean_mask:.3}");

    // An object left out of the labels is marked as unlabeled foreground, not background,
    // and the table stays background.
    let (left_out, rest) = labels.split_first().unwrap();
    let (mut out_px, mut out_marked, mut bg_px, mut bg_marked) = (0u64, 0u64, 0u64, 0u64);
    for (v, frame) in frames.iter().enumerate() {
        let projected = project_labels(
            &mut render,
            frame,
            rest,
            |id| f.set.meshes.get(&id).map(|m| m.as_ref()),
            &world.supports,
            options.unexplained_margin,
        )
        .unwrap();
        for (&truth, &class) in images[v].labels.class.iter().zip(&projected.class) {
            if u32::from(truth) == left_out.object_id.0 {
                out_px += 1;
                out_marked += u64::from(class == UNLABELED_CLASS);
            } else if truth == 0 {
                bg_px += 1;
                bg_marked += u64::from(class == UNLABELED_CLASS);
            }
        }
    }
    assert!(out_px > 0);
    eprintln!(
        "left-out object: {out_marked} of {out_px} pixels unlabeled; background: {bg_marked} of {bg_px}"
    );
    assert!(
        out_marked as f64 >= 0.8 * out_px as f64,
        "{out_marked} of {out_px} pixels of the left-out object marked"
    );
    assert!(
        (bg_marked as f64) <= 0.01 * bg_px as f64,
        "{bg_marked} of {bg_px} background pixels marked"
    );
}

/// The baseball alone on the table, seen from every view of the cell with sensor noise, its
/// simulator masks as the detections: (fused cloud, its pose model, the true pose).
fn observed_baseball() -> (FusedObject, PoseModel, nalgebra::Isometry3<f64>) {
    let f = fixture();
    let ball = f.library.by_name("rawlings_baseball").unwrap();
    let mesh = &f.set.meshes[&ball.id];
    let lowest = mesh.positions.iter().map(|p| p[2]).fold(f32::MAX, f32::min);
    let pose = f.cell.config.surface_pose
        * nalgebra::Isometry3::translation(0.03, -0.05, -f64::from(lowest));
    let observed = observe_alone(ball.id, pose);
    let mut fused = fuse(
        &observed.frames,
        &observed.detections,
        &MultiViewOptions::default(),
    );
    let model = labeling_model(ball).unwrap();
    (fused.remove(&ball.id).unwrap(), model, pose)
}

#[test]
fn a_small_round_object_is_labeled_although_its_fused_cloud_is_noisier_than_its_delta() {
    // The matcher's δ scales with the object: 2.3 mm for the 7 cm baseball, below the noise
    // of a cloud fused from five noisy views. The confidence counts points within 5 mm.
    let (fused, model, truth) = observed_baseball();
    let options = LabelingOptions::default();
    let label =
        register_fused(&model, &fused, &options.multiview).expect("the baseball is labeled");
    let off = (label.pose.translation.vector - truth.translation.vector).norm();
    eprintln!(
        "baseball: {} points from {} views, confidence {:.3}, {:.1} mm off",
        fused.cloud.len(),
        fused.views.len(),
        label.confidence,
        off * 1000.0
    );
    assert!(off <= 0.005, "baseball centre {:.1} mm off", off * 1000.0);
    // With the matcher's own δ the same fit explains too little of the cloud to be kept.
    let strict = MultiViewOptions {
        confidence_distance: 0.0,
        ..options.multiview
    };
    assert!(
        register_fused(&model, &fused, &strict).is_none(),
        "the δ-scaled confidence alone would keep it"
    );
}

#[test]
fn a_labeling_round_appends_a_valid_bop_scene_with_its_provenance() {
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().to_str().unwrap();
    let run = || {
        let (code, stdout, err) = crate::common::physcell(&[
            "selflearn",
            "label",
            "--detector",
            "sim-mask",
            "--objects",
            "3",
            "--seed",
            "2",
            "--out",
            dir,
            "--json",
        ]);
        assert_eq!(code, 0, "{err}");
        serde_json::from_str::<serde_json::Value>(&stdout).unwrap()
    };
    let first = run();
    assert!(first["labels"].as_u64().unwrap() > 0, "{first}");
    assert!(
        first["box_iou_50_fraction"].as_f64().unwrap() >= 0.95,
        "{first}"
    );
    // A second round appends the next scene; the folder stays a valid BOP dataset.
    let second = run();
    assert!(
        second["scene"].as_str().unwrap().ends_with("train/000001"),
        "{second}"
    );
    let (code, stdout, err) = crate::common::physcell(&["dataset", "check", dir, "--json"]);
    assert_eq!(code, 0, "{stdout}{err}");
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.path().join("train/000000/scene_meta.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(meta["self_labeled"], true);
    assert_eq!(meta["views"].as_array().unwrap().len(), 5);
    assert!(meta["labels"][0]["confidence"].as_f64().unwrap() >= 0.6);
}

#[test]
fn a_look_alike_named_in_place_of_the_object_is_dropped_by_the_class_check() {
    let f = fixture();
    let Observed {
        world,
        frames,
        detections,
        ..
    } = observed_drop();
    let options = LabelingOptions::default();
    let fused = fuse(&frames, &detections, &options.multiview);
    let models = labeling_models(&f.library).unwrap();
    let labels: Vec<SelfLabel> = fused
        .iter()
        .filter_map(|(id, object)| register_fused(&models[id], object, &options.multiview))
        .collect();
    assert!(labels.len() >= 2, "{} labels", labels.len());
    let frame_refs: Vec<_> = frames.iter().collect();
    let mesh = |id: ObjectId| f.set.meshes.get(&id).map(|m| m.as_ref());
    let rivals = Rivals {
        models: &models,
        mesh,
        supports: &world.supports,
    };
    let mut render = Renderer::new();

    // The class check of the true labels, with or without a stop request.
    let mut check_true_labels = |stop: bool| {
        best_explained(
            &mut render,
            &frame_refs,
            &fused,
            labels.clone(),
            &rivals,
            &options,
            &AtomicBool::new(stop),
        )
        .unwrap()
    };
    // The true classes: most of them explain their views best.
    let kept = check_true_labels(false).unwrap();
    eprintln!("{} of {} true labels kept", kept.len(), labels.len());
    assert!(
        kept.len() * 2 >= labels.len(),
        "{} of {} true labels kept",
        kept.len(),
        labels.len()
    );
    // A stop request ends the check with no verdict, not a partial one.
    assert!(
        check_true_labels(true).is_none(),
        "a stopped check returned labels"
    );

    // The hardest look-alike of the first object: an object not in the world whose model,
    // fitted to that object's cloud, passes the LCP and depth checks with the best score.
    let in_world: Vec<u32> = world.objects.iter().map(|o| o.object_id).collect();
    let real = labels[0];
    let cloud = &fused[&real.object_id];
    let look_alike = models
        .iter()
        .filter(|(id, _)| !in_world.contains(&id.0))
        .filter_map(|(id, _)| {
            let mut wrong = labels.clone();
            wrong[0] = SelfLabel {
                object_id: *id,
                ..register_fused(&models[id], cloud, &options.multiview)?
            };
            let (agree, compared) = depth_agreement_over(
                &mut render,
                &frame_refs,
                &wrong,
                mesh,
                &world.supports,
                options.agreement_distance,
            )
            .unwrap()[0];
            let agreement = agree as f64 / compared.max(1) as f64;
            (agreement >= options.min_depth_agreement)
                .then_some((wrong[0].confidence * agreement, wrong))
        })
        .max_by(|a, b| a.0.total_cmp(&b.0));
    let (_, wrong) = look_alike.expect("some look-alike passes the LCP and depth checks");
    let named = wrong[0].object_id;
    // The detector named it in every view where it saw the real object.
    let mut fused_wrong = fused.clone();
    let cloud = fused_wrong.remove(&real.object_id).unwrap();
    fused_wrong.insert(named, cloud);
    let kept = best_explained(
        &mut render,
        &frame_refs,
        &fused_wrong,
        wrong.clone(),
        &rivals,
        &options,
        &AtomicBool::new(false),
    )
    .unwrap()
    .unwrap();
    assert!(
        kept.iter().all(|l| l.object_id != named),
        "object {} labeled as {} (not in the world {in_world:?})",
        real.object_id.0,
        named.0
    );
}

/// The joke book lying flat alone on the table, seen from every view, detected in every
/// view as the pencils, and only where its top lies in a pencil-box-sized patch off its
/// centre (as a detector segments part of a large flat object): (world, frames,
/// detections).
fn book_seen_in_part_as_pencils() -> (SimScene, Vec<RgbdFrame>, Vec<Vec<DetectedInstance>>) {
    let f = fixture();
    let book = f.library.by_name("laugh_out_loud_joke_book").unwrap();
    let pencils = f.library.by_name("ticonderoga_12_pencils").unwrap();
    let mesh = &f.set.meshes[&book.id];
    // Its 10 mm thickness is the model's y: turned to lie on its largest face.
    let lowest = mesh.positions.iter().map(|p| p[1]).fold(f32::MAX, f32::min);
    let pose = f.cell.config.surface_pose
        * nalgebra::Isometry3::translation(0.02, 0.0, -f64::from(lowest))
        * nalgebra::Isometry3::rotation(nalgebra::Vector3::x() * std::f64::consts::FRAC_PI_2);
    let observed = observe_alone(book.id, pose);
    // The patch of its top, in the book's frame (x by z): 4 × 12 cm, next to one corner.
    let lo = mesh
        .positions
        .iter()
        .fold([f32::MAX; 2], |lo, p| [lo[0].min(p[0]), lo[1].min(p[2])]);
    let (x0, z0) = (f64::from(lo[0]) + 0.01, f64::from(lo[1]) + 0.01);
    let in_patch = |p: nalgebra::Point3<f64>| {
        let q = pose.inverse() * p;
        (x0..x0 + 0.04).contains(&q.x) && (z0..z0 + 0.12).contains(&q.z)
    };
    let detections = observed
        .frames
        .iter()
        .zip(&observed.detections)
        .map(|(frame, found)| {
            let k = &frame.intrinsics;
            found
                .iter()
                .filter_map(|d| {
                    let physcell::detect::Detection::Mask(mask) = &d.detection else {
                        return None;
                    };
                    let width = k.width as usize;
                    let patch: Vec<bool> = mask
                        .iter()
                        .enumerate()
                        .map(|(p, &m)| {
                            let z = f64::from(frame.depth[p]) * k.depth_scale / 1000.0;
                            let (u, v) = ((p % width) as f64 + 0.5, (p / width) as f64 + 0.5);
                            let camera = nalgebra::Point3::new(
                                (u - k.cx) * z / k.fx,
                                (v - k.cy) * z / k.fy,
                                z,
                            );
                            m && z > 0.0 && in_patch(frame.camera_pose * camera)
                        })
                        .collect();
                    (patch.iter().filter(|&&m| m).count() > 200).then(|| DetectedInstance {
                        object_id: pencils.id,
                        detection: physcell::detect::Detection::Mask(patch),
                        ..d.clone()
                    })
                })
                .collect()
        })
        .collect();
    (observed.world, observed.frames, detections)
}

#[test]
fn a_flat_object_seen_in_part_and_named_as_another_is_dropped_by_the_class_check() {
    // The pencils' box (larger than the book) explains the patch of the book's top as well
    // as the book does; the book's model could slide anywhere the patch stays on its top.
    // The views' depth tells them apart: the pencils' box overhangs the book.
    let f = fixture();
    let (world, frames, detections) = book_seen_in_part_as_pencils();
    let options = LabelingOptions::default();
    let fused = fuse(&frames, &detections, &options.multiview);
    let models = labeling_models(&f.library).unwrap();
    let pencils = f.library.by_name("ticonderoga_12_pencils").unwrap().id;
    let label = register_fused(&models[&pencils], &fused[&pencils], &options.multiview)
        .expect("the pencils' box explains the patch");
    let frame_refs: Vec<_> = frames.iter().collect();
    let rivals = Rivals {
        models: &models,
        mesh: |id: ObjectId| f.set.meshes.get(&id).map(|m| m.as_ref()),
        supports: &world.supports,
    };
    let check = |options: &LabelingOptions| {
        best_explained(
            &mut Renderer::new(),
            &frame_refs,
            &fused,
            vec![label],
            &rivals,
            options,
            &AtomicBool::new(false),
        )
        .unwrap()
        .unwrap()
    };
    eprintln!(
        "pencils on {} fused points from {} views, confidence {:.3}",
        fused[&pencils].cloud.len(),
        fused[&pencils].views.len(),
        label.confidence
    );
    assert!(check(&options).is_empty(), "the pencils label was kept");
}
