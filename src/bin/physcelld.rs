//! `physcelld`, the cell daemon: owns the cell's arm, gripper and camera and serves pose
//! clients over shared memory until SIGINT or SIGTERM (see `physcell::daemon`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;

use physcell::assembly::open_backend;
use physcell::daemon::{Daemon, DaemonOptions, parse_method};

/// The physcell cell daemon.
#[derive(Debug, Parser)]
#[command(name = "physcelld", version, about)]
struct Args {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    config: PathBuf,
    /// Load and validate the cell, then exit (exit status 0 if valid).
    #[arg(long)]
    check: bool,
    /// Detector, overriding the cell's `[daemon] detector`: `onnx:PATH` or `sim-mask`.
    #[arg(long)]
    detector: Option<String>,
    /// Pose method of estimates: mcts, heuristic or single.
    #[arg(long, default_value = "mcts")]
    method: String,
    /// Search expansions per dependency tree.
    #[arg(long, default_value_t = 250)]
    budget_expansions: usize,
    /// Folder for recordings, overriding the cell's `[daemon] recordings`.
    #[arg(long)]
    recordings: Option<PathBuf>,
    /// The anytime mode, overriding the cell's `[daemon] estimate_budget_s`: each estimate
    /// publishes the best scene found within this many seconds.
    #[arg(long, value_name = "SECONDS")]
    estimate_budget: Option<f64>,
    /// Objects dropped on a simulated cell's surface at start, overriding the cell's
    /// `[daemon] sim_objects`.
    #[arg(long)]
    sim_objects: Option<usize>,
    /// Lay the built-in calibration board on a simulated cell's surface (as `[sim]
    /// calibration_board = {}`), to calibrate it with `physcell client calib`.
    #[arg(long)]
    sim_board: bool,
}

/// As in `physcell`: freed memory is kept for reuse (renders and estimates allocate and
/// free large buffers every frame).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Exit status: 0 after a clean shutdown (SIGINT, SIGTERM) or a valid `--check`, 2 for every
/// error (as `physcell`), with the error on stderr.
fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            // `RUST_LOG` as given (`debug`, `warn`, `physcell=debug`), INFO without it.
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"))
                // ONNX Runtime logs every allocation and graph pass at INFO.
                .add_directive("ort=warn".parse().expect("valid directive")),
        )
        .init();
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let method = parse_method(&args.method).with_context(|| {
        format!(
            "--method {:?}: expected mcts, heuristic or single",
            args.method
        )
    })?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        // Signals first, so that a SIGTERM during start-up is a clean shutdown too.
        let shutdown = shutdown_signal()?;
        if args.check {
            let cell = physcell::cell::Cell::load(&args.config)
                .with_context(|| format!("loading cell {}", args.config.display()))?;
            for w in &cell.urdf.warnings {
                tracing::warn!("{w}");
            }
            tracing::info!(cell = %cell.config.name, views = cell.views.len(), "cell loaded and validated");
            return Ok(());
        }
        let options = DaemonOptions {
            detector: args.detector,
            method,
            budget_expansions: args.budget_expansions,
            recordings: args.recordings,
            estimate_budget_s: args.estimate_budget,
            sim_objects: args.sim_objects,
            sim_board: args.sim_board,
            ..DaemonOptions::new(args.config.clone())
        };
        let daemon = tokio::task::spawn_blocking(move || Daemon::start(&options, open_backend))
            .await?
            .with_context(|| format!("starting the daemon on {}", args.config.display()))?;
        daemon.serve(shutdown).await?;
        Ok(())
    })
}

/// Registers SIGINT and SIGTERM handlers; the future resolves on the first and names it.
fn shutdown_signal() -> anyhow::Result<impl std::future::Future<Output = &'static str>> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => "SIGTERM",
            _ = int.recv() => "SIGINT",
        }
    })
}
