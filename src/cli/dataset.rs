//! `physcell dataset generate|check`: synthetic training data in the BOP format.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::{Context, bail};
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};

use physcell::camera::Domain;
use physcell::cell::Cell;
use physcell::dataset::generate::{
    DatasetSource, GenerationJob, GenerationMode, GenerationOptions,
};
use physcell::world::ConvexCache;
use physcell::world::drop::ObjectSet;
use physcell::world::objects::ObjectLibrary;

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Generate a labeled BOP dataset from the cell's viewpoints. Interrupt it at any time:
    /// the same command resumes where it stopped.
    Generate {
        /// Cell description.
        #[arg(long, default_value = "sim/cell.toml")]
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
    },
}

pub fn run(command: DatasetCommand) -> anyhow::Result<i32> {
    match command {
        DatasetCommand::Generate {
            cell,
            mode,
            count,
            seed,
            objects,
            domain,
            out,
        } => generate(&cell, mode, count, seed, &objects, domain.as_deref(), &out),
    }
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

fn generate(
    cell_path: &Path,
    mode: GenerationMode,
    count: u32,
    seed: u64,
    objects: &str,
    domain: Option<&Path>,
    out: &Path,
) -> anyhow::Result<i32> {
    let cell = Cell::load(cell_path)?;
    let domain = match domain {
        Some(p) => Domain::load(p)?,
        None => cell.training_domain.clone(),
    };
    let library = ObjectLibrary::load(&cell.config.objects_dir)?;
    for w in library.warnings() {
        tracing::warn!("{w}");
    }
    let set = ObjectSet::new(&library, &ConvexCache::default_location())?;
    let mut options = GenerationOptions::new(mode, count, seed);
    options.objects_per_scene = object_range(objects)?;
    let source = DatasetSource {
        cell: &cell,
        library: &library,
        set: &set,
        domain: &domain,
    };
    let job = GenerationJob::prepare(out, source, options)?;
    if job.pending().is_empty() {
        println!(
            "all {count} scenes are already in {}; nothing to do",
            out.display()
        );
        return Ok(0);
    }
    let bar = ProgressBar::new(job.pending().len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} scenes ({per_sec}, eta {eta})",
        )
        .expect("valid progress template"),
    );
    let summary = job.run(&|_| bar.inc(1), &AtomicBool::new(false))?;
    bar.finish_and_clear();
    if summary.stopped {
        bail!("generation stopped early");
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
