//! `physcell estimate`: the pose pipeline on every image of a BOP split, written as a BOP
//! results CSV. Objects come from the dataset's own `models/`, so any BOP dataset works
//! without a cell description.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use nalgebra::Isometry3;
use serde_json::{Value, json};

use physcell::dataset::models::load_bop_objects;
use physcell::dataset::reader::BopDataset;
use physcell::dataset::results::{ResultRow, write_results};
use physcell::detect::{DetectedInstance, DetectorInput, DetectorSpec};
use physcell::perception::pipeline::{
    Assets, DropReason, EstimateOptions, ImageEstimate, InstanceEstimate, Method, estimate_image,
};
use physcell::perception::stage_times::{StageSummary, mean};
use physcell::physics::ConvexCache;
use physcell::pose::super4pcs::{EarlyStop, Super4pcsOptions};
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
    /// Physics steps (1/240 s) of each settle: enough to resolve contacts, not to let a
    /// misplaced object slide away.
    #[arg(long, default_value_t = 120)]
    settle_steps: usize,
    /// Super4PCS bases per segment, at most (a fixed count, so results do not depend on the
    /// machine).
    #[arg(long, default_value_t = 200)]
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
    #[arg(long, default_value_t = 0.25)]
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
    let detector = args
        .detector
        .parse::<DetectorSpec>()?
        .open(args.min_visible_px)?;
    tracing::info!("detector: {}", detector.describe());
    let data = BopDataset::open(&args.scenes)?;
    let library =
        load_bop_objects(&data).with_context(|| format!("{}: models", args.scenes.display()))?;
    let matcher = Super4pcsOptions {
        time_budget: None,
        max_bases: Some(args.match_bases),
        min_lcp: args.min_lcp,
        early_stop: (args.early_stop == Toggle::On).then(EarlyStop::default),
        ..Super4pcsOptions::default()
    };
    let assets = Assets::new(&library, &ConvexCache::default_location(), &matcher)?;
    let mut options = EstimateOptions {
        method: match args.method {
            MethodArg::Mcts => Method::Mcts,
            MethodArg::Heuristic => Method::Heuristic,
            MethodArg::Single => Method::Single,
        },
        surface: match args.surface {
            SurfaceArg::Auto => SurfaceMode::Auto,
            SurfaceArg::Calibrated => SurfaceMode::Calibrated(CalibratedSurface::world_floor()),
            SurfaceArg::None => SurfaceMode::None,
        },
        ..EstimateOptions::default()
    };
    options.search.max_expansions = Some(args.budget_expansions);
    options.search.seed = args.seed;
    options.search.exploration = args.exploration;
    options.search.owned_pixels = args.owned_pixels == Toggle::On;
    options.peel_boxes = args.peel_boxes == Toggle::On;
    options.search.polish = args.polish == Toggle::On;
    match (args.physics, options.search.physics.as_mut()) {
        (Toggle::Off, _) => options.search.physics = None,
        (Toggle::On, Some(physics)) => physics.settle_max_steps = args.settle_steps,
        (Toggle::On, None) => {}
    }
    let scene_ids: Vec<u32> = data
        .scenes(&args.split)
        .iter()
        .copied()
        .take(args.max_scenes.unwrap_or(usize::MAX))
        .collect();
    if scene_ids.is_empty() {
        bail!(
            "{}: no scenes in split {:?}",
            args.scenes.display(),
            args.split
        );
    }
    let bar = scenes_bar(scene_ids.len());
    let (mut rows, mut candidates, mut images, mut expansions) =
        (Vec::new(), Vec::new(), 0usize, 0usize);
    let (mut seconds, mut search_seconds) = (0.0, 0.0);
    let mut stages = StageSummary::default();
    let mut hypothesis_seconds_per_object = Vec::new();
    let mut tally = DropTally::default();
    for scene in scene_ids {
        let reader = data.open_scene(&args.split, scene)?;
        let ims: Vec<u32> = reader
            .image_ids()
            .take(args.max_images.unwrap_or(usize::MAX))
            .collect();
        for im in ims {
            let frame = reader.load_frame(im)?;
            if args.surface == SurfaceArg::Calibrated && frame.camera_pose == Isometry3::identity()
            {
                bail!(
                    "{}: scene {scene} image {im} has no world pose (identity cam_R_w2c, zero \
                     cam_t_w2c): --surface calibrated needs one; use --surface auto",
                    args.scenes.display()
                );
            }
            let detect_started = Instant::now();
            let annotations = if detector.needs_ground_truth() {
                Some(reader.ground_truth(im)?)
            } else {
                None
            };
            let detections = detector
                .detect(&DetectorInput {
                    frame: &frame,
                    ground_truth: annotations.as_deref(),
                })
                .with_context(|| format!("scene {scene} image {im}: detector"))?;
            let detect_seconds = detect_started.elapsed().as_secs_f64();
            options.budget = args
                .budget
                .map(|b| Duration::from_secs_f64(b).saturating_sub(detect_started.elapsed()));
            let started = Instant::now();
            let mut estimate = estimate_image(&frame, &detections, &assets, &options)
                .with_context(|| format!("scene {scene} image {im}"))?;
            let time = started.elapsed().as_secs_f64();
            estimate.times.detect = detect_seconds;
            stages.add(estimate.times);
            if !detections.is_empty() {
                hypothesis_seconds_per_object
                    .push(estimate.times.hypotheses / detections.len() as f64);
            }
            for d in &estimate.dropped {
                tracing::debug!(
                    "scene {scene} image {im} detection {}: no estimate ({}: {})",
                    d.detection,
                    d.reason.as_str(),
                    d.detail
                );
            }
            tally.add(scene, im, &detections, &estimate, time);
            let row = |e: &InstanceEstimate| ResultRow {
                scene_id: scene,
                im_id: im,
                obj_id: e.object_id.0,
                score: e.score,
                pose: e.pose,
                time,
            };
            rows.extend(estimate.estimates.iter().map(row));
            if args.hypotheses.is_some() {
                candidates.extend(estimate.candidates.iter().map(row));
            }
            images += 1;
            seconds += time;
            search_seconds += estimate.times.search + estimate.times.polish;
            expansions += estimate.expansions;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_results(&args.out, &rows)?;
    if let Some(path) = &args.hypotheses {
        write_results(path, &candidates)?;
    }
    let per_image = seconds / images.max(1) as f64;
    let rate = if search_seconds > 0.0 {
        expansions as f64 / search_seconds
    } else {
        0.0
    };
    Ok(
        json!({"images": images, "instances": rows.len(), "seconds_per_image": per_image,
              "expansions_per_second": rate, "detections": tally.detections,
              "estimated": tally.estimated, "dropped": tally.counts_json(),
              "dropped_text": tally.counts_text(),
              "stages": stages.to_json(),
              "hypotheses_seconds_per_object": mean(&hypothesis_seconds_per_object),
              "threads": rayon::current_num_threads(),
              "budget_s": args.budget,
              "budget_cuts": {"matching": tally.matching_cut, "search_images": tally.search_cut},
              "per_image": tally.per_image}),
    )
}

/// Every detection's outcome: counts over the run and one record per image, so that `eval
/// --estimate FILE` can say why each missed instance was missed.
#[derive(Default)]
struct DropTally {
    detections: usize,
    estimated: usize,
    counts: std::collections::BTreeMap<DropReason, usize>,
    per_image: Vec<Value>,
    /// Detections whose matching the anytime budget stopped.
    matching_cut: usize,
    /// Images whose search the anytime budget stopped.
    search_cut: usize,
}

impl DropTally {
    fn add(
        &mut self,
        scene: u32,
        im: u32,
        detections: &[DetectedInstance],
        estimate: &ImageEstimate,
        seconds: f64,
    ) {
        self.detections += detections.len();
        self.estimated += estimate.estimates.len();
        self.matching_cut += estimate.budget_cuts.matching;
        self.search_cut += usize::from(estimate.budget_cuts.search);
        for d in &estimate.dropped {
            *self.counts.entry(d.reason).or_default() += 1;
        }
        let dropped: Vec<Value> = estimate
            .dropped
            .iter()
            .map(|d| {
                let det = &detections[d.detection];
                json!({"detection": d.detection, "obj_id": det.object_id.0, "bbox": det.bbox,
                       "reason": d.reason.as_str(), "detail": d.detail})
            })
            .collect();
        self.per_image.push(json!({
            "scene_id": scene, "im_id": im, "detections": detections.len(),
            "estimated": estimate.estimates.len(), "dropped": dropped,
            "boxes": detections.iter().map(|d| {
                let [x, y, w, h] = d.bbox;
                [d.object_id.0, x, y, w, h]
            }).collect::<Vec<_>>(),
            "surface": estimate.surface.source.as_str(), "walls": estimate.surface.walls,
            "seconds": seconds, "stages": estimate.times.to_json(),
            "budget_cuts": estimate.budget_cuts,
        }));
    }

    /// `{reason: count}` with every reason listed.
    fn counts_json(&self) -> Value {
        DropReason::ALL
            .iter()
            .map(|r| {
                (
                    r.as_str().to_owned(),
                    json!(self.counts.get(r).copied().unwrap_or(0)),
                )
            })
            .collect::<serde_json::Map<_, _>>()
            .into()
    }

    fn counts_text(&self) -> String {
        let parts: Vec<String> = self
            .counts
            .iter()
            .map(|(r, n)| format!("{n} {}", r.as_str()))
            .collect();
        if parts.is_empty() {
            "none dropped".into()
        } else {
            parts.join(", ")
        }
    }
}
