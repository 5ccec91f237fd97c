//! `physcell selflearn label`: one self-labeling round on the simulated cell, appended to a
//! BOP dataset, with the labels' quality against the simulator's truth.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};
use rayon::prelude::*;
use serde_json::json;

use physcell::cell::Cell;
use physcell::daemon::backend::SimBackend;
use physcell::dataset::labels::ImageLabels;
use physcell::dataset::scene_folder::{finished_scenes, write_scene};
use physcell::detect::average_precision::iou;
use physcell::detect::sim_mask::open_live_detector;
use physcell::pose::hypotheses::PoseModel;
use physcell::pose::super4pcs::Super4pcsOptions;
use physcell::render::Renderer;
use physcell::selflearn::labeling::{LabelingOptions, SelfLabel};
use physcell::selflearn::round::{RoundAssets, label_round, project};
use physcell::world::objects::ObjectId;

#[derive(Debug, Subcommand)]
pub enum SelflearnCommand {
    /// Drop objects in the simulated cell, run one labeling round through every view and
    /// append its self-labeled images to a BOP dataset (`OUT/train/NNNNNN`).
    Label(LabelArgs),
}

#[derive(Debug, Args)]
pub struct LabelArgs {
    /// Cell description.
    #[arg(long, default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Detector (default: the cell's `[daemon] detector`): `onnx:PATH` or `sim-mask`.
    #[arg(long)]
    detector: Option<String>,
    /// Objects dropped.
    #[arg(long, default_value_t = 4)]
    objects: usize,
    /// Seed of the drop and the sensor noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Detections below this score are not fused.
    #[arg(long, default_value_t = 0.5)]
    min_score: f64,
    /// Registrations below this LCP are not labeled.
    #[arg(long, default_value_t = 0.6)]
    min_confidence: f64,
    /// Objects detected in fewer views are not labeled.
    #[arg(long, default_value_t = 2)]
    min_views: usize,
    /// Dataset root (created with its `models/` when new).
    #[arg(long)]
    out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(command: SelflearnCommand) -> anyhow::Result<i32> {
    match command {
        SelflearnCommand::Label(args) => label(args),
    }
}

/// Matching models of every library object, with a fixed matcher budget (deterministic).
fn models(
    library: &physcell::world::objects::ObjectLibrary,
) -> anyhow::Result<BTreeMap<ObjectId, PoseModel>> {
    library
        .objects()
        .par_iter()
        .map(|o| {
            let matcher = Super4pcsOptions {
                time_budget: None,
                max_bases: Some(200),
                ..Super4pcsOptions::for_object_diameter(o.diameter)
            };
            Ok((o.id, PoseModel::from_object(o, Some(matcher))?))
        })
        .collect()
}

fn label(args: LabelArgs) -> anyhow::Result<i32> {
    let started = Instant::now();
    let cell = Cell::load(&args.cell)?;
    let backend = SimBackend::start(&cell, args.objects, args.seed)?;
    let spec = args
        .detector
        .clone()
        .unwrap_or(cell.config.daemon.detector.clone());
    let detector = open_live_detector(&spec, Some(backend.scene.clone()))
        .with_context(|| format!("detector {spec:?}"))?;
    let mut camera = backend.camera(&cell, 30.0, args.seed);
    let models = models(&backend.library)?;
    let scene = backend
        .scene
        .read()
        .map_err(|_| anyhow::anyhow!("scene lock poisoned"))?
        .clone();
    let assets = RoundAssets {
        meshes: &backend.meshes,
        models: &models,
        supports: &scene.supports,
    };
    let options = LabelingOptions {
        min_detection_score: args.min_score,
        min_confidence: args.min_confidence,
        min_views: args.min_views,
        ..LabelingOptions::default()
    };
    let round = label_round(
        &cell,
        backend.arm.as_ref(),
        camera.as_mut(),
        detector.as_ref(),
        &assets,
        &options,
    )?;
    // The simulator's truth, projected the same way, to grade the labels.
    let truth: Vec<SelfLabel> = scene
        .objects
        .iter()
        .map(|o| SelfLabel {
            object_id: ObjectId(o.object_id),
            pose: o.pose,
            confidence: 1.0,
            views_fused: 0,
        })
        .collect();
    let mut renderer = Renderer::new();
    let mut grades = Vec::new();
    for ((_, frame, _), image) in round.views.iter().zip(&round.images) {
        let truth_labels = project(
            &mut renderer,
            frame,
            &truth,
            &assets,
            options.unexplained_margin,
        )?;
        grades.extend(grade(&image.labels, &truth_labels));
    }
    let kept = grades.len();
    let good = grades.iter().filter(|g| g.0 >= 0.5).count();
    let mean_mask = grades.iter().map(|g| g.1).sum::<f64>() / kept.max(1) as f64;
    let split = args.out.join("train");
    std::fs::create_dir_all(&split).with_context(|| split.display().to_string())?;
    if !args.out.join("models").join("models_info.json").exists() {
        backend.library.export_bop(&args.out)?;
    }
    let scene_id = finished_scenes(&split)?.last().map_or(0, |s| s + 1);
    let meta = json!({
        "self_labeled": true,
        "seed": args.seed,
        "detector": spec,
        "views": round.views.iter().map(|v| &v.0).collect::<Vec<_>>(),
        "labels": round.labels.iter().map(|l| json!({
            "obj_id": l.object_id.0, "confidence": l.confidence, "views_fused": l.views_fused,
        })).collect::<Vec<_>>(),
    });
    let dir = write_scene(
        &split,
        scene_id,
        &cell.config.camera,
        &round.images,
        Some(&meta),
    )?;
    let report = json!({
        "scene": dir.display().to_string(),
        "detections_per_view": round.views.iter().map(|v| v.2.len()).collect::<Vec<_>>(),
        "objects_in_world": scene.objects.len(),
        "fused": round.fused, "registered": round.registered, "labeled_objects": round.labels.len(),
        "labels": kept, "box_iou_50_fraction": if kept > 0 { json!(good as f64 / kept as f64) } else { json!(null) },
        "mean_mask_iou": if kept > 0 { json!(mean_mask) } else { json!(null) },
        "seconds": started.elapsed().as_secs_f64(),
    });
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{} of {} objects labeled from {} views ({} fused); {good} of {kept} labels with box IoU ≥ 0.5 against the truth, mean mask IoU {mean_mask:.3}; {:.1} s → {}",
            round.labels.len(),
            scene.objects.len(),
            round.views.len(),
            round.fused,
            started.elapsed().as_secs_f64(),
            dir.display()
        );
    }
    Ok(0)
}

/// For each label of at least 500 visible pixels: box IoU and mask IoU with the true label
/// of the same object in the frame (0, 0 when the object is not seen there).
fn grade(labels: &ImageLabels, truth: &ImageLabels) -> Vec<(f64, f64)> {
    labels
        .instances
        .iter()
        .filter(|l| l.info.px_count_visib >= 500)
        .map(|l| {
            let Some(t) = truth.instances.iter().find(|t| t.obj_id == l.obj_id) else {
                return (0.0, 0.0);
            };
            let boxes = iou(
                l.info.bbox_visib.map(i64::from),
                t.info.bbox_visib.map(i64::from),
            );
            let (mut inter, mut union) = (0u64, 0u64);
            for (&a, &b) in l.mask_visib.iter().zip(&t.mask_visib) {
                inter += u64::from(a > 0 && b > 0);
                union += u64::from(a > 0 || b > 0);
            }
            (
                boxes,
                if union == 0 {
                    0.0
                } else {
                    inter as f64 / union as f64
                },
            )
        })
        .collect()
}
