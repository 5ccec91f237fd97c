//! `physcell scenes generate`: evaluation scenes with ground truth, in the BOP format.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::bail;
use clap::Subcommand;

use super::progress::scenes_bar;

use physcell::cell::Cell;
use physcell::config::SurfaceKind;
use physcell::dataset::eval_scenes::{EvalOptions, EvaluationJob};
use physcell::dataset::generate::DatasetSource;
use physcell::objects::ObjectLibrary;
use physcell::physics::ConvexCache;
use physcell::physics::ObjectSet;
use physcell::sim::arrangement::{ArrangeOptions, SceneCategory};

#[derive(Debug, Subcommand)]
pub enum ScenesCommand {
    /// Generate evaluation scenes (3 objects: independent, two_dependency, three_dependency;
    /// or packed bins of one object) rendered with the cell's camera domain, with the category
    /// and the true support order in each scene's `scene_meta.json`. Resumable like
    /// `dataset generate`.
    Generate {
        /// Cell description (`sim/bin-cell.toml` for bins).
        #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
        cell: PathBuf,
        /// Scenes per category.
        #[arg(long)]
        per_category: u32,
        /// Categories, comma-separated (default: the three table-top ones, or `bin` when the
        /// cell's surface is a bin).
        #[arg(long, value_delimiter = ',')]
        categories: Vec<SceneCategory>,
        /// Instances per bin scene.
        #[arg(long, default_value_t = 8)]
        bin_instances: usize,
        /// The object bins are filled with (name; default: a random one per scene). For
        /// `densely_packed`, the only object packed.
        #[arg(long)]
        bin_object: Option<String>,
        /// Instances per `densely_packed` bin: a range `MIN-MAX`, drawn per scene.
        #[arg(long, default_value = "10-20", value_parser = parse_range)]
        packed_instances: [usize; 2],
        /// Write identity camera poses (`cam_R_w2c`, `cam_t_w2c`): the world pose unknown,
        /// as in real images without a calibrated arm. The ground truth stays in the camera
        /// frame.
        #[arg(long)]
        no_world_pose: bool,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Print the run's summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: ScenesCommand) -> anyhow::Result<i32> {
    let ScenesCommand::Generate {
        cell,
        per_category,
        categories,
        bin_instances,
        bin_object,
        packed_instances,
        no_world_pose,
        seed,
        out,
        json,
    } = command;
    let cell = Cell::load(&cell)?;
    let library = ObjectLibrary::load(&cell.config.objects_dir)?;
    for w in library.warnings() {
        tracing::warn!("{w}");
    }
    let categories = if categories.is_empty() {
        match cell.config.surface.kind {
            SurfaceKind::Bin => vec![SceneCategory::Bin],
            _ => SceneCategory::TABLE_TOP.to_vec(),
        }
    } else {
        categories
    };
    if categories.iter().any(|c| c.in_bin()) && cell.config.surface.kind != SurfaceKind::Bin {
        bail!(
            "{}: categories bin and densely_packed need a cell whose surface is a bin (such as \
             sim/bin-cell.toml)",
            cell.config.path.display()
        );
    }
    let mut arrange = ArrangeOptions::default().with_bin_instances(bin_instances);
    arrange.pack.instances = packed_instances;
    if let Some(height) = cell.config.surface.wall_height {
        arrange.pack.wall_height = height;
    }
    if let Some(name) = &bin_object {
        match library.by_name(name) {
            Some(o) => {
                arrange = arrange.with_bin_object(o.id);
                arrange.pack.objects = Some(vec![o.id]);
            }
            None => bail!(
                "--bin-object: no object {name:?} in {}",
                cell.config.objects_dir.display()
            ),
        }
    }
    let set = ObjectSet::new(&library, &ConvexCache::default_location())?;
    let source = DatasetSource {
        cell: &cell,
        library: &library,
        set: &set,
        domain: &cell.camera_domain,
    };
    let options = EvalOptions {
        categories,
        per_category,
        seed,
        arrange,
        drop_height: 0.15,
        world_pose: !no_world_pose,
    };
    let job = EvaluationJob::prepare(&out, source, options)?;
    report(&job, &out, json)
}

fn report(job: &EvaluationJob<'_>, out: &Path, json: bool) -> anyhow::Result<i32> {
    let bar = scenes_bar(job.pending().len());
    let summary = job.run(&|_| bar.inc(1), &AtomicBool::new(false))?;
    bar.finish_and_clear();
    if json {
        println!(
            "{}",
            serde_json::json!({
                "out": out,
                "scenes_written": summary.scenes_written,
                "scenes_kept": summary.scenes_kept,
                "images": summary.images,
                "seconds": summary.seconds,
            })
        );
    } else {
        println!(
            "evaluation scenes in {}: wrote {} scenes ({} images) in {:.1} s; kept {} finished scenes",
            out.display(),
            summary.scenes_written,
            summary.images,
            summary.seconds,
            summary.scenes_kept,
        );
    }
    Ok(0)
}

/// `MIN-MAX` (or one number) as an inclusive range.
fn parse_range(text: &str) -> Result<[usize; 2], String> {
    let parse = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|e| format!("{t:?}: {e} (expected MIN-MAX, e.g. 10-20)"))
    };
    let range = match text.split_once('-') {
        Some((lo, hi)) => [parse(lo)?, parse(hi)?],
        None => [parse(text)?; 2],
    };
    if range[0] == 0 || range[0] > range[1] {
        return Err(format!("{text:?}: MIN must be at least 1 and at most MAX"));
    }
    Ok(range)
}
