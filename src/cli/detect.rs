//! `physcell detect eval`: a detector's box average precision at IoU 0.5 on a BOP split, per
//! object and overall, with the paper's protocol (the most likely detection of each object in
//! the scene), and its inference time; optionally the detections drawn over every image.
//! The rules are those of [`physcell::eval::average_precision`].
//!
//! `physcell detect calibrate`: the precision of every detection above each score on a
//! validation split ([`physcell::eval::confidence`]), and the lowest score reaching a wanted
//! precision written into the model's metadata (`physcell.confidence`).

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use serde_json::json;

use physcell::dataset::bop::write_atomic;
use physcell::dataset::models::load_bop_objects;
use physcell::dataset::reader::BopDataset;
use physcell::detect::contract::KEY_CONFIDENCE;
use physcell::detect::{Detector, DetectorSpec};
use physcell::eval::average_precision::{ApOptions, ApReport};
use physcell::eval::confidence::ScoreSamples;
use physcell::eval::detector::evaluate_split;
use physcell::eval::draw_detections::draw_detections;
use physcell::eval::overlay::write_overlay;
use physcell::objects::ObjectId;
use physcell::onnx::model_file::{read_model, with_metadata};

use super::progress::images_bar;

#[derive(Debug, Subcommand)]
pub enum DetectCommand {
    /// Evaluate a detector on a BOP split: COCO-style box AP at IoU 0.5 per object and their
    /// mean, keeping the most likely detection of each object in each image (the paper's
    /// protocol), and the mean inference time per image.
    Eval(DetectEvalArgs),
    /// Measure what an ONNX model's scores mean on a validation split — the precision and
    /// recall of every detection above each score, not only each object's most likely one —
    /// and write the lowest score that reaches `--precision` into the model's metadata
    /// (`physcell.confidence`): the daemon publishes only detections above it as confident.
    Calibrate(DetectCalibrateArgs),
}

#[derive(Debug, Args)]
pub struct DetectCalibrateArgs {
    /// The ONNX model.
    #[arg(long)]
    model: PathBuf,
    /// The validation set (a BOP dataset root): never the set the model is reported on.
    #[arg(long)]
    dataset: PathBuf,
    /// Split folder.
    #[arg(long, default_value = "test")]
    split: String,
    /// Precision the confident detections must reach.
    #[arg(long, default_value_t = 0.9)]
    precision: f64,
    /// Write the calibrated model here instead of over `--model` (which is replaced
    /// atomically: it is either the old file or the new one).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print `{"threshold", "precision", "recall", "curve", "images"}`.
    #[arg(long)]
    json: bool,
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
        DetectCommand::Calibrate(args) => calibrate(&args),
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

/// The detector and the dataset of an evaluation, each checked with a clear error.
fn open_evaluation(
    model: &str,
    dataset: &std::path::Path,
    split: &str,
) -> anyhow::Result<(Box<dyn Detector>, BopDataset)> {
    let spec = parse_model(model)?;
    if !dataset.is_dir() {
        bail!("{}: no such dataset folder", dataset.display());
    }
    let data = BopDataset::open(dataset)?;
    if data.scenes(split).is_empty() {
        let splits: Vec<&str> = data.splits().collect();
        bail!(
            "{}: no scenes in split {:?} (splits with scenes: {})",
            dataset.display(),
            split,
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
    Ok((detector, data))
}

fn eval(args: &DetectEvalArgs) -> anyhow::Result<i32> {
    if !(0.0..=1.0).contains(&args.min_visib_fract) {
        bail!(
            "--min-visib-fract {}: must be in [0, 1]",
            args.min_visib_fract
        );
    }
    let (detector, data) = open_evaluation(&args.model, &args.dataset, &args.split)?;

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

/// Scores at which `detect calibrate` reports precision and recall.
const CURVE_THRESHOLDS: [f64; 10] = [0.3, 0.4, 0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95];

fn calibrate(args: &DetectCalibrateArgs) -> anyhow::Result<i32> {
    if !(args.precision > 0.0 && args.precision <= 1.0) {
        bail!("--precision {}: must be in (0, 1]", args.precision);
    }
    let model = args.model.display().to_string();
    let (bytes, _) = read_model(&args.model)?;
    let (detector, data) = open_evaluation(&model, &args.dataset, &args.split)?;
    if detector.backend().is_none() {
        bail!("--model {model}: calibrating needs an ONNX model");
    }
    let options = ApOptions::default();
    let mut samples = ScoreSamples::new(options);
    let bar = images_bar(0);
    evaluate_split(
        detector.as_ref(),
        &data,
        &args.split,
        None,
        options,
        &bar,
        |image| {
            samples.add_image(image.truth, image.all);
            Ok(())
        },
    )?;
    bar.finish_and_clear();
    let curve = samples.curve(&CURVE_THRESHOLDS);
    let point = samples
        .calibrate(args.precision)
        .with_context(|| format!("{}: calibrating {model}", args.dataset.display()))?;
    let confidence =
        samples.confidence(&point, args.precision, &args.dataset.display().to_string());
    let text = serde_json::to_string(&confidence)?;
    let calibrated = with_metadata(&bytes, KEY_CONFIDENCE, &text)
        .map_err(|e| anyhow::anyhow!("{model}: {e}"))?;
    let out = args.out.as_ref().unwrap_or(&args.model);
    write_atomic(out, &calibrated)?;
    if args.json {
        println!(
            "{}",
            json!({
                "threshold": point.threshold,
                "precision": point.precision,
                "recall": point.recall,
                "detections": point.detections,
                "target_precision": args.precision,
                "curve": curve,
                "images": samples.images(),
                "model": out,
            })
        );
    } else {
        println!(
            "{:>9} {:>9} {:>7} {:>10}",
            "score ≥", "precision", "recall", "detections"
        );
        for p in &curve {
            println!(
                "{:>9.2} {:>9.3} {:>7.3} {:>10}",
                p.threshold, p.precision, p.recall, p.detections
            );
        }
        println!(
            "{}: confident above {:.3} ({:.1} % precise, {:.1} % recall on {} images); written to {}",
            model,
            point.threshold,
            point.precision * 100.0,
            point.recall * 100.0,
            samples.images(),
            out.display()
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
