//! `physcell estimate`: the pose pipeline on every image of a BOP split, written as a BOP
//! results CSV. Objects come from the dataset's own `models/`, so any BOP dataset works
//! without a cell description.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, ValueEnum};
use serde_json::Value;

use physcell::dataset::estimate_split::{SplitSelection, estimate_split};
use physcell::dataset::models::load_bop_objects;
use physcell::dataset::reader::BopDataset;
use physcell::dataset::results::write_results;
use physcell::detect::DetectorSpec;
use physcell::perception::pipeline::Method;
use physcell::perception::{DETERMINISTIC_BASES, DETERMINISTIC_MIN_LCP, Perceiver, Settings};
use physcell::pose::super4pcs::EarlyStop;
use physcell::pose::surface::{CalibratedSurface, SurfaceMode};

use super::progress::scenes_bar;

/// Pose method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Monte Carlo tree search over the scene (PHYSIM-MCTS).
    Mcts,
    /// Depth-first scene search in LCP order (PHYSIM-Heuristic).
    Heuristic,
    /// One object at a time: Super4PCS best LCP + ICP.
    Single,
}

/// Where the resting surface comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SurfaceArg {
    /// Found in the depth off the detections (perpendicular to the world's z when the
    /// image has a world pose).
    Auto,
    /// The world's z = 0 plane through each image's camera pose (`cam_R_w2c`, `cam_t_w2c`).
    Calibrated,
    /// No resting surface (objects fill the view): nothing removed, no physics.
    None,
}

/// A stage of the method switched on or off (for ablations).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Toggle {
    /// Enabled.
    On,
    /// Disabled.
    Off,
}

#[derive(Debug, Args)]
pub struct EstimateArgs {
    /// BOP dataset root.
    #[arg(long)]
    scenes: PathBuf,
    /// Split folder.
    #[arg(long, default_value = "test")]
    split: String,
    /// Pose method.
    #[arg(long, value_enum, default_value = "mcts")]
    method: MethodArg,
    /// Detector: `gt-mask` (visible masks), `gt-bbox` (their boxes) or `onnx:PATH`.
    #[arg(long, default_value = "gt-bbox")]
    detector: String,
    /// Expansions per dependency tree.
    #[arg(long, default_value_t = 250)]
    budget_expansions: usize,
    /// Seed of the search's rollouts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// UCB exploration constant α (rewards are fractions of pixels, see the docs).
    #[arg(long, default_value_t = 0.4)]
    exploration: f64,
    /// Where the resting surface comes from: `auto` finds the support (the bin floor or the
    /// table, not the largest plane) and bin walls in the depth off the detections;
    /// `calibrated` takes the world's z = 0 plane from the images' camera poses; `none`
    /// removes nothing and runs without physics.
    #[arg(long, value_enum, default_value = "auto")]
    surface: SurfaceArg,
    /// Physics settle of each placed object in the search (the paper's method), against the
    /// support and the walls found; `off` is the ablation.
    #[arg(long, value_enum, default_value = "on")]
    physics: Toggle,
    /// The search's render score does not credit an object for pixels only other detections
    /// observe; `off` is the paper's score.
    #[arg(long, value_enum, default_value = "on")]
    owned_pixels: Toggle,
    /// The best scene of each tree is polished by the render score (quarter turns, shifts
    /// along the surface); `off` keeps the search's scene as it is.
    #[arg(long, value_enum, default_value = "on")]
    polish: Toggle,
    /// Box detections are matched a second time on the points the other detections' best
    /// hypotheses leave unexplained; `off` matches each box once.
    #[arg(long, value_enum, default_value = "on")]
    peel_boxes: Toggle,
    /// Estimates sunk through the resting surface or away from their own points are dropped
    /// as `implausible` (`physcell::perception::plausibility`); `off` keeps them.
    #[arg(long, value_enum, default_value = "on")]
    plausibility: Toggle,
    /// Physics steps (1/240 s) of each settle: enough to resolve contacts, not to let a
    /// misplaced object slide away.
    #[arg(long, default_value_t = 120)]
    settle_steps: usize,
    /// Super4PCS bases per segment, at most (a fixed count, so results do not depend on the
    /// machine).
    #[arg(long, default_value_t = DETERMINISTIC_BASES)]
    match_bases: usize,
    /// `on` stops matching a segment once its best LCP has converged: 1.6–2.7× faster, less
    /// accurate on stacks (README "Speed"); `off` tries all `--match-bases` bases.
    #[arg(long, value_enum, default_value = "off")]
    early_stop: Toggle,
    /// The anytime mode: each image's estimate returns the best scene found within this many
    /// seconds from the detections (the detector's time counts against it); without it, a
    /// fixed amount of work (deterministic, the default).
    #[arg(long, value_name = "SECONDS", value_parser = parse_budget)]
    budget: Option<f64>,
    /// Candidates explaining less than this fraction of the segment are dropped. A box holds
    /// other objects' points too, so an occluded object may be a small part of it.
    #[arg(long, default_value_t = DETERMINISTIC_MIN_LCP)]
    min_lcp: f64,
    /// Instances with fewer visible pixels are not detected (ground-truth detectors).
    #[arg(long, default_value_t = 200)]
    min_visible_px: u64,
    /// At most this many scenes (in id order).
    #[arg(long)]
    max_scenes: Option<usize>,
    /// At most this many images per scene (in id order).
    #[arg(long)]
    max_images: Option<usize>,
    /// Results CSV to write.
    #[arg(long)]
    out: PathBuf,
    /// Also write every hypothesis the search started from (BOP results CSV, score = LCP),
    /// for `eval --matching closest`: were good poses among them at all?
    #[arg(long)]
    hypotheses: Option<PathBuf>,
    /// Print a JSON summary.
    #[arg(long)]
    json: bool,
}

