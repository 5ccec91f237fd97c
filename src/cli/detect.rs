//! `physcell detect eval`: a detector's box average precision at IoU 0.5 on a BOP split, per
//! object and overall, with the paper's protocol (the most likely detection of each object in
//! the scene), and its inference time; optionally the detections drawn over every image.
//! The rules are those of [`physcell::eval::average_precision`].

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use serde_json::json;

use physcell::dataset::models::load_bop_objects;
use physcell::dataset::reader::BopDataset;
use physcell::detect::DetectorSpec;
use physcell::eval::average_precision::{ApOptions, ApReport};
use physcell::eval::detector::evaluate_split;
use physcell::eval::draw_detections::draw_detections;
use physcell::eval::overlay::write_overlay;
use physcell::objects::ObjectId;

use super::progress::images_bar;

#[derive(Debug, Subcommand)]
pub enum DetectCommand {
    /// Evaluate a detector on a BOP split: COCO-style box AP at IoU 0.5 per object and their
    /// mean, keeping the most likely detection of each object in each image (the paper's
    /// protocol), and the mean inference time per image.
    Eval(DetectEvalArgs),
}

#[derive(Debug, Args)]
pub struct DetectEvalArgs {
    /// The detector: `gt-mask` or `gt-bbox` (the dataset's ground truth, to check the
    /// evaluation itself), or an ONNX model's path (also written `onnx:PATH`).
    #[arg(long)]
    model: String,
    /// BOP dataset root.
    #[arg(long)]
    dataset: PathBuf,
    /// Split folder.
    #[arg(long, default_value = "test")]
    split: String,
    /// At most this many images in all (scenes in id order, their images in id order).
    #[arg(long)]
    max_images: Option<usize>,
    /// Instances less visible than this (`visib_fract`) are ignore regions: a detection on
    /// one is neither a true nor a false positive.
    #[arg(long, default_value_t = 0.1)]
    min_visib_fract: f64,
    /// Write one PNG per image into this folder (`{scene_id:06}_{im_id:06}.png`): the kept
    /// detections' boxes and masks in their object's colour, the ground-truth boxes in white.
    #[arg(long)]
    images: Option<PathBuf>,
    /// Print `{"map50", "per_class", "ms_per_image", "backend", "images"}`.
    #[arg(long)]
    json: bool,
}

pub fn run(command: DetectCommand) -> anyhow::Result<i32> {
    match command {
        DetectCommand::Eval(args) => eval(&args),
    }
}

/// `--model`: the ground-truth detectors by name, anything else an ONNX model's path.
fn parse_model(model: &str) -> anyhow::Result<DetectorSpec> {
    let spec = match model.parse::<DetectorSpec>() {
        Ok(spec) => spec,
        Err(_) if !model.is_empty() && !model.starts_with("onnx:") => {
            DetectorSpec::Onnx(PathBuf::from(model))
        }
        Err(e) => return Err(e.into()),
    };
    if let DetectorSpec::Onnx(path) = &spec
        && !path.is_file()
    {
        bail!(
            "--model {}: no such file (expected gt-mask, gt-bbox or the path of an ONNX model)",
            path.display()
        );
    }
    Ok(spec)
}

fn eval(args: &DetectEvalArgs) -> anyhow::Result<i32> {
    if !(0.0..=1.0).contains(&args.min_visib_fract) {
        bail!(
            "--min-visib-fract {}: must be in [0, 1]",
            args.min_visib_fract
        );
    }
    let spec = parse_model(&args.model)?;
    if !args.dataset.is_dir() {
        bail!("{}: no such dataset folder", args.dataset.display());
    }
    let data = BopDataset::open(&args.dataset)?;
    if data.scenes(&args.split).is_empty() {
        let splits: Vec<&str> = data.splits().collect();
        bail!(
            "{}: no scenes in split {:?} (splits with scenes: {})",
            args.dataset.display(),
            args.split,
            if splits.is_empty() {
                "none".to_owned()
            } else {
                splits.join(", ")
            }
        );
    }
    // The ground-truth detectors report every instance with a visible pixel: the evaluation,
    // not the detector, decides which are too little visible to count.
    let detector = spec.open(1).context("opening the detector")?;
    tracing::info!("detector: {}", detector.describe());

    let options = ApOptions {
        min_visib_fract: args.min_visib_fract,
        ..ApOptions::default()
    };
    let bar = images_bar(0);
    let result = evaluate_split(
        detector.as_ref(),
        &data,
        &args.split,
        args.max_images,
        options,
        &bar,
        |image| {
            let Some(dir) = &args.images else {
                return Ok(());
            };
            let rgb = draw_detections(image.frame, image.kept, &image.truth.boxes);
            write_overlay(
                &dir.join(format!("{:06}_{:06}.png", image.scene, image.image)),
                image.frame,
                &rgb,
            )
            .map_err(|e| e.to_string())
        },
    )?;
    bar.finish_and_clear();
    let evaluation = &result.evaluation;
    let report = evaluation.report();
    let names = class_names(&data);
    let name = |id: ObjectId| {
        names
            .iter()
            .find(|(i, _)| *i == id)
            .map_or_else(|| format!("obj_{:06}", id.0), |(_, n)| n.clone())
    };
    let images = evaluation.images();
    let ms_per_image = result.ms_per_image();
    if args.json {
        let per_class: serde_json::Map<String, serde_json::Value> = report
            .per_class
            .iter()
            .filter_map(|(&id, c)| Some((name(id), json!(c.ap?))))
            .collect();
        println!(
            "{}",
            json!({
                "map50": report.mean_ap,
                "per_class": per_class,
                "ms_per_image": ms_per_image,
                "backend": detector.backend(),
                "images": images,
            })
        );
    } else {
        print_table(&report, &name);
        println!(
            "{}: {images} images, {ms_per_image:.2} ms per image{}",
            detector.describe(),
            detector
                .backend()
                .map_or_else(String::new, |b| format!(" ({b})"))
        );
    }
    Ok(0)
}

/// Object names from the dataset's models; empty (names fall back to `obj_NNNNNN`) when
/// they cannot be loaded, which the evaluation itself does not need.
fn class_names(data: &BopDataset) -> Vec<(ObjectId, String)> {
    match load_bop_objects(data) {
        Ok(library) => library
            .objects()
            .iter()
            .map(|o| (o.id, o.name.clone()))
            .collect(),
        Err(e) => {
            tracing::warn!(
                "object names from {}: {e}",
                data.root().join("models").display()
            );
            Vec::new()
        }
    }
}

fn print_table(report: &ApReport, name: &dyn Fn(ObjectId) -> String) {
    let f = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{v:.3}"));
    println!(
        "{:<20} {:>6} {:>6} {:>6} {:>6} {:>7}",
        "object", "AP50", "boxes", "kept", "TP", "ignored"
    );
    for (&id, c) in &report.per_class {
        println!(
            "{:<20} {:>6} {:>6} {:>6} {:>6} {:>7}",
            name(id),
            f(c.ap),
            c.ground_truth,
            c.detections,
            c.true_positives,
            c.ignored
        );
    }
    let counted = report.per_class.values().filter(|c| c.ap.is_some()).count();
    println!(
        "{:<20} {:>6}",
        format!("mAP50 ({counted} objects)"),
        f(report.mean_ap)
    );
}
