//! `physcell selflearn`: a self-learning session on the simulated cell, run by the cell's
//! daemon (started here) through its control service; `physcell selflearn label`: one
//! labeling round alone, appended to a BOP dataset, with the labels' quality against the
//! simulator's truth.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use physcell::assembly::label::{LabelRun, label_sim_round};
use physcell::assembly::open_backend;
use physcell::cell::Cell;
use physcell::daemon::{BackgroundDaemon, Daemon, DaemonOptions};
use physcell::ipc::ControlClient;
use physcell::ipc::control::Command;
use physcell::perception::multiview::MultiViewOptions;
use physcell::selflearn::labeling::LabelingOptions;

/// `physcell selflearn …`: a session, or one labeling round.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SelflearnArgs {
    #[command(subcommand)]
    command: Option<SelflearnCommand>,
    #[command(flatten)]
    session: SessionArgs,
}

#[derive(Debug, Subcommand)]
pub enum SelflearnCommand {
    /// Drop objects in the simulated cell, run one labeling round through every view and
    /// append its self-labeled images to a BOP dataset (`OUT/train/NNNNNN`).
    Label(LabelArgs),
}

/// The simulated cell a session or a round runs on.
#[derive(Debug, Args)]
pub struct WorldArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Detector (default: the cell's `[daemon] detector`): `onnx:PATH` or `sim-mask`.
    #[arg(long)]
    detector: Option<String>,
    /// Objects dropped in the simulated world at the start.
    #[arg(long, default_value_t = 4)]
    objects: usize,
    /// Seed of the world, the sensor noise and the session's choices.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// A session: the cell's daemon is started in-process and asked for it through its control
/// service, as any client would.
#[derive(Debug, Args)]
pub struct SessionArgs {
    #[command(flatten)]
    world: WorldArgs,
    /// Rounds (labeling, then a pick-and-place before the next).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// The session's folder: the self-labeled BOP dataset, `session.jsonl`, `recordings/`,
    /// `detectors/`.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Retrain the detector after every this many rounds (needs `--heldout`).
    #[arg(long)]
    retrain_every: Option<usize>,
    /// Synthetic datasets to train on with the self-labeled images (repeatable).
    #[arg(long = "synthetic")]
    synthetic: Vec<PathBuf>,
    /// The held-out real-domain BOP dataset models are scored on.
    #[arg(long)]
    heldout: Option<PathBuf>,
    /// Training epochs of a retraining.
    #[arg(long, default_value_t = 5)]
    epochs: usize,
    /// Retrain from the weights of the detector in use (fine-tuning) rather than random ones.
    #[arg(long)]
    fine_tune: bool,
    /// Adam's initial learning rate of a retraining [default: 2e-3, or 5e-4 with --fine-tune].
    #[arg(long)]
    learning_rate: Option<f64>,
    /// Score on at most this many held-out images.
    #[arg(long)]
    max_eval_images: Option<usize>,
    /// Swap the retrained detector in only when its mAP@0.5 is higher by more than this, in
    /// [-1, 1] (1: score only, never swap; -1: swap in every retrained model).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    min_map_gain: f64,
    /// Do not record the rounds.
    #[arg(long)]
    no_record: bool,
    /// Print the session's summary as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct LabelArgs {
    #[command(flatten)]
    world: WorldArgs,
    /// Detections below this score are not fused.
    #[arg(long, default_value_t = 0.5)]
    min_score: f64,
    /// Registrations below this confidence (the fraction of the fused cloud the refined pose
    /// explains within 5 mm, or the matcher's δ where larger) are not labeled.
    #[arg(long, default_value_t = 0.6)]
    min_confidence: f64,
    /// Objects detected in fewer views are not labeled.
    #[arg(long, default_value_t = 2)]
    min_views: usize,
    /// Keep a label even when another object's model explains its views better (the
    /// ablation of the class check).
    #[arg(long)]
    no_class_check: bool,
    /// Dataset root (created with its `models/` when new).
    #[arg(long)]
    out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: SelflearnArgs) -> anyhow::Result<i32> {
    match args.command {
        Some(SelflearnCommand::Label(label_args)) => label(label_args),
        None => session(args.session),
    }
}

/// Runs a session on the cell's daemon, started here, and prints its summary.
fn session(args: SessionArgs) -> anyhow::Result<i32> {
    let out = args.out.clone().context("--out is required")?;
    let out = std::path::absolute(&out).unwrap_or(out);
    let options = DaemonOptions {
        detector: args.world.detector.clone(),
        recordings: Some(out.join("recordings")),
        sim_objects: Some(args.world.objects),
        seed: Some(args.world.seed),
        ..DaemonOptions::new(args.world.cell.clone())
    };
    let daemon = Daemon::start(&options, open_backend)?.serve_in_background()?;
    let result = drive_session(&daemon, &args, &out);
    daemon.stop()?;
    let summary = result?;
    let ended = summary["ended"].as_str().unwrap_or("?").to_owned();
    if args.json {
        println!("{summary}");
    } else {
        println!(
            "{} of {} rounds ({ended}): {} labels, {} of {} pick-and-places placed, {} collisions; detector {} → {}",
            summary["finished"],
            summary["rounds"],
            summary["labels"],
            summary["picks_placed"],
            summary["picks_attempted"],
            summary["collisions"],
            summary["detector"].as_str().unwrap_or("?"),
            out.display()
        );
    }
    Ok(if ended == "finished" || ended == "stopped" {
        0
    } else {
        eprintln!("error: {ended}");
        1
    })
}

/// Starts the session through the control service and polls the status until it ends;
/// Ctrl-C stops it at its next step (what was labeled stays).
fn drive_session(
    daemon: &BackgroundDaemon,
    args: &SessionArgs,
    out: &Path,
) -> anyhow::Result<serde_json::Value> {
    let client = ControlClient::connect_within(&daemon.shared.names, Duration::from_secs(60))?;
    let timeout = Duration::from_secs(600);
    let call = |command: Command| -> anyhow::Result<serde_json::Value> {
        let reply = client.call(&command, timeout)?;
        anyhow::ensure!(
            reply.ok,
            "{}",
            reply.body["error"].as_str().unwrap_or("refused")
        );
        Ok(reply.body)
    };
    let absolute = |p: &PathBuf| std::path::absolute(p).unwrap_or(p.clone());
    let settings = json!({
        "rounds": args.rounds,
        "out": out,
        "seed": args.world.seed,
        "retrain_every": args.retrain_every,
        "synthetic": args.synthetic.iter().map(absolute).collect::<Vec<_>>(),
        "heldout": args.heldout.as_ref().map(absolute),
        "epochs": args.epochs,
        "fine_tune": args.fine_tune,
        "learning_rate": args.learning_rate,
        "max_eval_images": args.max_eval_images,
        "min_map_gain": args.min_map_gain,
        "record": !args.no_record,
    });
    call(Command::StartSelfLearning {
        settings: Some(settings.to_string()),
    })?;
    let interrupted = Arc::new(AtomicBool::new(false));
    let flag = interrupted.clone();
    on_first_ctrl_c(move || flag.store(true, Ordering::Relaxed))?;
    let bar = ProgressBar::new(args.rounds as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} rounds {msg}",
        )
        .expect("valid progress template"),
    );
    loop {
        std::thread::sleep(Duration::from_millis(250));
        if interrupted.load(Ordering::Relaxed) {
            bar.set_message("stopping at the next step…");
            let summary = call(Command::StopSelfLearning)?;
            bar.finish_and_clear();
            return Ok(summary);
        }
        let status = call(Command::Status)?;
        let progress = &status["self_learning"];
        bar.set_position(progress["finished"].as_u64().unwrap_or(0));
        bar.set_message(format!(
            "{} labels, {}/{} placed",
            progress["labels"], progress["picks_placed"], progress["picks_attempted"]
        ));
        if !progress["ended"].is_null() {
            bar.finish_and_clear();
            return Ok(progress.clone());
        }
    }
}