/// A positive, finite number of seconds.
fn parse_budget(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 => Ok(s),
        _ => Err(format!("{text:?} is not a positive number of seconds")),
    }
}

pub fn run(args: EstimateArgs) -> anyhow::Result<i32> {
    let summary = estimate_set(&args)?;
    if args.json {
        println!("{summary}");
    } else {
        println!(
            "{} images, {} detections, {} estimated, {} without an estimate ({}; \
             RUST_LOG=physcell=debug names them), {:.2} s per image ({:.2} s p95), {:.0} \
             expansions/s in the search → {}",
            summary["images"],
            summary["detections"],
            summary["estimated"],
            summary["detections"].as_u64().unwrap_or(0)
                - summary["estimated"].as_u64().unwrap_or(0),
            summary["dropped_text"].as_str().unwrap_or(""),
            summary["seconds_per_image"].as_f64().unwrap_or(0.0),
            summary["stages"]["total"]["p95"].as_f64().unwrap_or(0.0),
            summary["expansions_per_second"].as_f64().unwrap_or(0.0),
            args.out.display()
        );
    }
    Ok(0)
}

/// Runs the estimate over the set `args` names, writes its results CSV (and hypotheses),
/// and returns the summary `--json` prints.
pub fn estimate_set(args: &EstimateArgs) -> anyhow::Result<Value> {
    let spec = args.detector.parse::<DetectorSpec>()?;
    let detector = spec.open(args.min_visible_px)?;
    tracing::info!("detector: {}", detector.describe());
    let data = BopDataset::open(&args.scenes)?;
    let library =
        load_bop_objects(&data).with_context(|| format!("{}: models", args.scenes.display()))?;
    let perceiver = Perceiver::new(detector, &args.detector, &library, settings(args))?;
    let bar = scenes_bar(0);
    let estimate = estimate_split(
        &perceiver,
        &data,
        &SplitSelection {
            split: args.split.clone(),
            max_scenes: args.max_scenes,
            max_images: args.max_images,
            keep_candidates: args.hypotheses.is_some(),
        },
        &bar,
    )?;
    bar.finish_and_clear();
    write_results(&args.out, &estimate.rows)?;
    if let Some(path) = &args.hypotheses {
        write_results(path, &estimate.candidates)?;
    }
    Ok(estimate.summary)
}

/// The deterministic preset with the options `args` change.
fn settings(args: &EstimateArgs) -> Settings {
    let method = match args.method {
        MethodArg::Mcts => Method::Mcts,
        MethodArg::Heuristic => Method::Heuristic,
        MethodArg::Single => Method::Single,
    };
    let surface = match args.surface {
        SurfaceArg::Auto => SurfaceMode::Auto,
        SurfaceArg::Calibrated => SurfaceMode::Calibrated(CalibratedSurface::world_floor()),
        SurfaceArg::None => SurfaceMode::None,
    };
    let mut settings = Settings::deterministic(surface, method, args.budget_expansions, args.seed);
    settings.matcher.max_bases = Some(args.match_bases);
    settings.matcher.min_lcp = args.min_lcp;
    settings.matcher.early_stop = (args.early_stop == Toggle::On).then(EarlyStop::default);
    let options = &mut settings.estimate;
    options.search.exploration = args.exploration;
    options.search.owned_pixels = args.owned_pixels == Toggle::On;
    options.peel_boxes = args.peel_boxes == Toggle::On;
    if args.plausibility == Toggle::Off {
        options.plausibility = None;
    }
    options.search.polish = args.polish == Toggle::On;
    match (args.physics, options.search.physics.as_mut()) {
        (Toggle::Off, _) => options.search.physics = None,
        (Toggle::On, Some(physics)) => physics.settle_max_steps = args.settle_steps,
        (Toggle::On, None) => {}
    }
    match args.budget {
        Some(budget) => settings.anytime(Duration::from_secs_f64(budget)),
        None => settings,
    }
}
