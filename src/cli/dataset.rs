//! `physcell dataset generate|check`: synthetic training data in the BOP format.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::{Context, bail};
use clap::Subcommand;

use super::progress::scenes_bar;

use physcell::cell::Cell;
use physcell::config::Domain;
use physcell::dataset::check::{CheckOptions, check_dataset};
use physcell::dataset::generate::{
    DatasetSource, GenerationJob, GenerationMode, GenerationOptions,
};
use physcell::objects::ObjectLibrary;
use physcell::physics::ConvexCache;
use physcell::physics::ObjectSet;

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Generate a labeled BOP dataset from the cell's viewpoints. Interrupt it at any time:
    /// the same command resumes where it stopped.
    Generate(GenerateArgs),
    /// Validate a BOP dataset folder (ours or another tool's): structure, masks against boxes
    /// and visible fractions, poses against depth. Exit status 1 when it finds problems.
    Check {
        /// Dataset root (holding `models/` and the split folders).
        dir: PathBuf,
        /// Largest median |rendered − measured| depth of an instance, m.
        #[arg(long, default_value_t = 0.01)]
        depth_tolerance: f64,
        /// Skip the pose-against-depth check (structure and masks only).
        #[arg(long)]
        no_poses: bool,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// The options of `dataset generate`.
#[derive(Debug, clap::Args)]
pub struct GenerateArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// physics (Alg. 1), physics-lit (randomised lights and materials) or uniform
    /// (the baseline: uniform poses pasted over the empty cell).
    #[arg(long, default_value = "physics-lit")]
    mode: GenerationMode,
    /// Number of scenes (each rendered from every viewpoint).
    #[arg(long)]
    count: u32,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Objects per scene, `MIN-MAX` or one number.
    #[arg(long, default_value = "3-8")]
    objects: String,
    /// Sensor domain file (default: the cell's `[sim] training_domain`).
    #[arg(long)]
    domain: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Print the run's summary as JSON (the throughput benchmark reads it).
    #[arg(long)]
    json: bool,
}

pub fn run(command: DatasetCommand) -> anyhow::Result<i32> {
    match command {
        DatasetCommand::Check {
            dir,
            depth_tolerance,
            no_poses,
            json,
        } => check(&dir, depth_tolerance, !no_poses, json),
        DatasetCommand::Generate(args) => generate(&args),
    }
}

fn check(dir: &Path, depth_tolerance: f64, poses: bool, json: bool) -> anyhow::Result<i32> {
    if !(depth_tolerance.is_finite() && depth_tolerance > 0.0) {
        bail!("--depth-tolerance: {depth_tolerance} must be a positive number of metres");
    }
    let options = CheckOptions::default()
        .with_depth_tolerance_m(depth_tolerance)
        .with_check_poses(poses);
    let report = check_dataset(dir, &options)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(if report.is_ok() { 0 } else { 1 })
}

/// Parses `MIN-MAX` or `N`.
fn object_range(text: &str) -> anyhow::Result<[usize; 2]> {
    let parse = |s: &str| -> anyhow::Result<usize> {
        s.trim()
            .parse()
            .with_context(|| format!("--objects: {s:?} is not a count (expected MIN-MAX or N)"))
    };
    match text.split_once('-') {
        Some((a, b)) => Ok([parse(a)?, parse(b)?]),
        None => {
            let n = parse(text)?;
            Ok([n, n])
        }
    }
}

fn generate(args: &GenerateArgs) -> anyhow::Result<i32> {
    let (mode, count, seed, out, json) = (args.mode, args.count, args.seed, &args.out, args.json);
    let cell = Cell::load(&args.cell)?;
    let domain = match &args.domain {
        Some(p) => Domain::load(p)?,
        None => cell.training_domain.clone(),
    };
    let library = ObjectLibrary::load(&cell.config.objects_dir)?;
    for w in library.warnings() {
        tracing::warn!("{w}");
    }
    let set = ObjectSet::new(&library, &ConvexCache::default_location())?;
    let mut options = GenerationOptions::new(mode, count, seed);
    options.objects_per_scene = object_range(&args.objects)?;
    let source = DatasetSource {
        cell: &cell,
        library: &library,
        set: &set,
        domain: &domain,
    };
    let job = GenerationJob::prepare(out, source, options)?;
    if job.pending().is_empty() && !json {
        println!(
            "all {count} scenes are already in {}; nothing to do",
            out.display()
        );
        return Ok(0);
    }
    let bar = scenes_bar(job.pending().len());
    let summary = job.run(&|_| bar.inc(1), &AtomicBool::new(false))?;
    bar.finish_and_clear();
    if summary.stopped {
        bail!("generation stopped early");
    }
    if json {
        println!(
            "{}",
            serde_json::json!({
                "mode": mode.as_str(),
                "out": out,
                "scenes_written": summary.scenes_written,
                "scenes_kept": summary.scenes_kept,
                "images": summary.images,
                "instances": summary.instances,
                "seconds": summary.seconds,
                "images_per_second": summary.images as f64 / summary.seconds,
                "threads": rayon::current_num_threads(),
                "image_size": [cell.config.camera.width, cell.config.camera.height],
            })
        );
        return Ok(0);
    }
    println!(
        "{mode} dataset in {}: wrote {} scenes ({} images, {} labeled instances) in {:.1} s = {:.1} images/s; kept {} finished scenes",
        out.display(),
        summary.scenes_written,
        summary.images,
        summary.instances,
        summary.seconds,
        summary.images as f64 / summary.seconds,
        summary.scenes_kept,
        mode = mode.as_str(),
    );
    Ok(0)
}
