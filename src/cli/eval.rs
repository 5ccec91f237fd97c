//! `physcell eval`: scores a BOP results CSV against a dataset's ground truth (per category
//! and overall), prints the summary or JSON, and writes the Table 4 markdown and overlays.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::progress::images_bar;

use physcell::dataset::bop::write_atomic;
use physcell::dataset::reader::BopDataset;
use physcell::eval::missed::read_estimate_detections;
use physcell::eval::report::{
    MISSED_ROTATION_DEG, MISSED_TRANSLATION_CM, SUCCESS_ROTATION_DEG, SUCCESS_TRANSLATION_CM,
};
use physcell::eval::{
    EvalJob, EvalOptions, EvalReport, MatchingRule, SymmetrySource, instances_csv, markdown_table,
};

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// BOP dataset root whose split the results are for (its `models/` gives the objects).
    #[arg(long)]
    scenes: PathBuf,
    /// Split folder.
    #[arg(long, default_value = "test")]
    split: String,
    /// BOP results CSV (`scene_id,im_id,obj_id,score,R,t,time`).
    #[arg(long)]
    results: PathBuf,
    /// Print the report as one JSON object.
    #[arg(long)]
    json: bool,
    /// Write the paper's Table 4 layout (markdown) to this file.
    #[arg(long)]
    markdown: Option<PathBuf>,
    /// Write every matched instance's errors (degrees, cm, VSD, visible fraction) as CSV.
    #[arg(long)]
    instances: Option<PathBuf>,
    /// Write one overlay PNG per image with estimates into this folder.
    #[arg(long)]
    overlays: Option<PathBuf>,
    /// Symmetries errors are taken up to: `declared` (models_info.json, BOP) or `shape`
    /// (also the mesh's shape symmetries, which depth alone cannot tell apart).
    #[arg(long, value_enum, default_value = "declared")]
    symmetries: SymmetryArg,
    /// Only the first N images of each scene (as `estimate --max-images N` ran).
    #[arg(long)]
    max_images: Option<usize>,
    /// How estimates are matched to instances: `one-to-one` (BOP: in score order) or
    /// `closest` (each instance its nearest estimate; on `estimate --hypotheses` output, the
    /// best the candidates allow).
    #[arg(long, value_enum, default_value = "one-to-one")]
    matching: MatchingArg,
    /// The JSON `physcell estimate --json` printed for these results: missed instances are
    /// then counted by why their detection got no estimate.
    #[arg(long)]
    estimate: Option<PathBuf>,
    /// The method's name in the table (default: the results file's stem).
    #[arg(long)]
    method_name: Option<String>,
}

pub fn run(args: EvalArgs) -> anyhow::Result<i32> {
    let dataset = BopDataset::open(&args.scenes)?;
    let mut options = EvalOptions::default().with_split(&args.split);
    options.max_images = args.max_images;
    options.symmetries = match args.symmetries {
        SymmetryArg::Declared => SymmetrySource::Declared,
        SymmetryArg::Shape => SymmetrySource::Shape,
    };
    options.matching = match args.matching {
        MatchingArg::OneToOne => MatchingRule::OneToOne,
        MatchingArg::Closest => MatchingRule::Closest,
    };
    if let Some(dir) = &args.overlays {
        options = options.with_overlays(dir);
    }
    if let Some(path) = &args.estimate {
        options.detections = Some(read_estimate_detections(path)?);
    }
    let threshold = options.vsd.threshold;
    let job = EvalJob::prepare(&dataset, &args.results, options)?;
    let bar = images_bar(job.images());
    let evaluation = job.run(&|| bar.inc(1))?;
    bar.finish_and_clear();
    let method = args.method_name.clone().unwrap_or_else(|| {
        args.results
            .file_stem()
            .map_or_else(|| "estimate".into(), |s| s.to_string_lossy().into_owned())
    });
    let report = evaluation.report(&method, threshold);
    let table = markdown_table(&[&report]);
    if let Some(path) = &args.markdown {
        write_atomic(path, table.as_bytes())?;
    }
    if let Some(path) = &args.instances {
        write_atomic(path, instances_csv(&evaluation.scores).as_bytes())?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_summary(&report);
        println!("\n{table}");
    }
    Ok(0)
}

fn print_summary(r: &EvalReport) {
    let o = &r.overall;
    let f = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.2}"));
    println!(
        "{}: {} images, {} instances: {} matched, {} missed, {} false positives",
        r.method, r.images, r.instances, r.matched, r.missed, r.false_positives
    );
    println!(
        "rotation {}° (roll/pitch/yaw {}°, median {}°), translation {} cm, ADD-S {} cm, VSD {} (recall {} at θ = {})",
        f(o.rotation_deg),
        f(o.rotation_rpy_deg),
        f(o.rotation_rpy_median_deg),
        f(o.translation_cm),
        f(o.add_s_cm),
        f(o.vsd_error),
        f(o.vsd_recall),
        r.vsd_threshold
    );
    println!(
        "counting missed instances as failures ({MISSED_ROTATION_DEG}° / {MISSED_TRANSLATION_CM} cm): rotation {}° (roll/pitch/yaw {}°), translation {} cm; success {} (within {SUCCESS_ROTATION_DEG}° / {SUCCESS_TRANSLATION_CM} cm)",
        f(o.rotation_deg_counting_missed),
        f(o.rotation_rpy_deg_counting_missed),
        f(o.translation_cm_counting_missed),
        f(o.success_rate),
    );
    if !r.missed_by_reason.is_empty() {
        let reasons: Vec<String> = r
            .missed_by_reason
            .iter()
            .map(|(why, n)| format!("{n} {why}"))
            .collect();
        println!("missed: {}", reasons.join(", "));
    }
}

/// `--symmetries`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SymmetryArg {
    /// The dataset's models_info.json.
    Declared,
    /// Also the mesh's shape symmetries.
    Shape,
}

/// `--matching`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum MatchingArg {
    /// In score order, each estimate its nearest free instance.
    OneToOne,
    /// Each instance its nearest estimate.
    Closest,
}