/// Calls `f` on the first Ctrl-C, from a thread that waits for it.
fn on_first_ctrl_c(f: impl FnOnce() + Send + 'static) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    std::thread::Builder::new()
        .name("ctrl-c".into())
        .spawn(move || {
            if runtime.block_on(tokio::signal::ctrl_c()).is_ok() {
                f();
            }
        })?;
    Ok(())
}

fn label(args: LabelArgs) -> anyhow::Result<i32> {
    let cell = Cell::load(&args.world.cell)?;
    let run = LabelRun {
        objects: args.world.objects,
        seed: args.world.seed,
        detector: args.world.detector,
        options: LabelingOptions {
            multiview: MultiViewOptions {
                min_detection_score: args.min_score,
                min_confidence: args.min_confidence,
                min_views: args.min_views,
                ..MultiViewOptions::default()
            },
            class_check: !args.no_class_check,
            ..LabelingOptions::default()
        },
    };
    let report = label_sim_round(&cell, &run, &args.out)?;
    if args.json {
        println!("{}", report.to_json());
    } else {
        println!(
            "{} of {} objects labeled from {} views ({} fused); {} of {} labels with box IoU ≥ 0.5 against the truth, mean mask IoU {:.3}; {:.1} s → {}",
            report.labeled_objects,
            report.objects_in_world,
            report.detections_per_view.len(),
            report.fused,
            report.grade.box_iou_50,
            report.grade.labels,
            report.grade.mean_mask_iou.unwrap_or(0.0),
            report.seconds,
            report.scene_dir.display()
        );
    }
    Ok(0)
}
